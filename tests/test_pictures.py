"""The pictures a researcher looks at: the embedding plot coloured by ground-truth identity
with its nearest-neighbour separation number, and a run's training curves."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stcmot.render import (
    embedding_plot,
    id_colors,
    matched_gt_ids,
    nearest_neighbour_accuracy,
    training_curves,
)


def test_each_tracked_box_gets_the_ground_truth_identity_it_overlaps():
    gt_frames = np.array([1, 1, 2])
    gt_ids = np.array([7, 9, 7])
    gt_boxes = np.array([[0, 0, 10, 10], [50, 50, 10, 10], [2, 0, 10, 10]], float)
    frames = np.array([1, 1, 2, 2])
    boxes = np.array([[51, 50, 10, 10], [1, 0, 10, 10], [2, 1, 10, 10], [80, 80, 5, 5]], float)
    np.testing.assert_array_equal(
        matched_gt_ids(frames, boxes, gt_frames, gt_ids, gt_boxes), [9, 7, 7, -1]
    )


def test_nearest_neighbour_accuracy_counts_by_hand():
    # two tight clusters, labelled 0 and 1; the fifth box sits in cluster 0 but says 1
    x = np.array([[1, 0], [0.99, 0.1], [0, 1], [0.1, 0.99], [0.98, 0.05]])
    acc, n = nearest_neighbour_accuracy(x, np.array([0, 0, 1, 1, 1]))
    # cosine nearest of each: 1->5 (0 vs 1, miss), 2->5 (cos 0.9988 > 0.995 to 1: miss),
    # 3->4 hit, 4->3 hit, 5->2 (1 vs 0, miss)
    assert n == 5 and acc == pytest.approx(2 / 5)
    acc, n = nearest_neighbour_accuracy(x, np.array([0, 0, 1, 1, -1]))  # -1: not matched
    assert n == 4 and acc == 1.0
    assert np.isnan(nearest_neighbour_accuracy(x[:2], np.array([0, 1]))[0])


def test_the_embedding_plot_shows_each_identity_in_its_colour(tmp_path):
    rng = np.random.default_rng(0)
    emb = np.concatenate([rng.normal(0, 0.05, (20, 8)) + 1, rng.normal(0, 0.05, (20, 8)) - 1])
    labels = np.repeat([3, 11], 20)
    path = tmp_path / "e.png"
    assert embedding_plot(emb, labels, path, method="pca", size=200, note="x") == "PCA"
    img = cv2.imread(str(path))
    assert img.shape == (200, 200, 3)
    for c in id_colors(np.array([3, 11])):
        assert int((np.abs(img.astype(int) - c.astype(int)).sum(-1) < 10).sum()) > 20
    name = embedding_plot(emb, labels, tmp_path / "t.png", method="tsne", size=200)
    assert name == "t-SNE" and cv2.imread(str(tmp_path / "t.png")) is not None


def test_training_curves_of_a_run(tmp_path):
    run = tmp_path / "run"
    (run / "logs" / "version_0").mkdir(parents=True)
    (run / "logs" / "version_0" / "metrics.csv").write_text(
        "epoch,step,train/loss,train/hm,val/loss,val/f1,val/MOTA\n"
        "0,9,5.0,2.0,,,\n0,19,4.0,1.5,,,\n0,19,,,4.5,0.2,\n1,29,3.0,1.0,,,\n1,39,2.5,0.9,,,\n"
        "1,39,,,3.5,0.4,30.0\n"
    )
    out = training_curves(run)
    img = cv2.imread(str(out))
    assert out == run / "curves.png" and img.shape == (600, 900, 3)
    h, w = img.shape[:2]
    for quad in (
        img[: h // 2, : w // 2],
        img[: h // 2, w // 2 :],
        img[h // 2 :, : w // 2],
        img[h // 2 :, w // 2 :],
    ):
        assert (quad < 200).any()  # axes and curves drawn in every panel


def test_track_video_colours_by_ground_truth_and_says_the_separation(tmp_path, capsys):
    """What `stcmot track --video` does for a sequence with ground truth (its embedding step):
    tracked boxes matched to GT identities, the picture coloured by them, the number printed."""
    from stcmot.data.sequence import Annotations
    from stcmot.data.sources import Source
    from stcmot.loop import SequenceResult, _plot_embeddings

    rng = np.random.default_rng(1)
    frames = np.repeat(np.arange(1, 11), 2)  # two objects over ten frames
    gt_boxes = np.tile([[10, 10, 20, 20], [60, 30, 20, 20]], (10, 1)).astype(np.float32)
    ann = Annotations.from_arrays(
        frame=frames, track_id=np.tile([4, 8], 10), boxes=gt_boxes, category=np.ones(20, np.int64)
    )
    # each identity's embeddings near its own direction; the tracker's ids say nothing
    emb = np.where(np.tile([[1], [0]], (10, 1)), [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    emb = emb + rng.normal(0, 0.05, emb.shape)
    res = SequenceResult(
        "seq", frames, np.arange(20), gt_boxes + 1, np.ones(20), np.ones(20), 10, 0.1, emb
    )
    path = tmp_path / "seq_embeddings.png"
    acc = _plot_embeddings(Source("seq", 10, annotations=ann), res, path)
    assert acc == 1.0
    assert "nearest-neighbour GT-identity accuracy 100.0 % (20 boxes, 2 identities)" in (
        capsys.readouterr().err
    )
    img = cv2.imread(str(path))
    for c in id_colors(np.array([4, 8])):  # the two GT identities' colours are drawn
        assert int((np.abs(img.astype(int) - c.astype(int)).sum(-1) < 10).sum()) > 10

    # a short run's handful of boxes: no number, the picture and the line say why
    few = SequenceResult("seq", frames[:3], np.arange(3), gt_boxes[:3] + 1, np.ones(3),
                         np.ones(3), 2, 0.1, emb[:3])  # fmt: skip
    assert _plot_embeddings(Source("seq", 2, annotations=ann), few, tmp_path / "few.png") is None
    err = capsys.readouterr().err
    assert "too few to measure how embeddings separate identities (2 boxes, 2 identities" in err
    assert "accuracy" not in err


def test_the_curves_verb(tmp_path):
    from stcmot.cli import main

    run = tmp_path / "run"
    (run / "logs" / "version_0").mkdir(parents=True)
    (run / "logs" / "version_0" / "metrics.csv").write_text("epoch,step,train/loss\n0,1,2.0\n")
    assert main(["curves", str(run), "--out", str(tmp_path / "c.png")]) == 0
    assert cv2.imread(str(tmp_path / "c.png")) is not None
    assert main(["curves", str(tmp_path / "nothing")]) == 2


def test_video_codecs_are_tried_in_order_and_a_wrong_one_is_one_line(tmp_path):
    """auto takes the first codec this OpenCV writes (a missing H.264 encoder falls through to
    VP9, then MPEG-4 Part 2); a named codec it cannot write, or an unknown name, is refused."""
    from stcmot.errors import StcmotError
    from stcmot.render import VIDEO_CODECS, check_video_codec, open_video_writer

    works = []
    for key in VIDEO_CODECS:
        try:
            works.append(check_video_codec(key))
        except StcmotError as exc:
            assert f"--video-codec {key}: this OpenCV cannot write" in exc.message
    assert "mp4v" in works  # every OpenCV build with FFmpeg writes it
    assert check_video_codec("auto") == works[0]
    writer, key = open_video_writer(tmp_path / "a.mp4", 10.0, (64, 48), "mp4v")
    writer.write(np.zeros((48, 64, 3), np.uint8))
    writer.release()
    assert (
        VIDEO_CODECS[key][1] == "MPEG-4 Part 2"
        and cv2.VideoCapture(str(tmp_path / "a.mp4")).read()[0]
    )
    with pytest.raises(StcmotError, match="--video-codec 'theora': expected auto or one of"):
        check_video_codec("theora")


def test_the_readme_figure_script_draws_the_demo_models_tracks(tmp_path):
    """docs/make_figure.py (the README's picture): four labelled frames of the bundled demo
    model's --video in a 2 x 2 grid."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs" / "make_figure.py"
    spec = importlib.util.spec_from_file_location("make_figure", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = module.make_figure("demo", tmp_path / "fig.png", frames=8)
    img = cv2.imread(str(out))
    assert img.shape == (2 * 320 + 4, 2 * 512 + 4, 3)
    # the gap between the tiles is white, the tiles are frames
    assert (img[320:324] == 255).all() and img[:320, :512].std() > 10
