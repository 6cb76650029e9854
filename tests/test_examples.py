"""The examples/ scripts, each run as a user would (a fresh process) at a tiny size. The custom
TEBM (examples/custom_tebm.py) is trained with --import and tracked in tests/test_imports.py."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stcmot.synth import SynthConfig, synthesize

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
TINY = [
    "data.synth={sequences: 2, frames: 4, size: [160, 96], seed: 2}",
    "data.input_size=[64,96]",
    "data.batch_size=2",
    "data.max_objects=32",
    "model.head_conv=16",
    "trainer.max_steps=2",
    "trainer.limit_val_batches=1",
    "callbacks.progress_bar=none",
]


def _run(*args, cwd=REPO):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=600
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    return out.stdout


@pytest.fixture(scope="module")
def train_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("examples") / "train"
    synthesize(root, SynthConfig(sequences=1, frames=4, size=(160, 96), seed=3))
    return root


def test_custom_backbone_registered_by_decorator_trains_from_the_cli(tmp_path):
    data = [f"data.train={tmp_path}/data/train", f"data.val={tmp_path}/data/val"]
    _run(
        "-m",
        "stcmot.cli",
        "fit",
        "--import",
        str(EXAMPLES / "custom_backbone.py"),
        "--recipe",
        "synthetic",
        "model.backbone={name: strided, width: 16}",
        *TINY,
        *data,
        f"run.root={tmp_path}/runs",
    )
    code = (
        "import stcmot; "
        f"net = stcmot.load_model({str(tmp_path / 'runs/fit/synthetic/checkpoints/last.ckpt')!r}); "
        "print(type(net.backbone).__name__, net.backbone.out_channels)"
    )
    assert _run("-c", code).split() == ["StridedBackbone", "16"]


def test_composed_network_script_trains_checkpoints_and_reloads(tmp_path, train_root):
    ckpt = tmp_path / "composed.ckpt"
    out = _run(
        str(EXAMPLES / "compose_network.py"),
        "--data",
        str(train_root),
        "--steps",
        "2",
        "--input-size",
        "64x96",
        "--out",
        str(ckpt),
    )
    assert ckpt.is_file() and "reloaded STCMOTNet" in out


def test_custom_tracker_plugs_into_stcmot_track(tmp_path):
    # two boxes moving right for six frames, MOTChallenge det.txt rows
    rows = [
        f"{f},-1,{10 + 3 * f},{20 + k * 40},20,20,0.9,-1,-1,-1"
        for f in range(1, 7)
        for k in range(2)
    ]
    dets = tmp_path / "dets"
    dets.mkdir()
    (dets / "seq.txt").write_text("\n".join(rows) + "\n")
    out = tmp_path / "results"
    _run(
        "-m",
        "stcmot.cli",
        "track",
        "--import",
        str(EXAMPLES / "custom_tracker.py"),
        "--detections",
        str(dets),
        "--tracker",
        "iou_linker",
        "tracker.max_age=2",
        "--out",
        str(out),
        "--format",
        "mot",
        "--no-progress",
    )
    table = np.loadtxt(out / "seq.txt", delimiter=",", ndmin=2)
    assert table.shape[0] == 12 and sorted(set(table[:, 1].astype(int))) == [1, 2]
