"""A shared checkpoint never runs its pickled code unless the user says they trust it: a file
whose pickle carries a payload (it creates a marker file when unpickled) is refused in one
line on every loading path, and the marker never appears; with --trust-checkpoint (trust=True)
it loads as before. stcmot's own checkpoints load with weights_only=True."""

from __future__ import annotations

import pathlib

import pytest
import torch

from stcmot.checkpoints import UntrustedFileError, read_training_checkpoint
from stcmot.cli import main

TINY = [
    "data.synth={sequences: 2, frames: 6, size: [320, 192], seed: 2}",
    "data.input_size=[64,96]",
    "data.batch_size=2",
    "data.max_objects=64",
    "model.backbone={name: tiny}",
    "model.head_conv=16",
    "trainer.max_epochs=1",
    "trainer.limit_train_batches=2",
    "trainer.limit_val_batches=1",
    "callbacks.progress_bar=none",
]


class Payload:
    """Unpickling this calls ``Path.touch(marker)``: code from the file, run on opening it."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (self.marker,))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("untrusted")
    data = [f"data.train={tmp}/data/train", f"data.val={tmp}/data/val"]
    args = ["fit", "--recipe", "synthetic", *data, *TINY, f"run.root={tmp}/runs"]
    assert main(args) == 0
    run = tmp / "runs" / "fit" / "synthetic"
    good = run / "checkpoints" / "last.ckpt"
    marker = tmp / "PWNED"
    ckpt = torch.load(good, map_location="cpu", weights_only=True)  # stcmot's own: plain
    ckpt["hyper_parameters"]["note"] = Payload(marker)
    evil = tmp / "shared.ckpt"
    torch.save(ckpt, evil)
    return {"tmp": tmp, "data": data, "run": run, "good": good, "evil": evil, "marker": marker}


def _refused(capsys, argv, marker):
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("stcmot: error: "), err
    assert "refused to load" in lines[0] and "--trust-checkpoint" in lines[0]
    assert "getattr" in lines[0]  # what the pickle holds, named
    assert not marker.exists()


def test_own_checkpoints_are_plain(files):
    ckpt = read_training_checkpoint(files["good"])  # weights_only=True inside
    assert ckpt["hyper_parameters"]["recipe"]["model"]["backbone"] == {"name": "tiny"}
    torch.load(files["good"], map_location="cpu", weights_only=True)


def test_every_loading_path_refuses_the_payload(files, capsys, tmp_path):
    evil, marker, tmp = files["evil"], files["marker"], files["tmp"]
    val = str(tmp / "data" / "val")
    fit = ["fit", "--recipe", "synthetic", *files["data"], *TINY, f"run.root={tmp_path}/runs"]
    for argv in (
        ["track", "--ckpt", str(evil), "--source", val, "--out", str(tmp_path / "t")],
        ["export", "--ckpt", str(evil), "--out", str(tmp_path / "m.onnx")],
        ["validate", "--recipe", "synthetic", *files["data"], *TINY, "--ckpt", str(evil)],
        [*fit, "--ckpt", str(evil)],  # start from its weights
        [*fit, f"model.weights={evil}"],  # the authors'-weights path
    ):
        _refused(capsys, argv, marker)
    with pytest.raises(UntrustedFileError, match="refused to load"):
        __import__("stcmot").load_model(evil)
    assert not marker.exists()
    assert not (tmp_path / "t").exists() and not (tmp_path / "m.onnx").exists()


def test_resume_refuses_a_swapped_last_checkpoint(files, capsys, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(files["run"], run)
    shutil.copy(files["evil"], run / "checkpoints" / "last.ckpt")
    _refused(capsys, ["fit", "--resume", str(run), "trainer.max_epochs=2"], files["marker"])


def test_with_the_opt_in_it_loads_as_before(files, capsys, tmp_path):
    from stcmot import load_model

    marker = files["marker"]
    val = str(files["tmp"] / "data" / "val")
    args = ["track", "--ckpt", str(files["evil"]), "--source", val, "--no-progress"]
    assert main([*args, "--trust-checkpoint", "--out", str(tmp_path / "t")]) == 0
    assert marker.exists() and (tmp_path / "t" / "synth_0000.txt").is_file()
    marker.unlink()
    net = load_model(files["evil"], trust=True)
    assert marker.exists() and net.recipe["model"]["backbone"] == {"name": "tiny"}
    marker.unlink()


def test_safetensors_model_files_round_trip_without_pickle(files, capsys, tmp_path):
    """``stcmot export --format safetensors``: weights plus the recipe in the header; it loads
    by name like a checkpoint (no pickle at all), tracks the same boxes, starts a fit, and
    fills a recipe's network through model.weights."""
    from safetensors import safe_open

    from stcmot import load_model

    good, val = files["good"], str(files["tmp"] / "data" / "val")
    out = tmp_path / "model.safetensors"
    assert main(["export", "--ckpt", str(good), "--out", str(out)]) == 0  # format from suffix
    assert "opens without pickle" in capsys.readouterr().out
    with safe_open(str(out), framework="pt") as fh:
        assert "stcmot" in fh.metadata()
    a, b = load_model(good), load_model(out)
    assert a.recipe == b.recipe and a.recipe["model"]["backbone"] == {"name": "tiny"}
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    loose = ["model.decode.score_threshold=0.02", "tracker.track_thresh=0.03"]
    for name, ckpt in (("ckpt", good), ("st", out)):
        argv = ["track", "--ckpt", str(ckpt), "--source", val, "--no-progress", "--precision"]
        assert main([*argv, "32", "--out", str(tmp_path / name), *loose]) == 0
    rows = (tmp_path / "ckpt" / "synth_0000.txt").read_bytes()
    assert rows and (tmp_path / "st" / "synth_0000.txt").read_bytes() == rows
    # a fit starting from it, and a recipe network filled from it
    fit = ["fit", "--recipe", "synthetic", *files["data"], *TINY, f"run.root={tmp_path}/runs"]
    assert main([*fit, "--ckpt", str(out)]) == 0
    assert main([*fit, f"model.weights={out}"]) == 0
    # refused in one line: a plain safetensors file, a damaged one
    from safetensors.torch import save_file

    save_file({"w": torch.ones(2)}, str(tmp_path / "plain.safetensors"))
    (tmp_path / "cut.safetensors").write_bytes(out.read_bytes()[:100])
    for bad, words in (("plain", "without stcmot's header"), ("cut", "cannot read")):
        capsys.readouterr()
        argv = ["track", "--ckpt", str(tmp_path / f"{bad}.safetensors"), "--source", val]
        assert main([*argv, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1, err
