"""`stcmot fit` end to end on a tiny synthetic data set: run folder, checkpoints, load_model, resume."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from stcmot.cli import main
from stcmot.errors import StcmotError
from stcmot.models import build_model, load_model


def _args(tmp_path, *extra):
    return [
        "fit",
        "--recipe",
        "synthetic",
        f"data.train={tmp_path}/data/train",
        f"data.val={tmp_path}/data/val",
        "data.synth={sequences: 2, frames: 6, size: [320, 192], seed: 2}",
        "data.input_size=[64,96]",
        "data.batch_size=2",
        "data.max_objects=64",
        "model.backbone={name: tiny}",
        "model.head_conv=16",
        "trainer.max_epochs=1",
        "trainer.limit_train_batches=2",
        "trainer.limit_val_batches=1",
        "trainer.log_every_n_steps=1",
        "callbacks.progress_bar=none",
        f"run.root={tmp_path}/runs",
        *extra,
    ]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fit")
    assert main(_args(tmp)) == 0
    return tmp, tmp / "runs" / "fit" / "synthetic"


def test_fit_writes_a_complete_run_folder(trained):
    _, run = trained
    assert (run / "config.yaml").is_file() and (run / "checkpoints" / "last.ckpt").is_file()
    rows = list(csv.DictReader(open(run / "logs" / "version_0" / "metrics.csv")))
    losses = [float(r["train/loss"]) for r in rows if r.get("train/loss")]
    assert losses and all(np.isfinite(losses))
    assert any(r.get("val/recall") not in (None, "") for r in rows)
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert ckpt["hyper_parameters"]["recipe"]["model"]["backbone"] == {"name": "tiny"}
    assert ckpt["epoch"] == 0 and ckpt["global_step"] == 2


def test_load_model_rebuilds_the_trained_network(trained):
    tmp, run = trained
    net = load_model(run / "checkpoints" / "last.ckpt")
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    w = ckpt["state_dict"]["net.det.hm.2.weight"]
    assert torch.equal(net.det.hm[2].weight, w)
    fresh = build_model(net.recipe)
    assert not torch.equal(fresh.det.hm[2].weight, w)  # untrained differs
    x = torch.rand(1, 3, 64, 96)
    prev, cur = net(x, x)
    assert cur["hm"].shape == (1, 10, 16, 24) and cur["id"].shape == (1, 128, 16, 24)


def test_streaming_step_returns_detections_in_image_coordinates(trained):
    _, run = trained
    net = load_model(run / "checkpoints" / "last.ckpt")
    frame = np.random.default_rng(0).integers(0, 255, (192, 320, 3), dtype=np.uint8)
    net.reset()
    d1 = net.step(frame)
    d2 = net.step(frame)
    assert len(d1) == len(d2) <= net.top_k
    if len(d1):
        assert (
            d1.boxes.min() >= 0
            and d1.boxes[:, [0, 2]].max() <= 320
            and d1.boxes[:, [1, 3]].max() <= 192
        )
        assert np.allclose(np.linalg.norm(d1.embeddings, axis=1), 1, atol=1e-4)
    with pytest.raises(StcmotError):
        net.step(frame[..., 0])


def test_resume_extends_a_finished_run(trained):
    tmp, run = trained
    assert main(["fit", "--resume", str(run), "trainer.max_epochs=2", "--name", "ignored"]) == 0
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert ckpt["epoch"] == 1 and ckpt["global_step"] == 4
    assert "max_epochs: 2" in (run / "config.yaml").read_text()
    assert (run / "logs" / "version_1" / "metrics.csv").is_file()  # the first log is kept


def test_second_fit_gets_a_fresh_run_folder(trained, capsys):
    tmp, run = trained
    assert main(_args(tmp, "trainer.limit_train_batches=1", "trainer.limit_val_batches=0")) == 0
    assert (run.parent / "synthetic-2" / "checkpoints" / "last.ckpt").is_file()


def test_load_model_rejects_non_checkpoints(tmp_path):
    bad = tmp_path / "x.ckpt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(StcmotError, match="cannot read checkpoint"):
        load_model(bad)
    torch.save({"state_dict": {}}, tmp_path / "y.ckpt")
    with pytest.raises(StcmotError, match="not an stcmot training checkpoint"):
        load_model(tmp_path / "y.ckpt")


def test_track_from_the_checkpoint_and_eval(trained, capsys):
    tmp, run = trained
    out = tmp / "tracked"
    code = main(
        [
            "track",
            "--ckpt",
            str(run / "checkpoints" / "last.ckpt"),
            "--source",
            str(tmp / "data" / "val"),
            "--out",
            str(out),
            "--no-progress",
            "tracker.track_thresh=0.05",
            "tracker.new_track_thresh=0.05",
        ]
    )
    assert code == 0
    (result,) = out.iterdir()
    assert result.name == "synth_0000.txt"
    capsys.readouterr()
    assert main(["eval", "--gt", str(tmp / "data" / "val"), "--results", str(out)]) == 0
    assert "OVERALL" in capsys.readouterr().out
