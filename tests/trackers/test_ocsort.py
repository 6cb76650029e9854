"""OC-SORT against the official implementation's output rows, and its three observation-centric
parts (ORU, OCM, OCR) and the BYTE stage on small hand-made streams.

Golden rows: noahcao/OC_SORT@8462e7e (``trackers/ocsort_tracker``) run on seeded noisy
detections of six UAVDT training sequences, ``OCSort(det_thresh=0.6, max_age=30, min_hits=3,
iou_threshold=0.3, delta_t=3, asso_func="iou", inertia=0.2, use_byte=False/True)``, stepped
once per frame with float64 ``x1, y1, x2, y2, score`` rows; the call and the output
conventions are in the README of the golden folder (``STCMOT_TRACKERS_GOLDEN``, default
``../shared/data/trackers-golden``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import stcmot.trackers.ocsort as ocsort_module
from stcmot.errors import StcmotError
from stcmot.trackers import build
from stcmot.trackers.kalman import xysr_to_xyxy
from stcmot.trackers.matching import iou_matrix
from stcmot.trackers.ocsort import giou

REPO = Path(__file__).resolve().parents[2]
# frames stepped per sequence: 1 .. the last frame of <seq>_gt.txt (the golden README's table)
FRAMES = {
    "M0402": 410, "M0207": 571, "M0301": 325, "M0101": 407,
    # added later: the two streams of a 26-sequence sweep that exercise the first stage's gate
    # (a pair the direction term lifts above iou_threshold while its IoU is below it)
    "M0603": 2035, "M1005": 537,
}  # fmt: skip


@pytest.fixture(scope="module")
def golden_root() -> Path:
    root = Path(
        os.environ.get(
            "STCMOT_TRACKERS_GOLDEN", REPO.parent / "shared" / "data" / "trackers-golden"
        )
    )
    if not (root / "dets").is_dir():
        pytest.skip(f"official tracker outputs not found at {root} (set STCMOT_TRACKERS_GOLDEN)")
    return root


def _golden_run(root: Path, seq: str, **params) -> list[str]:
    """Our rows ``frame,id,x,y,w,h`` (4 decimals), written as the official outputs are."""
    d = np.loadtxt(root / "dets" / f"{seq}.txt", delimiter=",", ndmin=2)
    tracker = build("ocsort", **params)
    rows = []
    for frame in range(1, FRAMES[seq] + 1):
        x = d[d[:, 0] == frame]
        # float64 x1, y1, x2 = x + w, y2 = y + h, score, as the official code was called
        arr = np.column_stack(
            [x[:, 2], x[:, 3], x[:, 2] + x[:, 4], x[:, 3] + x[:, 5], x[:, 6], np.zeros(len(x))]
        )
        out = tracker.update(arr)
        for box, tid, det in zip(out.boxes, out.ids, out.det_index, strict=True):
            src = arr[det, :4]
            # a row is the matched input box; in a track's first frame (frames 1-3) the Kalman
            # state made from it, 1e-6 px away (w / (h + 1e-6))
            assert np.abs(box - src).max() < 1e-3
            if np.abs(box - src).max() > 1e-4:  # float32 rounding of the input is below this
                src = box.astype(np.float64)
            x1, y1, x2, y2 = src
            rows.append(f"{frame},{tid},{x1:.4f},{y1:.4f},{x2 - x1:.4f},{y2 - y1:.4f}")
    return rows


@pytest.mark.integration
@pytest.mark.parametrize("seq", list(FRAMES))
@pytest.mark.parametrize(("folder", "use_byte"), [("ocsort", False), ("ocsort-byte", True)])
def test_reproduces_the_official_rows(golden_root, seq, folder, use_byte):
    gold = [
        ",".join(line.split(",")[:6])
        for line in (golden_root / folder / f"{seq}.txt").read_text().split()
    ]
    mine = _golden_run(golden_root, seq, use_byte=use_byte)  # the defaults are the official ones
    assert mine == gold  # every row, in the same order (frame, then id)


@pytest.mark.integration
@pytest.mark.parametrize("use_byte", [False, True])
def test_large_frame_path_gives_the_same_rows(golden_root, monkeypatch, use_byte):
    # the path of frames above DENSE_PAIRS (overlapping pairs only) on the dense sequence
    monkeypatch.setattr(ocsort_module, "DENSE_PAIRS", 0)
    folder = "ocsort-byte" if use_byte else "ocsort"
    gold = [
        ",".join(line.split(",")[:6])
        for line in (golden_root / folder / "M0402.txt").read_text().split()
    ]
    assert _golden_run(golden_root, "M0402", use_byte=use_byte) == gold


# -- behaviour on small streams ----------------------------------------------------------------
def _box(cx, cy=100.0, w=40.0, h=30.0, score=0.9):
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, score, 0]


def _frames(t, boxes_per_frame):
    return [t.update(np.array(b, np.float64).reshape(-1, 6)) for b in boxes_per_frame]


def test_defaults_are_the_official_ones():
    t = build("ocsort")
    assert (t.det_thresh, t.max_age, t.min_hits, t.iou_threshold) == (0.6, 30, 3, 0.3)
    assert (t.delta_t, t.asso_func, t.inertia, t.use_byte) == (3, "iou", 0.2, False)


def test_output_lag_and_first_frame_boxes():
    t = build("ocsort")
    # frames 1-3: every matched or new track is reported; the new one with its Kalman box
    out = _frames(t, [[_box(100)]])[0]
    assert out.ids.tolist() == [1]
    np.testing.assert_allclose(out.boxes[0], _box(100)[:4], atol=1e-4)
    outs = _frames(t, [[_box(100 + 2 * f)] for f in range(1, 3)])
    assert [o.ids.tolist() for o in outs] == [[1], [1]]
    # a track born at frame 4 appears at frame 7, its 4th consecutive detection
    outs = _frames(t, [[_box(100 + 2 * f), _box(400 + 2 * f)] for f in range(3, 8)])
    assert [o.ids.tolist() for o in outs] == [[1], [1], [1], [1, 2], [1, 2]]
    assert outs[-1].boxes[1].tolist() == np.float32(_box(414)[:4]).tolist()  # the detection


def test_score_bands():
    # a score equal to det_thresh is in neither band; low scores never start tracks
    t = build("ocsort", use_byte=True)
    outs = _frames(t, [[_box(100, score=0.6), _box(300, score=0.5), _box(500, score=0.61)]])
    assert outs[0].det_index.tolist() == [2] and t.num_tracks == 1


def test_byte_stage_keeps_a_track_on_low_scores():
    boxes = [[_box(100 + 3 * f, score=0.9 if f < 5 or f > 8 else 0.3)] for f in range(12)]
    plain = [o.ids.tolist() for o in _frames(build("ocsort"), boxes)]
    byte = [o.ids.tolist() for o in _frames(build("ocsort", use_byte=True), boxes)]
    assert byte[5:9] == [[1]] * 4  # matched on the low-score boxes
    assert plain[5:9] == [[]] * 4 and plain[9:] == [[]] * 2 + [[1]]  # streak restarts: lag
    assert byte[9:] == [[1]] * 3


def test_ocr_recovers_a_track_whose_prediction_ran_away():
    # 8 px a frame to the right, then it turns back: the prediction runs on (IoU with the
    # detection < 0.3), the last observation still overlaps it (OCR keeps the id)
    t = build("ocsort")
    _frames(t, [[_box(100 + 8 * f, w=20)] for f in range(8)])
    pool = t._pools[0]
    pred, _ = t.kf.predict(pool["mean"].copy(), pool["cov"].copy())
    turned = np.array([_box(148, w=20)])
    assert iou_matrix(xysr_to_xyxy(pred), turned[:, :4])[0, 0] < 0.3
    assert iou_matrix(pool["last_obs"][:, :4], turned[:, :4])[0, 0] > 0.3
    outs = _frames(t, [[_box(148 - 8 * f, w=20)] for f in range(4)])
    assert [o.ids.tolist() for o in outs] == [[1]] * 4 and t.num_tracks == 1


def test_oru_re_estimates_the_velocity_through_a_gap():
    # 6 px a frame, unseen for 6 frames, then back: ORU re-runs the filter on the virtual line
    # between the two observations, so the velocity stays about 6 px a frame
    seen = [[_box(100 + 6 * f)] for f in range(8)]
    gap = [[] for _ in range(6)]
    back = [[_box(100 + 6 * f)] for f in range(14, 16)]
    t = build("ocsort")
    outs = _frames(t, seen + gap + back)
    assert outs[-1].ids.tolist() == [] and t.num_tracks == 1  # re-found; streak restarting
    vx = t._pools[0]["mean"][0, 4]
    assert abs(vx - 6.0) < 0.5, vx


def test_ocm_direction_term_prefers_the_consistent_direction():
    t = build("ocsort", inertia=0.2)
    # one track moving right (direction dy, dx = 0, 1) after 4 observations
    _frames(t, [[_box(100 + 10 * f)] for f in range(5)])
    pool = t._pools[0]
    np.testing.assert_allclose(pool["velocity"][0], [0.0, 1.0], atol=1e-6)
    # the cost term: ahead of the track +inertia * score / 2, behind it -inertia * score / 2
    pool["age"] += 1
    dets = np.array([_box(300)[:5], _box(20)[:5]], np.float64)
    term = t._direction_cost(pool, dets, t._previous_obs(pool))
    np.testing.assert_allclose(term[:, 0], [0.2 * 0.9 / 2, -0.2 * 0.9 / 2], atol=1e-4)


def test_giou_matches_its_definition():
    a = np.array([[0.0, 0, 10, 10]])
    b = np.array([[5.0, 0, 15, 10], [20, 0, 30, 10]])
    # (IoU - (enclosing - union) / enclosing + 1) / 2
    np.testing.assert_allclose(giou(a, b), [[(1 / 3 + 1) / 2, (0 - 10 / 30 + 1) / 2]])
    t = build("ocsort", asso_func="giou")
    outs = _frames(t, [[_box(100 + 2 * f)] for f in range(6)])
    assert outs[-1].ids.tolist() == [1]


def test_bad_options_raise():
    with pytest.raises(StcmotError, match="asso_func"):
        build("ocsort", asso_func="ciou2")
    with pytest.raises(StcmotError, match="delta_t"):
        build("ocsort", delta_t=0)


def test_camera_motion_moves_states_and_observations():
    class Pan:  # the camera pans: the scene moves 25 px to the left every frame
        def estimate(self, frame, boxes):
            return np.array([[1.0, 0, -25], [0, 1, 0]])

        def reset(self):
            pass

    xs = [400 - 25 * f for f in range(8)]  # a parked car, seen through the panning camera
    boxes = [[_box(x, w=30)] for x in xs[:4]] + [[], []] + [[_box(x, w=30)] for x in xs[6:]]
    frame = np.zeros((8, 8, 3), np.uint8)
    t = build("ocsort", cmc=Pan(), min_hits=1)
    ids = [t.update(np.array(b).reshape(-1, 6), frame).ids.tolist() for b in boxes]
    assert ids == [[1]] * 4 + [[], []] + [[1]] * 2
    np.testing.assert_allclose(t._pools[0]["mean"][0, 4], 0.0, atol=1.0)  # parked: no motion


# -- integration: the CLI, recipes and validation tracking reach it by name ---------------------
def _write_dets(path: Path, frames: list[np.ndarray]) -> None:
    """MOT-style detection rows ``frame,-1,x,y,w,h,score,class,-1,-1`` (class: VisDrone 4)."""
    rows = [
        f"{f},-1,{b[0]:.2f},{b[1]:.2f},{b[2] - b[0]:.2f},{b[3] - b[1]:.2f},{b[4]:.4f},4,-1,-1"
        for f, arr in enumerate(frames, 1)
        for b in arr
    ]
    path.write_text("\n".join(rows) + "\n")


def test_track_cli_with_tracker_overrides(tmp_path):
    from stcmot.cli import main
    from stcmot.eval.results import read_results

    # two cars, one of them low-scored in frames 6-9 (the BYTE stage keeps it)
    frames = [
        np.array([_box(100 + 3 * f)[:5], _box(300 - 2 * f, score=0.3 if 5 <= f < 9 else 0.9)[:5]])
        for f in range(14)
    ]
    (tmp_path / "dets").mkdir()
    _write_dets(tmp_path / "dets" / "seq.txt", frames)
    args = ["track", "--detections", str(tmp_path / "dets"), "--tracker", "ocsort"]
    args += ["--no-progress", "tracker.use_byte=true", "tracker.per_class=true"]
    assert main([*args, "--out", str(tmp_path / "out")]) == 0
    res = read_results(tmp_path / "out" / "seq.txt", "visdrone")
    t = build("ocsort", use_byte=True, per_class=True)
    want = [(f, i) for f, arr in enumerate(frames, 1) for i in t.update(np.round(arr, 2)).ids]
    got = sorted(zip(res.frame.tolist(), res.track_id.tolist(), strict=True))
    assert got == sorted(want) and {i for _, i in got} == {1, 2}


def test_recipe_section_and_validation_tracking():
    from omegaconf import OmegaConf

    from stcmot.callbacks import ValidationTracking
    from stcmot.config import load_recipe
    from stcmot.trackers import TRACKERS

    over = ["tracker.name=ocsort", "tracker.use_byte=true", "tracker.delta_t=2"]
    cfg = load_recipe("synthetic", [*over, "data.val=some/val"], plugins=None)
    assert OmegaConf.to_container(cfg.tracker) == {"name": "ocsort", "use_byte": True, "delta_t": 2}
    cb = ValidationTracking.from_recipe(OmegaConf.to_container(cfg, resolve=True))
    tracker = TRACKERS.build(dict(cb.tracker))  # what the validation tracking builds
    assert type(tracker).__name__ == "OCSort" and tracker.use_byte and tracker.delta_t == 2
    with pytest.raises(StcmotError, match="did you mean 'inertia'"):
        load_recipe("synthetic", ["tracker.name=ocsort", "tracker.inertial=0.3"], plugins=None)


def test_the_first_stage_gates_on_iou_alone_not_on_the_direction_bonus():
    """Official ``associate``: the assignment maximises IoU + the direction term, but a pair is
    kept only if its IoU alone reaches iou_threshold. A detection ahead of the prediction along
    the track's own direction (IoU 0.25, direction bonus 0.09: 0.34 in total) is not the track:
    it starts a new one (what M0603 frame 1124 and M1005 frames 42 and 86 exercise)."""
    tracker = build("ocsort", min_hits=1)
    ids = []
    for f in range(6):  # a 20 x 20 box moving right by 2 px per frame
        x = 10.0 + 2 * f
        ids.append(tracker.update(np.array([[x, 10, x + 20, 30, 0.9, 0]])).ids.tolist())
    assert ids[-1] == ids[1] == [1]
    x = 10.0 + 2 * 6 + 12  # 12 px past the prediction: IoU (20 - 12) / (20 + 12) = 0.25
    out = tracker.update(np.array([[x, 10, x + 20, 30, 0.9, 0]]))
    assert 1 not in out.ids.tolist()  # not matched (the old gate on IoU + bonus matched it)
    assert tracker._pools[0]["track_id"].tolist() == [1, 2]  # a new track for the detection
