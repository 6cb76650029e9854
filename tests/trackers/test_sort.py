"""SORT against a straight-line reference of the published algorithm (abewley/sort ``Sort``).

The reference uses one filterpy ``KalmanFilter`` per track with SORT's matrices, plain loops,
the IoU > threshold shortcut and scipy's Hungarian solver on -IoU; its ids are per instance
(abewley's class-level counter is the bug we avoid). It shares no code with stcmot.trackers.
"""

from __future__ import annotations

import numpy as np
import pytest
from _noisy_dets import synthetic_detections, uavdt_detections
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

from stcmot.trackers import build


def z_from_box(b):
    w, h = b[2] - b[0], b[3] - b[1]
    return np.array([b[0] + w / 2.0, b[1] + h / 2.0, w * h, w / float(h)]).reshape(4, 1)


def box_from_x(x):
    w = np.sqrt(x[2] * x[3])
    h = x[2] / w
    return np.array([x[0] - w / 2.0, x[1] - h / 2.0, x[0] + w / 2.0, x[1] + h / 2.0]).reshape(4)


class RefTrack:
    def __init__(self, box, track_id):
        kf = KalmanFilter(dim_x=7, dim_z=4)
        kf.F = np.array(
            [
                [1, 0, 0, 0, 1, 0, 0],
                [0, 1, 0, 0, 0, 1, 0],
                [0, 0, 1, 0, 0, 0, 1],
                [0, 0, 0, 1, 0, 0, 0],
                [0, 0, 0, 0, 1, 0, 0],
                [0, 0, 0, 0, 0, 1, 0],
                [0, 0, 0, 0, 0, 0, 1],
            ],
            float,
        )
        kf.H = np.eye(4, 7)
        kf.R[2:, 2:] *= 10.0
        kf.P[4:, 4:] *= 1000.0
        kf.P *= 10.0
        kf.Q[-1, -1] *= 0.01
        kf.Q[4:, 4:] *= 0.01
        kf.x[:4] = z_from_box(box)
        self.kf = kf
        self.id = track_id
        self.time_since_update = 0
        self.hit_streak = 0

    def update(self, box):
        self.time_since_update = 0
        self.hit_streak += 1
        self.kf.update(z_from_box(box))

    def predict(self):
        if self.kf.x[6, 0] + self.kf.x[2, 0] <= 0:
            self.kf.x[6] *= 0.0
        self.kf.predict()
        if self.time_since_update > 0:
            self.hit_streak = 0
        self.time_since_update += 1
        return box_from_x(self.kf.x[:, 0])


def ref_iou(a, b):
    out = np.zeros((len(a), len(b)))
    for i, p in enumerate(a):
        for j, q in enumerate(b):
            w = max(0.0, min(p[2], q[2]) - max(p[0], q[0]))
            h = max(0.0, min(p[3], q[3]) - max(p[1], q[1]))
            inter = w * h
            out[i, j] = inter / (
                (p[2] - p[0]) * (p[3] - p[1]) + (q[2] - q[0]) * (q[3] - q[1]) - inter
            )
    return out


def ref_associate(dets, trks, thr):
    if len(trks) == 0:
        return [], list(range(len(dets)))
    iou = ref_iou(dets, trks)
    if min(iou.shape) > 0:
        a = (iou > thr).astype(np.int32)
        if a.sum(1).max() == 1 and a.sum(0).max() == 1:
            pairs = list(zip(*np.where(a), strict=True))
        else:
            pairs = list(zip(*linear_sum_assignment(-iou), strict=True))
    else:
        pairs = []
    unmatched = [d for d in range(len(dets)) if d not in [p[0] for p in pairs]]
    matches = []
    for d, t in pairs:
        if iou[d, t] < thr:
            unmatched.append(d)
        else:
            matches.append((d, t))
    return matches, unmatched


class RefSort:
    def __init__(self, max_age=1, min_hits=3, iou_threshold=0.3):
        self.max_age, self.min_hits, self.iou_threshold = max_age, min_hits, iou_threshold
        self.trackers, self.frame_count, self.count = [], 0, 0

    def update(self, dets):
        self.frame_count += 1
        trks, keep = [], []
        for t in self.trackers:
            pos = t.predict()
            if not np.any(np.isnan(pos)):
                trks.append(pos)
                keep.append(t)
        self.trackers = keep
        matches, unmatched = ref_associate(dets[:, :4], trks, self.iou_threshold)
        for d, t in matches:
            self.trackers[t].update(dets[d, :4])
        for d in unmatched:
            self.count += 1
            self.trackers.append(RefTrack(dets[d, :4], self.count))
        ret = []
        for t in self.trackers:
            if t.time_since_update < 1 and (
                t.hit_streak >= self.min_hits or self.frame_count <= self.min_hits
            ):
                ret.append((*box_from_x(t.kf.x[:, 0]), t.id))
        self.trackers = [t for t in self.trackers if t.time_since_update <= self.max_age]
        return np.array(ret, dtype=np.float64).reshape(-1, 5)


def _compare(frames, **kwargs):
    """Same boxes every frame, and ids equal up to one fixed one-to-one relabelling (ids of
    tracks born in the same frame may be numbered in another order)."""
    ref, ours = RefSort(**kwargs), build("sort", **kwargs)
    mapping, n = {}, 0
    for f, dets in enumerate(frames, start=1):
        exp = ref.update(dets.astype(np.float64))
        got = ours.update(dets).as_array()
        assert len(got) == len(exp), f"frame {f}"
        # pair by box (boxes of distinct tracks differ)
        for row in exp:
            k = np.argmin(np.abs(got[:, :4] - row[:4]).sum(1))
            np.testing.assert_allclose(got[k, :4], row[:4], atol=2e-3, err_msg=f"frame {f}")
            assert mapping.setdefault(int(got[k, 4]), int(row[4])) == int(row[4]), f"frame {f}"
        n += len(got)
    assert len(set(mapping.values())) == len(mapping)
    return n


@pytest.mark.integration
def test_sort_matches_reference_on_uavdt(uavdt_root):
    frames = uavdt_detections(uavdt_root, "M0101", 150, seed=0)
    assert _compare(frames) > 150 * 5
    assert _compare(frames, max_age=30, min_hits=1, iou_threshold=0.2) > 150 * 10


@pytest.mark.parametrize("kwargs", [{}, {"max_age": 10, "min_hits": 2, "iou_threshold": 0.1}])
def test_sort_matches_reference_synthetic(kwargs):
    assert _compare(synthetic_detections(120, 15, seed=5), **kwargs) > 200


def test_sort_matches_reference_on_the_overlapping_pairs_path(monkeypatch):
    """Large frames take iou_pairs instead of blocks of iou_matrix: the same association."""
    from stcmot.trackers import matching

    monkeypatch.setattr(matching, "DENSE_PAIRS", 0)
    assert _compare(synthetic_detections(120, 15, seed=5)) > 200
    assert _compare(synthetic_detections(120, 15, seed=6), max_age=10, min_hits=2) > 200


def test_first_frames_rule_and_min_hits():
    t = build("sort")  # max_age 1, min_hits 3
    box = np.array([[10, 10, 50, 50, 0.9]])
    assert [len(t.update(box)) for _ in range(3)] == [1, 1, 1]  # first min_hits frames
    t2 = build("sort")
    for _ in range(4):
        t2.update(np.zeros((0, 5)))
    # after the first frames a new track needs min_hits consecutive matches
    assert [len(t2.update(box)) for _ in range(5)] == [0, 0, 0, 1, 1]


def test_shortcut_takes_unique_pairs_above_threshold():
    """Hungarian on total IoU would pick the two 0.29 pairs (0.58 > 0.31) and then drop both;
    SORT's shortcut keeps the single pair above the threshold."""
    sort = build("sort")
    trk = np.array([[0.0, 0, 10, 10], [10.77, 0, 20.77, 10]])  # X, Y
    det = np.array([[5.27, 0, 15.27, 10], [-5.5, 0, 4.5, 10]])  # A, B
    # IoU: A-X 0.31, A-Y 0.29, B-X 0.29, B-Y 0
    m, um_det, um_trk = sort.associate(det, trk)
    assert m.tolist() == [[0, 0]] and um_det.tolist() == [1] and um_trk.tolist() == [1]
