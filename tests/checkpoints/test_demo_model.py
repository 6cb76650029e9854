"""The bundled demo model: found by name wherever a checkpoint is read, a real trained model
(it finds most objects of a synthetic scene it never saw), and a clear line when missing."""

from __future__ import annotations

import numpy as np
import pytest

import stcmot
from stcmot import checkpoints
from stcmot.checkpoints import model_file
from stcmot.errors import StcmotError
from stcmot.synth import SynthConfig, synthesize
from stcmot.trackers.matching import iou_matrix


def test_demo_is_the_bundled_file_unless_a_path_of_that_name_exists(tmp_path, monkeypatch):
    demo = model_file("demo")
    assert demo.name == "demo.safetensors" and demo.parent.name == "assets" and demo.is_file()
    assert demo.stat().st_size < 8 * 2**20  # a few MB: fp16 weights
    monkeypatch.chdir(tmp_path)
    (tmp_path / "demo").write_text("mine")
    assert model_file("demo") == tmp_path.joinpath("demo").relative_to(tmp_path)  # the user's
    assert model_file("other.ckpt").name == "other.ckpt"  # any other name is a path


def test_a_missing_bundled_model_is_one_line(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(checkpoints.BUNDLED_MODELS, "demo", "gone.safetensors")
    with pytest.raises(StcmotError, match="the bundled model 'demo' is missing from this"):
        stcmot.load_model("demo")


def test_the_demo_model_finds_the_objects_of_an_unseen_scene(tmp_path):
    root = tmp_path / "scene"
    synthesize(root, SynthConfig(sequences=1, frames=3, size=(512, 320), seed=91, difficulty=0.3))
    (seq,) = stcmot.load_sequences(root)
    net = stcmot.load_model("demo", device="cpu")
    assert net.recipe["name"] == "synthetic" and net.tebm is not None and net.tdrm is not None
    found = total = 0
    for f in (1, 2, 3):
        dets = net.step(seq.read_frame(f))
        ann = seq.annotations
        keep = (ann.frame == f) & (ann.category >= 1) & (ann.category <= 10)
        xywh = ann.boxes[keep]
        gt = np.column_stack([xywh[:, :2], xywh[:, :2] + xywh[:, 2:]])
        strong = dets.boxes[dets.scores >= 0.4]
        if len(strong):
            found += int((iou_matrix(gt, strong).max(1) >= 0.5).sum())
        total += len(gt)
    assert total > 20 and found / total > 0.4, (found, total)  # measured: 47 of 63 (75 %)
