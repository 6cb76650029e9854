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
        "trainer.check_val_every_n_epoch=1",
        "callbacks.progress_bar=none",
        f"run.root={tmp_path}/runs",
        *extra,
    ]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fit")
    assert main(_args(tmp)) == 0
    return tmp, tmp / "runs" / "fit" / "synthetic"


def test_a_refused_fit_leaves_nothing_behind(tmp_path, capsys):
    """A starting checkpoint that is not there fails before the data set is written; settings
    Lightning refuses leave neither the run folder nor the runs/ folders made for it."""
    assert main(_args(tmp_path, "--ckpt", str(tmp_path / "missing.ckpt"))) == 2
    assert "missing.ckpt: checkpoint not found" in capsys.readouterr().err
    assert sorted(tmp_path.iterdir()) == []
    assert main(_args(tmp_path, "trainer.strategy=bogus")) == 2
    err = capsys.readouterr().err
    assert "stcmot: error: trainer: Lightning refused these settings" in err
    assert not (tmp_path / "runs").exists() and (tmp_path / "data" / "train").is_dir()
    # one Lightning checks only once the fit has begun: the same one line, nothing left
    assert main(_args(tmp_path, "trainer.val_check_interval=1000")) == 2
    err = capsys.readouterr().err.splitlines()
    refused = [line for line in err if line.startswith("stcmot: error: ")]
    assert len(refused) == 1 and refused[0].startswith(
        "stcmot: error: trainer: Lightning refused these settings when fit began: "
        "`val_check_interval` (1000) must be less than or equal to the number of the training "
        "batches (2)."
    )  # (Lightning's words after that differ between its versions)
    assert not any("Traceback" in line for line in err)
    assert not (tmp_path / "runs").exists()


def test_lightning_refusals_convert_only_lightnings_own_errors_before_training():
    """The origin decides: a ValueError raised by code under a ``lightning`` package before
    the first step becomes one line naming ``trainer``; one from anywhere else, or after
    training began, is left as it is (a bug stays a traceback)."""
    from types import SimpleNamespace

    from stcmot.train import lightning_refusals

    def raiser(path):
        scope = {}
        exec(compile("def fail():\n    raise ValueError('bad  setting')\n", path, "exec"), scope)
        return scope["fail"]

    lightning = raiser("/site-packages/lightning/pytorch/loops/fit_loop.py")
    other = raiser("/site-packages/torch/nn/modules/conv.py")
    fresh, trained = SimpleNamespace(global_step=0), SimpleNamespace(global_step=5)
    with pytest.raises(StcmotError) as refused, lightning_refusals(fresh, "fit"):
        lightning()
    assert refused.value.one_line() == (
        "trainer: Lightning refused these settings when fit began: bad setting"
    )
    for trainer, fail in ((fresh, other), (trained, lightning)):
        with pytest.raises(ValueError), lightning_refusals(trainer, "fit"):
            fail()


def test_validation_logs_torchmetrics_detection_scores(trained):
    _, run = trained
    rows = list(csv.DictReader(open(run / "logs" / "version_0" / "metrics.csv")))
    val = [r for r in rows if r.get("val/f1")]
    assert val and all(0.0 <= float(val[-1][k]) <= 1.0 for k in ("val/f1", "val/precision"))
    # mAP by torchmetrics (-1 where the split has no box of a class, as pycocotools reports)
    assert -1.0 <= float(val[-1]["val/mAP_50"]) <= 1.0 and "val/mAP" in val[-1]


def test_fit_writes_a_complete_run_folder(trained):
    _, run = trained
    assert (run / "config.yaml").is_file() and (run / "checkpoints" / "last.ckpt").is_file()
    rows = list(csv.DictReader(open(run / "logs" / "version_0" / "metrics.csv")))
    losses = [float(r["train/loss"]) for r in rows if r.get("train/loss")]
    assert losses and all(np.isfinite(losses))
    assert any(r.get("val/recall") not in (None, "") for r in rows)
    # the validation sequences were tracked and scored after the last epoch
    mota = [float(r["val/MOTA"]) for r in rows if r.get("val/MOTA")]
    assert len(mota) == 1 and np.isfinite(mota[0]) and mota[0] <= 100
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
    # the synthetic recipe: 10 classes, 64-d embeddings
    assert cur["hm"].shape == (1, 10, 16, 24) and cur["id"].shape == (1, 64, 16, 24)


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
    assert ckpt["global_step"] == 4  # exactly one more epoch of 2 steps
    assert "max_epochs: 2" in (run / "config.yaml").read_text()
    assert (run / "logs" / "version_1" / "metrics.csv").is_file()  # the first log is kept


def test_second_fit_gets_a_fresh_run_folder(trained, capsys):
    tmp, run = trained
    assert main(_args(tmp, "trainer.limit_train_batches=1", "trainer.limit_val_batches=0")) == 0
    assert (run.parent / "synthetic-2" / "checkpoints" / "last.ckpt").is_file()


def test_balanced_class_weights_are_resolved_into_the_run(trained, capsys):
    from omegaconf import OmegaConf

    from stcmot.losses import balanced_class_weights

    tmp, run = trained
    name = "balanced"
    assert (
        main(
            _args(
                tmp,
                "trainer.limit_train_batches=1",
                "trainer.limit_val_batches=0",
                "model.loss.hm_class_weights=balanced",
                "--name",
                name,
            )
        )
        == 0
    )
    # the training split's trained boxes per class, counted from its annotation files
    counts = np.zeros(11, np.int64)
    for f in (tmp / "data" / "train" / "annotations").glob("*.txt"):
        rows = np.loadtxt(f, delimiter=",", ndmin=2)
        rows = rows[(rows[:, 6] > 0) & (rows[:, 9] < 2)]  # score 0 / heavy occlusion: ignored
        counts += np.bincount(rows[:, 7].astype(int), minlength=11)
    expected = balanced_class_weights(counts[1:].tolist())
    assert max(expected) > 1.0  # the tiny split is unbalanced, so the test can tell
    saved = OmegaConf.load(run.parent / name / "config.yaml")
    assert list(saved.model.loss.hm_class_weights) == expected
    ckpt = torch.load(
        run.parent / name / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False
    )
    assert ckpt["hyper_parameters"]["recipe"]["model"]["loss"]["hm_class_weights"] == expected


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


def test_validation_tracking_is_in_memory_and_scores_as_track_then_eval(trained, tmp_path, capsys):
    """What fit logs as val/MOTA: the numbers of ``stcmot track`` then ``stcmot eval``, with no
    result files and nothing printed."""
    from stcmot import track
    from stcmot.eval import evaluate

    tmp, run = trained
    net = load_model(run / "checkpoints" / "last.ckpt")
    net.configure_decode({"score_threshold": 0.02})  # boxes, though the model is barely trained
    recipe = dict(net.recipe)
    spec = {**recipe["tracker"], "track_thresh": 0.03, "new_track_thresh": 0.03}
    categories = track.categories_of(recipe)
    val = tmp / "data" / "val"
    capsys.readouterr()
    memory = track.track_and_evaluate(net, val, spec, "visdrone", categories=categories)
    assert capsys.readouterr().err == ""
    sources = track.model_sources(val)
    track.run_tracking(sources, spec, tmp_path, net=net, categories=categories, progress=False)
    files = evaluate(val, tmp_path, "visdrone")
    assert files.overall.num_pred > 0
    assert memory.per_unit == files.per_unit and memory.overall == files.overall


def test_track_overrides_change_the_decode_not_the_network(trained, tmp_path, capsys):
    tmp, run = trained
    ckpt = str(run / "checkpoints" / "last.ckpt")
    common = ["track", "--ckpt", ckpt, "--source", str(tmp / "data" / "val"), "--no-progress"]
    out = tmp_path / "few"
    assert (
        main([*common, "--out", str(out), "model.decode={top_k: 2, one_per_location: true}"]) == 0
    )
    assert (out / "synth_0000.txt").is_file()
    capsys.readouterr()
    assert main([*common, "--out", str(tmp_path / "bad"), "model.head_conv=8"]) == 2
    err = capsys.readouterr().err
    assert "model.head_conv: the checkpoint fixes the network" in err
    assert not (tmp_path / "bad").exists()


def test_python_tracking_gets_the_cli_policy(trained, tmp_path, capsys):
    """``stcmot.track.track`` refuses a ``model.*`` override exactly as ``stcmot track`` does,
    and tracks with the checkpoint's own recipe by default."""
    from stcmot import track

    tmp, run = trained
    ckpt, val = run / "checkpoints" / "last.ckpt", tmp / "data" / "val"
    with pytest.raises(StcmotError) as refused:
        track.track(val, ckpt=ckpt, out=tmp_path / "bad", overrides=["model.head_conv=8"])
    capsys.readouterr()
    args = ["track", "--ckpt", str(ckpt), "--source", str(val), "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "bad"), "model.head_conv=8"]) == 2
    assert capsys.readouterr().err == f"stcmot: error: {refused.value.one_line()}\n"
    assert "model.head_conv: the checkpoint fixes the network" in str(refused.value)
    assert not (tmp_path / "bad").exists()
    decode = ["model.decode.score_threshold=0.02", "tracker.track_thresh=0.03"]
    assert main([*args, "--out", str(tmp_path / "cli"), *decode]) == 0
    folder = track.track(val, ckpt=ckpt, out=tmp_path / "py", overrides=decode, progress=False)
    assert folder == tmp_path / "py"
    cli, py = (
        (tmp_path / "cli" / "synth_0000.txt").read_bytes(),
        (folder / "synth_0000.txt").read_bytes(),
    )
    assert py == cli and len(py) > 0


def test_track_video_outputs(trained, tmp_path, capsys):
    import cv2

    from stcmot.render import VIDEO_CODECS, check_video_codec

    tmp, run = trained
    out = tmp_path / "vid"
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
            "--video",
            "tracker.track_thresh=0.01",
            "tracker.new_track_thresh=0.01",
            "tracker.low_thresh=0.005",
        ]
    )
    assert code == 0
    # the first codec of H.264, VP9 (the browsers' codecs), MPEG-4 Part 2 this OpenCV writes,
    # said on the sequence's line and held by the file
    codec = check_video_codec("auto")
    assert f"video synth_0000.mp4 ({VIDEO_CODECS[codec][1]})" in capsys.readouterr().err
    cap = cv2.VideoCapture(str(out / "synth_0000.mp4"))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode().lower()
    ok, frame = cap.read()
    cap.release()
    assert ok and n == 6 and frame.shape[:2] == (192, 320)
    assert (
        fourcc
        in {"h264": ("avc1", "h264"), "vp9": ("vp90", "vp09"), "mp4v": ("fmp4", "mp4v")}[codec]
    ), fourcc
    strip = cv2.imread(str(out / "synth_0000_strip.png"))
    assert strip.shape[0] == 192 and strip.shape[1] == 4 * 320
    assert not list(out.glob(".*"))  # no temporary files left
    # --video-codec names the codec (and implies --video)
    fast = tmp_path / "fast"
    args = ["track", "--ckpt", str(run / "checkpoints" / "last.ckpt"), "--no-progress"]
    assert main([*args, "--source", str(tmp / "data" / "val"), "--out", str(fast),
                 "--video-codec", "mp4v"]) == 0  # fmt: skip
    assert "video synth_0000.mp4 (MPEG-4 Part 2)" in capsys.readouterr().err
    cap = cv2.VideoCapture(str(fast / "synth_0000.mp4"))
    fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode().lower()
    cap.release()
    assert fourcc in ("fmp4", "mp4v"), fourcc


def test_saved_detections_track_again_without_the_model(trained, tmp_path, capsys):
    """--save-detections writes what the model detected before tracking; --detections reads
    it back, so another tracker runs on the same boxes, and the model's tracker on them
    reproduces the model's tracks row for row."""
    from stcmot.data.sources import read_det_file

    tmp, run = trained
    dets, first, again = tmp_path / "dets", tmp_path / "first", tmp_path / "again"
    common = [
        "tracker.track_thresh=0.01",
        "tracker.new_track_thresh=0.01",
        "tracker.per_class=true",
    ]
    base = ["track", "--no-progress", "--tracker", "bytetrack", "tracker.mode=iou", *common]
    args = [*base, "--ckpt", str(run / "checkpoints" / "last.ckpt"), "--source"]
    assert main([*args, str(tmp / "data" / "val"), "--out", str(first),
                 "--save-detections", str(dets)]) == 0  # fmt: skip
    rows, last = read_det_file(dets / "synth_0000.txt")
    assert last >= 1 and sum(len(r) for r in rows.values()) > 0
    lines = (dets / "synth_0000.txt").read_text().splitlines()
    assert all(line.split(",")[1] == "-1" for line in lines)  # no ids: detections
    assert main([*base, "--detections", str(dets), "--out", str(again)]) == 0
    names = sorted(p.name for p in first.glob("*.txt"))
    assert names and names == sorted(p.name for p in again.glob("*.txt"))
    for name in names:
        ours = np.loadtxt(first / name, delimiter=",", ndmin=2)
        back = np.loadtxt(again / name, delimiter=",", ndmin=2)
        assert ours.shape == back.shape and len(ours)
        np.testing.assert_allclose(back, ours, atol=2e-3)  # the written boxes' rounding
    capsys.readouterr()
    code = main([*base, "--detections", str(dets), "--save-detections", str(tmp_path / "x")])
    assert code == 2 and "--save-detections writes a model's detections" in capsys.readouterr().err


def test_embedding_projection(tmp_path):
    import cv2

    from stcmot.render import embedding_plot, project_embeddings

    rng = np.random.default_rng(0)
    centers = rng.normal(size=(3, 16))
    emb = np.repeat(centers, 20, axis=0) + 0.01 * rng.normal(size=(60, 16))
    ids = np.repeat([1, 2, 3], 20)
    pts, name = project_embeddings(emb, "pca")
    assert name == "PCA" and pts.shape == (60, 2)
    # identities form separated clusters in the projection
    means = np.stack([pts[ids == i].mean(0) for i in (1, 2, 3)])
    spread = max(pts[ids == i].std(0).max() for i in (1, 2, 3))
    assert (
        min(np.linalg.norm(means[a] - means[b]) for a, b in ((0, 1), (0, 2), (1, 2))) > 10 * spread
    )
    assert embedding_plot(emb, ids, tmp_path / "e.png", method="pca") == "PCA"
    assert cv2.imread(str(tmp_path / "e.png")).shape == (640, 640, 3)
    # nothing detected, or one embedding: no points to spread, and no numpy warning about it
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for n in (0, 1):
            pts, name = project_embeddings(np.zeros((n, 16)), "pca")
            assert name == "PCA" and pts.shape == (n, 2) and not pts.any()


def test_export_onnx_matches_pytorch(trained, tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    from stcmot.export import verify_onnx

    _, run = trained
    out = tmp_path / "net.onnx"
    assert (
        main(["export", "--ckpt", str(run / "checkpoints" / "last.ckpt"), "--out", str(out)]) == 0
    )
    assert "onnxruntime matches PyTorch" in capsys.readouterr().out
    net = load_model(run / "checkpoints" / "last.ckpt")
    assert verify_onnx(net, out, seed=3) < 1e-3  # fp32 graph vs eager: float rounding only
    assert (
        main(
            [
                "export",
                "--ckpt",
                str(run / "checkpoints" / "last.ckpt"),
                "--out",
                str(tmp_path / "big.onnx"),
                "--input-size",
                "96x128",
            ]
        )
        == 0
    )


def test_track_with_the_onnx_file_equals_the_checkpoint(trained, tmp_path, capsys):
    """``stcmot track --onnx`` (or the .onnx where a checkpoint goes) needs nothing beside the
    file and writes the checkpoint's fp32 tracks byte for byte; a file without stcmot's
    metadata needs the recipe; options that cannot apply are refused before any work."""
    pytest.importorskip("onnxruntime")
    import onnx

    tmp, run = trained
    ckpt, val = str(run / "checkpoints" / "last.ckpt"), str(tmp / "data" / "val")
    model = tmp_path / "m.onnx"
    assert main(["export", "--ckpt", ckpt, "--out", str(model)]) == 0
    loose = ["model.decode.score_threshold=0.02", "tracker.track_thresh=0.03"]  # barely trained
    common = ["track", "--source", val, "--no-progress", *loose]
    runs = {
        "ckpt": ["--ckpt", ckpt, "--precision", "32"],
        "onnx": ["--onnx", str(model)],
        "onnx-as-ckpt": ["--ckpt", str(model), "--device", "cpu"],
    }
    for name, args in runs.items():
        capsys.readouterr()
        assert main([*common, *args, "--out", str(tmp_path / name)]) == 0
        err = capsys.readouterr().err
        assert ("ONNX Runtime" if "onnx" in name else "PyTorch on cpu, fp32") in err
    rows = (tmp_path / "ckpt" / "synth_0000.txt").read_bytes()
    assert rows and rows.count(b"\n") > 5
    for name in ("onnx", "onnx-as-ckpt"):
        assert (tmp_path / name / "synth_0000.txt").read_bytes() == rows
    # a file exported before the metadata existed: the recipe comes from --recipe
    bare = onnx.load(str(model))
    del bare.metadata_props[:]
    onnx.save(bare, str(tmp_path / "bare.onnx"))
    assert main([*common, "--onnx", str(tmp_path / "bare.onnx"), "--out", str(tmp_path / "x")]) == 2
    assert "no stcmot metadata" in capsys.readouterr().err
    recipe = str(run / "config.yaml")
    args = ["--onnx", str(tmp_path / "bare.onnx"), "--recipe", recipe, "--out", str(tmp_path / "b")]
    assert main([*common, *args]) == 0
    assert (tmp_path / "b" / "synth_0000.txt").read_bytes() == rows
    # refused in one line, before the model is loaded and with nothing written
    for bad, words in (
        (
            ["--ckpt", ckpt, "trainer.accelerator=gpu"],
            "trainer.accelerator: tracking does not train",
        ),
        (["--ckpt", ckpt, "data.input_size=[32,32]"], "data.input_size: tracking does not use"),
        (["--onnx", str(model), "--precision", "bf16"], "runs in fp32"),
        (["--onnx", str(model), "--ckpt", ckpt], "--ckpt or --onnx, not both"),
        (["--onnx", ckpt], "--onnx: expected an .onnx file"),
    ):
        capsys.readouterr()
        assert main(["track", "--source", val, "--out", str(tmp_path / "refused"), *bad]) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1, err
    assert not (tmp_path / "refused").exists()


def test_export_refuses_deformable_convolutions(tmp_path):
    from stcmot.export import export_onnx

    net = build_model(
        "visdrone",
        [
            "model.backbone={name: dla_tiny, dcn: true}",
            "data.input_size=[64,96]",
            "model.head_conv=16",
        ],
    )
    with pytest.raises(StcmotError, match="deformable"):
        export_onnx(net, tmp_path / "x.onnx")
    assert not list(tmp_path.iterdir())
    # dcn: false keeps the DeformConv blocks (the official layout) with plain convs: exportable
    plain = build_model(
        "visdrone",
        [
            "model.backbone={name: dla_tiny, dcn: false}",
            "data.input_size=[64,96]",
            "model.head_conv=16",
        ],
    )
    assert export_onnx(plain, tmp_path / "plain.onnx").stat().st_size > 0


def test_track_a_video_file(trained, tmp_path):
    import cv2

    tmp, run = trained
    seq = load_sequences_first(tmp / "data" / "val")
    video = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 30, seq.image_size)
    for f in range(1, seq.num_frames + 1):
        writer.write(cv2.imread(str(seq.frame_path(f))))
    writer.release()
    out = tmp_path / "res"
    code = main(
        [
            "track",
            "--checkpoint",
            str(run / "checkpoints" / "last.ckpt"),
            "--source",
            str(video),
            "--out",
            str(out),
            "--no-progress",
            "--format",
            "mot",
            "tracker.track_thresh=0.01",
            "tracker.new_track_thresh=0.01",
            "tracker.low_thresh=0.005",
        ]
    )
    assert code == 0 and (out / "clip.txt").is_file()
    rows = np.loadtxt(out / "clip.txt", delimiter=",", ndmin=2)
    if len(rows):
        assert (
            rows.shape[1] == 10 and rows[:, 0].max() <= seq.num_frames and (rows[:, 7:] == -1).all()
        )


def load_sequences_first(root):
    from stcmot import load_sequences

    return load_sequences(root)[0]


def test_a_fit_that_does_not_learn_says_so_in_one_line(tmp_path, capsys):
    """A network that cannot learn (a learning rate of 1e-9) ends with a flat heatmap loss and
    F1 0: `stcmot fit` says so in one warning line with the numbers and where to read on."""
    overrides = (
        "optim.lr=1e-9",
        "trainer.max_epochs=12",  # 72 steps: the first 50 are the reference
        "trainer.limit_train_batches=null",
        "trainer.check_val_every_n_epoch=12",
        "trainer.log_every_n_steps=5",
        "eval.track_every_n_epochs=-1",
    )
    assert main(_args(tmp_path, *overrides)) == 0
    lines = [
        line
        for line in capsys.readouterr().err.splitlines()
        if line.startswith("stcmot: warning: the network is not learning")
    ]
    assert len(lines) == 1, lines
    assert "validation F1 is 0.0 % after epoch 11" in lines[0]
    assert "train/hm is" in lines[0] and "in the first 50 steps" in lines[0]
    assert "docs/troubleshooting.md" in lines[0]
    # resumed for two more epochs (no validation in them): compared with the same first steps,
    # and said again at its end
    run = tmp_path / "runs" / "fit" / "synthetic"
    assert main(["fit", "--resume", str(run), "trainer.max_epochs=14"]) == 0
    again = [line for line in capsys.readouterr().err.splitlines() if "not learning" in line]
    assert len(again) == 1 and again[0].startswith(
        "stcmot: warning: at the end of the fit, the network is not learning"
    ), again
    assert "in the first 50 steps" in again[0] and "epochs 12-13" in again[0]


def test_nonfinite_loss_stops_or_skips(tmp_path):
    from omegaconf import OmegaConf

    from stcmot.config import load_recipe
    from stcmot.lit import STCMOTModule

    def module(policy):
        cfg = load_recipe(
            "synthetic",
            [
                "model.backbone={name: tiny}",
                "model.head_conv=16",
                "data.input_size=[64,96]",
                f"optim.nonfinite={policy}",
                "data.classes=[1,4,5,6,9]",
                "data.num_classes=5",
            ],
        )
        return STCMOTModule.from_recipe(OmegaConf.to_container(cfg), [3, 3, 3, 3, 3])

    k = 8
    frame = {
        "image": torch.full((2, 3, 64, 96), float("nan")),  # a corrupt batch
        "hm": torch.zeros(2, 5, 16, 24),
        "wh": torch.ones(2, k, 2),
        "reg": torch.zeros(2, k, 2),
        "ind": torch.zeros(2, k, dtype=torch.long),
        "mask": torch.zeros(2, k, dtype=torch.uint8),
        "ids": torch.full((2, k), -1),
        "cls": torch.zeros(2, k, dtype=torch.long),
        "ignore": torch.zeros(2, 16, 24),
    }
    frame["hm"][:, 0, 3, 3] = 1.0
    batch = {"prev": frame, "cur": frame}
    with pytest.raises(StcmotError, match="non-finite loss at epoch 0 step 0"):
        module("stop").training_step(batch, 0)
    with pytest.warns(UserWarning, match="batch skipped"):
        assert module("skip").training_step(batch, 0) is None


def test_channels_last_and_centre_only_box_heads_give_the_same_loss_and_gradients(tmp_path):
    # model.channels_last runs the network on NHWC tensors (a speed option): same numbers
    from omegaconf import OmegaConf

    from stcmot.config import load_recipe
    from stcmot.lit import STCMOTModule

    def module(channels_last):
        cfg = load_recipe(
            "synthetic",
            [
                "model.backbone={name: tiny}",
                "model.head_conv=16",
                "data.input_size=[64,96]",
                f"model.channels_last={channels_last}",
            ],
        )
        torch.manual_seed(0)
        m = STCMOTModule.from_recipe(OmegaConf.to_container(cfg), [3] * 10)
        m.setup("fit")
        return m

    k = 8
    g = torch.Generator().manual_seed(1)
    frame = {
        "image": torch.rand((2, 3, 64, 96), generator=g),
        "hm": torch.zeros(2, 10, 16, 24),
        "wh": torch.full((2, k, 2), 3.0),
        "reg": torch.full((2, k, 2), 0.5),
        "ind": torch.arange(2 * k).reshape(2, k) * 7,
        "mask": torch.ones(2, k, dtype=torch.uint8),
        "ids": torch.arange(2 * k).reshape(2, k) % 3,
        "cls": torch.arange(2 * k).reshape(2, k) % 10,
        "ignore": torch.zeros(2, 16, 24),
    }
    frame["hm"][:, 3, 5, 7] = 1.0
    batch = {"prev": frame, "cur": frame}
    plain, nhwc = module(False), module(True)
    conv = next(p for p in nhwc.net.parameters() if p.dim() == 4)
    assert conv.is_contiguous(memory_format=torch.channels_last) and not conv.is_contiguous()
    losses, grads = [], []
    for m in (plain, nhwc):
        loss = m.training_step(batch, 0)
        loss.backward()
        losses.append(loss.detach())
        grads.append(
            torch.cat([p.grad.reshape(-1) for p in m.net.parameters() if p.grad is not None])
        )
    assert torch.isfinite(losses[0])
    torch.testing.assert_close(losses[1], losses[0], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(grads[1], grads[0], rtol=1e-4, atol=1e-5)

    # the training step evaluates wh/reg at the object centres only: the same loss and
    # gradients as the loss read from the whole maps (the validation forward)
    from stcmot.ops import _plain_branch

    assert _plain_branch(plain.net.det.wh) is not None  # the fast path, not the fallback
    assert "wh_at" in plain._step(batch, with_id=True, training=True)[2]
    plain.zero_grad()
    full, terms, cur_out = plain._step(batch, with_id=True, training=False)
    assert "wh" in cur_out and "wh_at" not in cur_out
    full.backward()
    torch.testing.assert_close(full.detach(), losses[0], rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(
        torch.cat([p.grad.reshape(-1) for p in plain.net.parameters() if p.grad is not None]),
        grads[0],
        rtol=1e-4,
        atol=1e-5,
    )
    assert terms["wh"] > 0 and terms["off"] > 0


def test_drawing_a_frame_without_tracks_returns_the_image():
    # a frame with no tracks (an untrained model, an empty road) must not stop `--video`
    from stcmot.render import draw_frame, id_colors

    assert id_colors(np.zeros(0, np.int64)).shape == (0, 3)
    assert id_colors(np.array([1, 2])).shape == (2, 3)
    image = np.full((20, 30, 3), 7, np.uint8)
    out = draw_frame(image, np.zeros((0, 4)), np.zeros(0, np.int64), {})
    np.testing.assert_array_equal(out, image)


def test_ema_average_follows_its_recursion():
    # optim.ema_decay: a_0 = w_0, then a_n = a_(n-1) + (1 - d_n) (w_n - a_(n-1)) with
    # d_n = min(decay, (1 + n) / (10 + n)); BatchNorm's statistics are averaged, its counter not
    from torch.optim.swa_utils import AveragedModel

    from stcmot.callbacks import ema_average

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(3, 2), torch.nn.BatchNorm1d(2))
    avg = AveragedModel(net, multi_avg_fn=ema_average(0.5), use_buffers=True)
    expected = None
    for n in range(6):
        with torch.no_grad():
            for t in [*net.parameters(), net[1].running_mean]:
                t.copy_(torch.randn_like(t))
        net[1].num_batches_tracked.fill_(10 * n)
        now = [t.clone() for t in [*net.parameters(), net[1].running_mean]]
        if expected is None:
            expected = now
        else:
            d = min(0.5, (1 + n) / (10 + n))
            expected = [a + (1 - d) * (w - a) for a, w in zip(expected, now, strict=True)]
        avg.update_parameters(net)
    got = [*avg.module.parameters(), avg.module[1].running_mean]
    for g, e in zip(got, expected, strict=True):
        torch.testing.assert_close(g, e)
    assert int(avg.module[1].num_batches_tracked) == 50


def _last_val_hm(run) -> float:
    rows = list(csv.DictReader(open(run / "logs" / "version_0" / "metrics.csv")))
    return [float(r["val/hm"]) for r in rows if r.get("val/hm")][-1]


def test_ema_fit_saves_the_average_and_the_training_weights(tmp_path, capsys):
    args = _args(tmp_path, "optim.ema_decay=0.9", "trainer.limit_train_batches=3")
    assert main(args) == 0
    run = tmp_path / "runs" / "fit" / "synthetic"
    last = run / "checkpoints" / "last.ckpt"
    # validation during the fit ran with the average: `stcmot validate` of the checkpoint
    # (whose state_dict is the average) on the same split logs the same heatmap loss
    assert main(["validate", *args[1:], "--ckpt", str(last)]) == 0
    during_fit = _last_val_hm(run)
    assert _last_val_hm(tmp_path / "runs" / "validate" / "synthetic") == pytest.approx(
        during_fit, rel=1e-5
    )
    ckpt = torch.load(last, map_location="cpu", weights_only=False)
    avg, current = ckpt["state_dict"], ckpt["current_model_state"]
    assert avg.keys() == current.keys()
    key = "net.det.hm.0.weight"
    assert not torch.equal(avg[key], current[key])  # the average lags the training weights
    # the trained model is the average
    assert torch.equal(load_model(last).det.hm[0].weight, avg[key])
    # a resume cannot turn the average off (it would train on from the averaged weights)
    config = (run / "config.yaml").read_text()
    capsys.readouterr()
    code = main(["fit", "--resume", str(run), "optim.ema_decay=null", "trainer.max_epochs=2"])
    err = capsys.readouterr().err
    assert code == 2 and "optim.ema_decay: the run was trained with optim.ema_decay=0.9" in err
    assert (run / "config.yaml").read_text() == config  # nothing written


def test_ema_decay_is_checked_with_the_recipe():
    from stcmot.config import load_recipe
    from stcmot.errors import RecipeError

    with pytest.raises(RecipeError) as info:
        load_recipe("synthetic", ["optim.ema_decay=1.5"])
    assert info.value.field == "optim.ema_decay" and "strictly between 0 and 1" in str(info.value)
    assert load_recipe("synthetic", ["optim.ema_decay=0.999"]).optim.ema_decay == 0.999
