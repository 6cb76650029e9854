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
