"""A full disk (a small tmpfs) on every write path: one line naming the file that could not be
written, nothing half-written, and a fit that runs out of space while saving a checkpoint
keeps its previous last.ckpt and resumes once space is freed."""

from __future__ import annotations

import shutil
from pathlib import Path

import torch

from stcmot.synth import SynthConfig, synthesize

from ._helpers import cli, cli_subprocess, user_error

TINY_FIT = [
    "data.synth={sequences: 2, frames: 6, size: [320, 192], seed: 2}",
    "data.input_size=[64,96]",
    "data.batch_size=2",
    "data.max_objects=64",
    "model.backbone={name: tiny}",
    "model.head_conv=16",
    "trainer.limit_train_batches=2",
    "trainer.limit_val_batches=1",
    "callbacks.progress_bar=none",
    "callbacks.checkpoint.monitor=null",
]


def _fill(where: Path, leave: int) -> Path:
    """A file that leaves about ``leave`` bytes free on ``where``'s file system."""
    pad = where / "pad"
    free = shutil.disk_usage(where).free
    pad.write_bytes(b"\0" * max(0, free - leave))
    return pad


def test_every_write_path_names_the_file(tmp_path, capsys, small_fs, tiny_ckpt):
    full = small_fs(size="256k")
    code, _, err = cli(capsys, "synth", "--out", full / "syn", "--sequences", "2", "--frames", "40")
    line = user_error(code, err, "No space left on device", str(full / "syn" / "sequences"))
    assert ".jpg" in line
    assert not (full / "syn" / ".synth-tmp").exists()  # no temporary folder left
    assert not list((full / "syn" / "sequences").iterdir())  # no half sequence
    # an export and a video on a disk with too little room
    data = tmp_path / "data"
    synthesize(data, SynthConfig(sequences=1, frames=12, size=(320, 192), seed=3))
    shutil.rmtree(full / "syn")
    _fill(full, 8 << 10)
    torch.manual_seed(0)
    from stcmot import build_model
    from stcmot.export import write_model_safetensors

    net = build_model("synthetic", ["model.backbone={name: tiny}", "model.head_conv=16"])
    code, _, err = _with(capsys, lambda: write_model_safetensors(net, full / "m.safetensors"))
    user_error(code, err, str(full / "m.safetensors"), "No space left on device")
    code, _, err = cli(capsys, "export", "--ckpt", tiny_ckpt, "--out", full / "m.onnx")
    user_error(code, err, str(full / "m.onnx"), "No space left on device")
    assert sorted(p.name for p in full.iterdir()) == ["pad"]
    # a video: OpenCV's writer reports nothing; the unfinished file is caught and removed
    (full / "pad").unlink()
    _fill(full, 24 << 10)
    code, _, err = cli(
        capsys, "track", "--ckpt", tiny_ckpt, "--source", data, "--video", "--no-progress",
        "--out", full / "trk",
    )  # fmt: skip
    user_error(code, err, str(full / "trk" / "synth_0000.mp4"), "No space left on device")
    assert not list((full / "trk").glob("*.mp4")) and not list((full / "trk").glob(".*"))


def _with(capsys, fn):
    """Run ``fn`` as the CLI would report its error: (exit code, stdout, stderr lines)."""
    import sys

    try:
        fn()
    except OSError as exc:
        print(f"stcmot: error: {exc.filename}: {exc.strerror}", file=sys.stderr)
        out, err = capsys.readouterr()
        return 2, out, err.splitlines()
    out, err = capsys.readouterr()
    return 0, out, err.splitlines()


def test_a_checkpoint_save_on_a_full_disk_keeps_the_last_one_and_resumes(
    tmp_path, capsys, small_fs
):
    disk = small_fs(size="8m")
    data = [f"data.train={tmp_path}/data/train", f"data.val={tmp_path}/data/val"]
    fit = ["fit", "--recipe", "synthetic", *data, *TINY_FIT, f"run.root={disk}/runs"]
    code, _, err = cli(capsys, *fit, "trainer.max_epochs=1")
    assert code == 0, err
    run = disk / "runs" / "fit" / "synthetic"
    last = run / "checkpoints" / "last.ckpt"
    before = last.read_bytes()
    pad = _fill(disk, 512 << 10)  # room for logs, not for another checkpoint
    # in a fresh interpreter: stderr as the user sees it
    code, _, err = cli_subprocess("fit", "--resume", run, "trainer.max_epochs=2", cwd=tmp_path)
    # a fit's log lines come first; then the one error line, and no traceback
    errors = [x for x in err if x.startswith("stcmot: error:")]
    assert code == 2 and errors == [err[-1]] and "Traceback" not in "\n".join(err)
    assert "No space left on device" in err[-1] and str(run / "checkpoints") in err[-1]
    assert ".ckpt" in err[-1]
    assert last.read_bytes() == before  # the previous checkpoint, intact
    assert not list((run / "checkpoints").glob(".*.tmp"))  # and no temporary file left
    pad.unlink()  # space freed: the run continues from that checkpoint
    code, _, err = cli(capsys, "fit", "--resume", run, "trainer.max_epochs=2")
    assert code == 0, err
    ckpt = torch.load(last, map_location="cpu", weights_only=True)
    assert ckpt["epoch"] == 1
