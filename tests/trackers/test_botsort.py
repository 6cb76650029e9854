"""BoT-SORT: the official outputs row for row, the x, y, w, h Kalman filter against one official
filter per track, and the appearance and camera-motion paths where they must matter.

The golden tracks (``$STCMOT_TRACKERS_GOLDEN``, default ``../shared/data/trackers-golden``; the
tests skip when it is absent) are what NirAharon/BoT-SORT@2519854 ``tracker/bot_sort.py`` returns,
unchanged, for seeded noisy detections of four UAVDT training sequences: ``BoTSORT(args,
frame_rate=30)`` with the ``tools/track.py`` defaults, ``with_reid=False``, ``cmc_method="none"``,
``mot20=False``, one ``update`` per frame (an empty (0, 5) array for a frame without boxes) with
float64 ``x1, y1, x2, y2, score`` rows in file order; every returned track written as ``frame,
id, x, y, w, h, score`` with 4 decimals.
"""

from __future__ import annotations

import inspect
import os

import numpy as np
import pytest
from conftest import REPO
from scipy.linalg import cho_factor, cho_solve

from stcmot.detections import Detections
from stcmot.errors import StcmotError
from stcmot.trackers import TRACKERS, build
from stcmot.trackers.cmc import warp_xywh_states
from stcmot.trackers.kalman import XYWHKalmanFilter, xywh_to_xyxy, xyxy_to_xywh

# rows / distinct ids of the official outputs (the golden README's table)
GOLDEN_ROWS = {
    "M0402": (8310, 136), "M0207": (901, 62), "M0301": (1318, 80), "M0101": (4429, 73),
    "M0603": (37221, 302), "M1005": (9051, 156),  # added later (the README of the folder)
}  # fmt: skip


@pytest.fixture(scope="module")
def golden_root():
    root = os.environ.get(
        "STCMOT_TRACKERS_GOLDEN", REPO.parent / "shared" / "data" / "trackers-golden"
    )
    root = type(REPO)(root)
    if not (root / "botsort").is_dir() or not (root / "dets").is_dir():
        pytest.skip(f"official tracker outputs not found at {root} (set STCMOT_TRACKERS_GOLDEN)")
    return root


def _run_golden(root, seq):
    """Step a default ``botsort`` through every frame of the sequence's detections (an empty
    (0, 5) array for a frame without any); rows ``frame, id, x, y, w, h, score``."""
    dets = np.loadtxt(root / "dets" / f"{seq}.txt", delimiter=",", ndmin=2)
    tracker = build("botsort")
    rows = []
    for f in range(1, int(dets[:, 0].max()) + 1):
        d = dets[dets[:, 0] == f]  # x, y, w, h -> x1, y1, x2, y2, score, in file order
        arr = np.column_stack([d[:, 2], d[:, 3], d[:, 2] + d[:, 4], d[:, 3] + d[:, 5], d[:, 6]])
        tracks = tracker.update(arr)
        b = tracks.boxes.astype(np.float64)
        rows.append(
            np.column_stack(
                [np.full(len(b), f), tracks.ids, b[:, :2], b[:, 2:] - b[:, :2], tracks.scores]
            )
        )
    return np.concatenate(rows)


@pytest.mark.integration
@pytest.mark.parametrize("seq", sorted(GOLDEN_ROWS))
def test_reproduces_official_outputs_row_for_row(golden_root, seq):
    """Every official row: the same frame and id in the same order, the same box and score.

    Boxes agree to 5e-4 px, the precision of the library's float32 boxes (inputs and outputs;
    the official code runs in float64 and its files have 4 decimals): the largest difference
    over the four sequences is 1.4e-4 px. Scores are the matched detection's, to 4 decimals."""
    gold = np.loadtxt(golden_root / "botsort" / f"{seq}.txt", delimiter=",", ndmin=2)
    assert (len(gold), len(np.unique(gold[:, 1]))) == GOLDEN_ROWS[seq]
    ours = _run_golden(golden_root, seq)
    assert len(ours) == len(gold)
    np.testing.assert_array_equal(ours[:, :2], gold[:, :2])  # frame, id: every row, in order
    np.testing.assert_allclose(ours[:, 2:6], gold[:, 2:6], rtol=0, atol=5e-4)
    np.testing.assert_allclose(ours[:, 6], gold[:, 6], rtol=0, atol=5e-5)


# ---- the Kalman filter -------------------------------------------------------------------------
class RefXYWH:
    """One track's filter with the official equations (BoT-SORT ``kalman_filter.py``: sizes
    scale the noise, Cholesky solve, ``P - K S K'`` by ``multi_dot``), written from the paper's
    description; shares no code with stcmot."""

    wp, wv = 1.0 / 20, 1.0 / 160

    def __init__(self):
        self.F = np.eye(8)
        self.F[:4, 4:] = np.eye(4)
        self.H = np.eye(4, 8)

    def initiate(self, z):
        w, h = z[2], z[3]
        std = [2 * self.wp * w, 2 * self.wp * h] * 2 + [10 * self.wv * w, 10 * self.wv * h] * 2
        return np.r_[z, np.zeros(4)], np.diag(np.square(std))

    def predict(self, mean, cov):
        w, h = mean[2], mean[3]
        std = [self.wp * w, self.wp * h] * 2 + [self.wv * w, self.wv * h] * 2
        q = np.diag(np.square(std))
        return mean @ self.F.T, (self.F @ cov).T.T @ self.F.T + q

    def update(self, mean, cov, z):
        w, h = mean[2], mean[3]
        r = np.diag(np.square([self.wp * w, self.wp * h] * 2))
        s = np.linalg.multi_dot((self.H, cov, self.H.T)) + r
        gain = cho_solve(cho_factor(s, lower=True, check_finite=False), (cov @ self.H.T).T).T
        mean = mean + (z - self.H @ mean) @ gain.T
        return mean, cov - np.linalg.multi_dot((gain, s, gain.T))


def test_xywh_filter_is_bit_identical_to_one_official_filter_per_track():
    rng = np.random.default_rng(0)
    n = 50
    z0 = np.column_stack([rng.uniform(0, 1000, (n, 2)), rng.uniform(5, 120, (n, 2))])
    kf, ref = XYWHKalmanFilter(), RefXYWH()
    mean, cov = kf.initiate(z0)
    states = [ref.initiate(z) for z in z0]
    for _ in range(20):
        mean, cov = kf.predict(mean, cov)
        states = [ref.predict(m, c) for m, c in states]
        z = mean[:, :4] + rng.normal(0, 3, (n, 4))
        mean, cov = kf.update(mean, cov, z)
        states = [ref.update(m, c, zi) for (m, c), zi in zip(states, z, strict=True)]
        np.testing.assert_array_equal(mean, np.array([m for m, _ in states]))
        np.testing.assert_array_equal(cov, np.array([c for _, c in states]))


def test_xywh_boxes_and_warp():
    box = np.array([[100.0, 50, 140, 130]])
    z = xyxy_to_xywh(box)
    np.testing.assert_array_equal(z, [[120, 90, 40, 80]])
    np.testing.assert_array_equal(xywh_to_xyxy(z), box)
    kf = XYWHKalmanFilter()
    mean, cov = kf.initiate(z)
    mean[0, 4:] = [3.0, 0, 1, 2]
    a = np.array([[0.0, -2, 10], [2, 0, 20]])  # rotate 90 deg, scale 2, shift
    m2, c2 = warp_xywh_states(mean, cov, a)
    np.testing.assert_allclose(m2[0, :2], a[:, :2] @ mean[0, :2] + a[:, 2])
    np.testing.assert_allclose(m2[0, 2:], [80, 160, 0, 6, 2, 4])  # sizes scale, no swap
    assert np.allclose(c2, c2.transpose(0, 2, 1)) and c2[0, 0, 0] == pytest.approx(4 * cov[0, 1, 1])
    m3, c3 = warp_xywh_states(mean, cov, np.array([[1.0, 0, 5], [0, 1, -3]]))
    np.testing.assert_allclose(xywh_to_xyxy(m3), box + [5, -3, 5, -3])
    np.testing.assert_allclose(c3, cov)
    # a warped (coupled) state takes the general update and still agrees with a solve
    m4, c4 = kf.update(m2, c2, m2[:, :4] + 1.0)
    s = c2[0, :4, :4] + np.diag(np.square(np.array([80, 160, 80, 160]) / 20))
    gain = c2[0, :, :4] @ np.linalg.inv(s)
    np.testing.assert_allclose(m4[0], m2[0] + gain @ np.ones(4))
    np.testing.assert_allclose(c4[0], c2[0] - gain @ s @ gain.T, atol=1e-9)


# ---- parameters and behaviour ------------------------------------------------------------------
def test_defaults_are_official():
    p = inspect.signature(TRACKERS.get("botsort")).parameters
    official = {  # NirAharon/BoT-SORT tools/track.py and tracker/bot_sort.py
        "track_high_thresh": 0.6,
        "track_low_thresh": 0.1,
        "new_track_thresh": 0.7,
        "track_buffer": 30,
        "match_thresh": 0.8,
        "proximity_thresh": 0.5,
        "appearance_thresh": 0.25,
        "mot20": False,
        "frame_rate": 30,
        "low_match_thresh": 0.5,
        "unconfirmed_thresh": 0.7,
        "feature_momentum": 0.9,
        "output_unconfirmed": True,
    }
    assert {k: p[k].default for k in official} == official
    assert p["cmc"].default == "none" and p["with_reid"].default is None
    assert build("botsort", track_buffer=30, frame_rate=10).max_time_lost == 10


def _box(x, y=100.0, w=40.0, h=80.0, score=0.9):
    return [x, y, x + w, y + h, score, 0]


def test_unconfirmed_tracks_are_reported_as_official():
    """A new track is reported in its birth frame (official: no ``is_activated`` filter) and
    removed when not matched in the next frame; ``output_unconfirmed=False`` hides it."""
    official, confirmed = build("botsort"), build("botsort", output_unconfirmed=False)
    frames = [[_box(100)], [_box(100), _box(400)], [_box(100)], [_box(100), _box(400)]]
    got = [
        (official.update(np.array(d)).ids.tolist(), confirmed.update(np.array(d)).ids.tolist())
        for d in frames
    ]
    assert got == [([1], [1]), ([1, 2], [1]), ([1], [1]), ([1, 3], [1])]


def test_score_bands_and_new_track_threshold():
    t = build("botsort")
    # 0.6 is in neither band; 0.65 is high but below new_track_thresh 0.7; 0.7 starts a track
    out = t.update(np.array([_box(0, score=0.6), _box(200, score=0.65), _box(400, score=0.7)]))
    assert out.det_index.tolist() == [2]
    # a low-score box (0.1 < s < 0.6) keeps a tracked track; a box <= 0.1 is dropped
    out = t.update(np.array([_box(402, score=0.3), _box(0, score=0.1)]))
    assert out.ids.tolist() == [1] and out.det_index.tolist() == [0]
    assert out.scores.tolist() == pytest.approx([0.3])


def _bounce(n=40, speed=2.0, size=80.0):
    """Two boxes that approach, meet in the same place at frame n/2 and bounce back."""
    out = []
    for f in range(n):
        d = f if f <= n // 2 else n - f
        xa, xb = 100 + speed * d, 100 + speed * n - speed * d
        out.append(np.array([_box(xa, w=size, h=size), _box(xb, w=size, h=size)]))
    return out


def test_appearance_keeps_ids_of_look_alike_crossing_objects():
    """Two objects meet and bounce back: motion alone swaps their ids, the embeddings the
    detections carry keep them (with_reid unset: used because they are there)."""
    emb = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]], np.float32)  # A, B
    reid, motion = build("botsort"), build("botsort")
    ids_reid, ids_motion = [], []
    for dets in _bounce():
        tr = reid.update(Detections.from_array(dets, emb))
        tm = motion.update(dets)
        ids_reid.append(tr.ids[np.argsort(tr.det_index)].tolist())  # ids of [A, B]
        ids_motion.append(tm.ids[np.argsort(tm.det_index)].tolist())
    assert all(i == [1, 2] for i in ids_reid), ids_reid
    assert ids_motion[-1] == [2, 1]  # swapped at the meeting
    # with_reid=False ignores the embeddings: the motion-only result
    off = build("botsort", with_reid=False)
    ids_off = []
    for dets in _bounce():
        to = off.update(Detections.from_array(dets, emb))
        ids_off.append(to.ids[np.argsort(to.det_index)].tolist())
    assert ids_off == ids_motion


def _matched_to_first_track(dx_alike, cos_alike, **params):
    """A track at x = 100 meets two near boxes: X (2 px away, another embedding) and Y
    (``dx_alike`` px away, cosine ``cos_alike`` with the track's embedding). Which one it
    takes: "X" (motion: the larger IoU) or "Y" (appearance)."""
    t = build("botsort", **params)
    e = np.array([[1.0, 0, 0]], np.float32)
    t.update(Detections.from_array(np.array([_box(100)]), e))
    emb = np.array([[0.0, 1, 0], [cos_alike, np.sqrt(1 - cos_alike**2), 0]], np.float32)
    out = t.update(Detections.from_array(np.array([_box(102), _box(100 + dx_alike)]), emb))
    return "XY"[int(out.det_index[out.ids == 1][0])]


def test_appearance_is_gated_by_proximity_and_threshold():
    """The half cosine distance replaces the motion cost only for pairs with ``1 - IoU <=
    proximity_thresh`` and half cosine distance ``<= appearance_thresh``."""
    # Y at 10 px: IoU 31/51 = 0.61 (+1 pixel convention), the same embedding: appearance wins
    assert _matched_to_first_track(10, 1.0) == "Y"
    assert _matched_to_first_track(10, 1.0, with_reid=False) == "X"
    # Y at 16 px: IoU 25/57 = 0.44, too far for appearance (proximity_thresh 0.5)
    assert _matched_to_first_track(16, 1.0) == "X"
    assert _matched_to_first_track(16, 1.0, proximity_thresh=0.6) == "Y"
    # cosine 0.8: half distance 0.1, below X's motion cost 1 - (39/43) 0.9 = 0.18; gated by
    # appearance_thresh 0.05; cosine 0.4 (half distance 0.3 > 0.25) is gated at the default
    assert _matched_to_first_track(10, 0.8) == "Y"
    assert _matched_to_first_track(10, 0.8, appearance_thresh=0.05) == "X"
    assert _matched_to_first_track(10, 0.4) == "X"


def test_feature_moving_average_is_official():
    t = build("botsort")
    box = np.array([_box(100)])
    e1, e2 = np.array([[1.0, 0, 0]], np.float32), np.array([[0.0, 3, 0]], np.float32)
    t.update(Detections.from_array(box, e1))
    t.update(Detections.from_array(box, e2))  # normalised to (0, 1, 0) first
    feat = t._pools[0]["feat"][0]
    expected = 0.9 * np.array([1.0, 0, 0]) + 0.1 * np.array([0.0, 1, 0])
    np.testing.assert_allclose(feat, expected / np.linalg.norm(expected), atol=1e-6)
    # a low-score match carries no appearance (official: only high boxes are embedded)
    t.update(Detections.from_array(np.array([_box(100, score=0.3)]), np.array([[0, 0, 1.0]])))
    np.testing.assert_allclose(t._pools[0]["feat"][0], feat)


def test_with_reid_true_needs_embeddings_and_one_size():
    t = build("botsort", with_reid=True)
    with pytest.raises(StcmotError, match="with_reid"):
        t.update(np.array([_box(0)]))
    assert len(t.update(np.zeros((0, 6)))) == 0  # an empty frame needs none
    t = build("botsort")
    t.update(Detections.from_array(np.array([_box(0)]), np.ones((1, 4), np.float32)))
    with pytest.raises(StcmotError, match="size"):
        t.update(Detections.from_array(np.array([_box(0)]), np.ones((1, 8), np.float32)))
    t.reset()
    assert t.update(Detections.from_array(np.array([_box(0)]), np.ones((1, 8)))).ids.tolist() == [1]


def test_frames_without_embeddings_fall_back_to_motion():
    """Embeddings in some frames only: a track born without one gets it from its next
    high-score match; meanwhile association is by motion alone."""
    t = build("botsort")
    t.update(np.array([_box(100)]))
    out = t.update(Detections.from_array(np.array([_box(102)]), np.array([[0, 1.0, 0]])))
    assert out.ids.tolist() == [1] and t._pools[0]["has_feat"].tolist() == [True]
    out = t.update(np.array([_box(104)]))
    assert out.ids.tolist() == [1]


def test_per_class_pools_and_reset():
    t = build("botsort", per_class=True)
    dets = np.array([_box(100), _box(100)])
    dets[1, 5] = 1  # class 1
    assert t.update(dets).ids.tolist() == [1, 2]
    out = t.update(dets + [2, 0, 2, 0, 0, 0])
    assert out.ids.tolist() == [1, 2] and out.classes.tolist() == [0, 1]
    t.reset()
    assert t.update(dets[:1]).ids.tolist() == [1]


def _panning_video(n=30, seed=0):
    """Static objects seen by a camera that jumps by 25-40 px between frames (test_cmc.py's
    shaky camera)."""
    from test_cmc import _shaky_video

    return _shaky_video(n, seed)


def test_camera_motion_keeps_ids_on_a_shaking_camera():
    pytest.importorskip("cv2")
    frames, dets = _panning_video()
    reported, created = {}, {}
    for cmc in ("none", "sparse"):
        t = build("botsort", cmc=cmc)
        reported[cmc] = [t.update(d, img).ids.tolist() for img, d in zip(frames, dets, strict=True)]
        created[cmc] = t._next_id - 1
    assert all(ids == [1, 2, 3, 4, 5] for ids in reported["sparse"])  # every object, every frame
    assert created["sparse"] == 5
    # IoU-only: the objects are lost at each jump and new tracks keep starting (id switches)
    assert created["none"] > 15


# ---- integration: detection files, recipes, fit's validation tracking, checkpoints -------------
@pytest.fixture(scope="module")
def synth_dets(tmp_path_factory):
    """Two synthetic sequences and GT-derived detection files (10 % dropped, jittered)."""
    from stcmot import load_sequences
    from stcmot.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("botsort")
    synthesize(root / "data", SynthConfig(sequences=2, frames=12, size=(320, 192), seed=4))
    (root / "dets").mkdir()
    rng = np.random.default_rng(0)
    for s in load_sequences(root / "data"):
        a = s.annotations
        keep = rng.random(len(a)) > 0.1
        n = int(keep.sum())
        boxes = a.boxes[keep] + rng.normal(0, 0.5, (n, 4))
        rows = np.column_stack(
            [a.frame[keep], -np.ones(n), boxes, rng.uniform(0.6, 1.0, n), a.category[keep]]
        )
        np.savetxt(root / "dets" / f"{s.name}.txt", rows, fmt="%.3f", delimiter=",")
    return root


def test_track_detection_files_with_overrides_then_eval(synth_dets, tmp_path, capsys):
    import json

    from stcmot.cli import main

    out = tmp_path / "res"
    args = ["track", "--detections", str(synth_dets / "dets"), "--out", str(out), "--no-progress"]
    assert (
        main([*args, "--tracker", "botsort", "tracker.match_thresh=0.7", "tracker.per_class=true"])
        == 0
    )
    assert sorted(p.name for p in out.iterdir()) == ["synth_0000.txt", "synth_0001.txt"]
    report = tmp_path / "m.json"
    capsys.readouterr()
    assert (
        main(
            ["eval", "--gt", str(synth_dets / "data"), "--results", str(out), "--json", str(report)]
        )
        == 0
    )
    m = json.loads(report.read_text())["overall"]
    assert 30 < m["MOTA"] <= 100 and m["TP"] > 0
    # a misspelt option is refused with did-you-mean; with_reid=true needs embeddings
    args.append("--overwrite")  # the runs below write into the same folder again
    assert main([*args, "--tracker", "botsort", "tracker.match_tresh=0.7"]) == 2
    assert "match_thresh" in capsys.readouterr().err
    assert main([*args, "--tracker", "botsort", "tracker.with_reid=true"]) == 2
    assert "embeddings" in capsys.readouterr().err


def test_recipe_tracker_section():
    from stcmot import load_recipe

    cfg = load_recipe("visdrone", ["tracker={name: botsort, proximity_thresh: 0.4, cmc: sparse}"])
    t = TRACKERS.build(cfg.tracker)
    assert type(t).__name__ == "BoTSORT" and t.proximity_thresh == 0.4 and t.cmc is not None


def test_fit_validation_tracking_and_checkpoint_tracking(tmp_path, capsys):
    """The recipe's ``tracker:`` section runs in fit's validation tracking; the checkpoint's
    detections then carry embeddings (used for appearance) and the frames feed the CMC."""
    import csv

    from stcmot import track
    from stcmot.cli import main
    from stcmot.models import load_model

    spec = (
        "tracker={name: botsort, track_high_thresh: 0.03, new_track_thresh: 0.03, "
        "track_low_thresh: 0.01, cmc: sparse}"
    )
    fit = [
        "fit",
        "--recipe",
        "synthetic",
        f"data.train={tmp_path}/data/train",
        f"data.val={tmp_path}/data/val",
        "data.synth={sequences: 1, frames: 6, size: [320, 192], seed: 2}",
        "data.input_size=[64,96]",
        "data.batch_size=2",
        "model.backbone={name: tiny}",
        "model.head_conv=16",
        "model.decode.score_threshold=0.02",
        "trainer.max_epochs=1",
        "trainer.limit_train_batches=1",
        "trainer.limit_val_batches=1",
        "trainer.log_every_n_steps=1",
        "trainer.check_val_every_n_epoch=1",
        "callbacks.progress_bar=none",
        f"run.root={tmp_path}/runs",
        spec,
    ]
    assert main(fit) == 0
    run = tmp_path / "runs" / "fit" / "synthetic"
    rows = list(csv.DictReader(open(run / "logs" / "version_0" / "metrics.csv")))
    assert [r for r in rows if r.get("val/MOTA")]  # validation tracking ran, with botsort
    ckpt = run / "checkpoints" / "last.ckpt"
    out = tmp_path / "tracked"
    val = tmp_path / "data" / "val"
    args = ["track", "--ckpt", str(ckpt), "--source", str(val), "--out", str(out)]
    assert main([*args, "--no-progress", "tracker.appearance_thresh=0.3"]) == 0
    assert (out / "synth_0000.txt").stat().st_size > 0
    net = load_model(ckpt)
    net.configure_decode({"score_threshold": 0.02})
    tracker = TRACKERS.build(dict(net.recipe["tracker"]))
    (src,) = track.model_sources(val)
    track.track_source(src, tracker, net, progress=False)
    assert tracker.cmc is not None and tracker.num_tracks > 0
    assert tracker._pools[0]["has_feat"].all()  # every track holds the network's embedding


def _run_stream(frames, emb_seed=None, **params):
    rng = np.random.default_rng(emb_seed)
    t = build("botsort", **params)
    out = []
    for d in frames:
        if emb_seed is not None:  # random look-alikes: the appearance gate opens for some pairs
            d = Detections.from_array(d, rng.normal(size=(len(d), 2)).astype(np.float32))
        out.append(t.update(d).as_array())
    return out


@pytest.mark.parametrize("emb_seed", [None, 3])
def test_either_frame_path_gives_the_same_tracks(emb_seed, monkeypatch):
    """Large frames compute costs from the overlapping pairs or in row blocks, small ones from
    one dense matrix: the same tracks, with and without appearance."""
    from _noisy_dets import synthetic_detections

    from stcmot.trackers import matching

    # every object with a look-alike 6 px beside it: near competitors, where appearance decides
    frames = [
        np.concatenate([d, d + [6, 0, 6, 0, 0, 0]]) for d in synthetic_detections(120, 15, 11)
    ]
    monkeypatch.setattr(matching, "DENSE_PAIRS", 1 << 30)
    dense = _run_stream(frames, emb_seed)
    monkeypatch.setattr(matching, "DENSE_PAIRS", 0)
    sparse = _run_stream(frames, emb_seed)
    assert sum(map(len, dense)) > 300
    for a, b in zip(dense, sparse, strict=True):
        np.testing.assert_array_equal(a, b)
    if emb_seed is not None:  # the embeddings changed some association
        motion = _run_stream(frames)
        assert any(a.shape != m.shape or (a != m).any() for a, m in zip(dense, motion, strict=True))
