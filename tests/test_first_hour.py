"""A new user's first commands: what `stcmot fit` says while it works (the synthetic data set
being written, the run folder at the start, one line per validation), what it no longer prints
(framework notices the library understands), and how a missing data set is pointed at."""

from __future__ import annotations

import os
import re
import subprocess
import sys

TINY = [
    "data.synth={sequences: 2, frames: 4, size: [160, 96], seed: 2, difficulty: 0.3}",
    "data.input_size=[64,96]",
    "model.backbone={name: tiny}",
    "model.head_conv=16",
    "trainer.max_epochs=2",
    "trainer.limit_train_batches=2",
    "trainer.check_val_every_n_epoch=1",
]


def _stcmot(tmp_path, *args):
    env = {
        **os.environ,
        "HF_HUB_OFFLINE": "1",
        "OMP_NUM_THREADS": "1",
        "STCMOT_DATA": str(tmp_path / "data"),
    }
    return subprocess.run(
        [sys.executable, "-m", "stcmot.cli", *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=600,
    )


def test_a_first_fit_says_what_it_does_and_nothing_it_need_not(tmp_path):
    out = _stcmot(tmp_path, "fit", "--recipe", "synthetic", *TINY, f"run.root={tmp_path}/runs")
    assert out.returncode == 0, out.stderr[-3000:]
    err = out.stderr
    lines = err.splitlines()
    writing = [i for i, line in enumerate(lines) if "writing the synthetic data set" in line]
    training = [i for i, line in enumerate(lines) if line.startswith("stcmot: training in ")]
    validation = [line for line in lines if " validation: precision " in line]
    assert len(writing) == 2 and len(training) == 1  # train and val splits, then the run
    assert str(tmp_path / "runs" / "fit" / "synthetic") in lines[training[0]]
    # what Lightning's accelerator, precision and summary lines said, in stcmot's one line
    assert re.search(r": a network of \d+\.\d M parameters, (32-true|bf16-mixed) on cpu$",
                     lines[training[0]]), lines[training[0]]  # fmt: skip
    assert writing[-1] < training[0] < lines.index(validation[0])
    assert [v.split(" validation")[0] for v in validation] == ["stcmot: epoch 0", "stcmot: epoch 1"]
    assert "MOTA" in validation[-1] and "IDF1" in validation[-1]  # tracked after the last epoch
    for noise in (
        "weights_only",
        "💡 Tip",
        "LeafSpec",
        "not supported by the model summary",
        "empty results; scored as zero",
        "GPU available:",  # stcmot's training line says the device and the precision
        "TPU available:",
        "Automatic Mixed Precision",
        "| Name ",  # Lightning's model summary table (trainer.enable_model_summary=true)
        "`Trainer.fit` stopped",
    ):
        assert noise not in err + out.stdout, noise
    # export says one line: the traced-at-one-size notices are understood and silenced
    ckpt = tmp_path / "runs" / "fit" / "synthetic" / "checkpoints" / "last.ckpt"
    export = _stcmot(tmp_path, "export", "--ckpt", str(ckpt), "--out", str(tmp_path / "m.onnx"))
    assert export.returncode == 0, export.stderr[-2000:]
    assert export.stdout.count("\n") == 1 and export.stdout.startswith("wrote ")
    assert "Warning" not in export.stderr, export.stderr[-2000:]
    # a second fit finds the data set cached: nothing written again
    again = _stcmot(tmp_path, "fit", "--recipe", "synthetic", *TINY, f"run.root={tmp_path}/runs")
    assert again.returncode == 0 and "writing the synthetic" not in again.stderr


def test_a_missing_data_set_says_how_to_point_at_it(tmp_path):
    out = _stcmot(tmp_path, "fit", "--recipe", "visdrone", f"run.root={tmp_path}/runs")
    lines = [line for line in out.stderr.splitlines() if line.startswith("stcmot: error")]
    assert out.returncode == 2 and len(lines) == 1
    assert "VisDrone2019-MOT-train" in lines[0] and "data.train=" in lines[0]
    assert "$STCMOT_DATA" in lines[0]
    assert not (tmp_path / "runs").exists()


def test_a_short_fit_still_validates_at_its_end(tmp_path):
    """A one-epoch fit of a recipe that validates every 4 epochs: one validation line after
    the last epoch, and the best checkpoint the README promises."""
    short = [t for t in TINY if not t.startswith(("trainer.max_epochs", "trainer.check_val"))]
    out = _stcmot(
        tmp_path, "fit", "--recipe", "synthetic", *short, "trainer.max_epochs=1",
        "callbacks.progress_bar=none", f"run.root={tmp_path}/runs",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    lines = [line for line in out.stderr.splitlines() if " validation: " in line]
    assert len(lines) == 1 and lines[0].startswith("stcmot: epoch 0 validation: "), out.stderr
    ckpts = sorted(
        p.name for p in (tmp_path / "runs" / "fit" / "synthetic" / "checkpoints").iterdir()
    )
    assert "last.ckpt" in ckpts and len(ckpts) == 2, ckpts  # the best one beside last.ckpt
