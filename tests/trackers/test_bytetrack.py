"""ByteTrack: iou mode against a straight-line BYTETracker reference, reid-mode cascade behaviour.

The reference below is written from the published algorithm (Zhang et al., ECCV 2022; the
ifzhang/ByteTrack ``BYTETracker.update`` steps, ``STrack`` state machine, ``cython_bbox`` IoU
with the +1 pixel convention and ``lap.lapjv(extend_cost=True, cost_limit=thresh)``), with
plain Python loops and one Kalman filter per track; it shares no code with stcmot.trackers.
"""

from __future__ import annotations

import numpy as np
import pytest
from _noisy_dets import synthetic_detections, uavdt_detections
from scipy.linalg import cho_factor, cho_solve
from scipy.optimize import linear_sum_assignment

from stcmot.detections import Detections
from stcmot.errors import StcmotError
from stcmot.trackers import build

# ---- straight-line reference -------------------------------------------------------------------
R_TRACKED, R_LOST, R_REMOVED = 1, 2, 3


class RefKalman:
    """One track's filter with ByteTrack's equations (height-scaled noise, P - K S K')."""

    wp, wv = 1.0 / 20, 1.0 / 160

    def __init__(self):
        self.F = np.eye(8)
        for i in range(4):
            self.F[i, 4 + i] = 1.0
        self.H = np.eye(4, 8)

    def initiate(self, z):
        h = z[3]
        std = [
            2 * self.wp * h,
            2 * self.wp * h,
            1e-2,
            2 * self.wp * h,
            10 * self.wv * h,
            10 * self.wv * h,
            1e-5,
            10 * self.wv * h,
        ]
        return np.r_[z, np.zeros(4)], np.diag(np.square(std))

    def predict(self, mean, cov):
        h = mean[3]
        std = [
            self.wp * h,
            self.wp * h,
            1e-2,
            self.wp * h,
            self.wv * h,
            self.wv * h,
            1e-5,
            self.wv * h,
        ]
        q = np.diag(np.square(std))
        return self.F @ mean, self.F @ cov @ self.F.T + q

    def update(self, mean, cov, z):
        h = mean[3]
        r = np.diag(np.square([self.wp * h, self.wp * h, 1e-1, self.wp * h]))
        s = self.H @ cov @ self.H.T + r
        gain = cho_solve(cho_factor(s, lower=True), (cov @ self.H.T).T).T
        mean = mean + gain @ (z - self.H @ mean)
        return mean, cov - gain @ s @ gain.T


class RefTrack:
    def __init__(self, tlwh, score):
        self._tlwh = np.asarray(tlwh, dtype=np.float64)
        self.mean = None
        self.cov = None
        self.score = score
        self.is_activated = False
        self.state = R_TRACKED
        self.track_id = 0
        self.frame_id = 0
        self.start_frame = 0

    @property
    def tlwh(self):
        if self.mean is None:
            return self._tlwh.copy()
        ret = self.mean[:4].copy()
        ret[2] *= ret[3]
        ret[:2] -= ret[2:] / 2
        return ret

    @property
    def tlbr(self):
        ret = self.tlwh
        ret[2:] += ret[:2]
        return ret

    @staticmethod
    def xyah(tlwh):
        ret = np.asarray(tlwh, dtype=np.float64).copy()
        ret[:2] += ret[2:] / 2
        ret[2] /= ret[3]
        return ret

    def activate(self, kf, frame_id, new_id):
        self.kf = kf
        self.track_id = new_id
        self.mean, self.cov = kf.initiate(self.xyah(self._tlwh))
        self.state = R_TRACKED
        self.is_activated = frame_id == 1
        self.frame_id = frame_id
        self.start_frame = frame_id

    def update(self, det, frame_id):
        self.frame_id = frame_id
        self.mean, self.cov = self.kf.update(self.mean, self.cov, self.xyah(det.tlwh))
        self.state = R_TRACKED
        self.is_activated = True
        self.score = det.score

    re_activate = update  # same Kalman step; re_activate keeps the id


def ref_ious(a, b):
    """cython_bbox.bbox_overlaps, as a double loop."""
    out = np.zeros((len(a), len(b)))
    for k, q in enumerate(b):
        q_area = (q[2] - q[0] + 1) * (q[3] - q[1] + 1)
        for n, p in enumerate(a):
            iw = min(p[2], q[2]) - max(p[0], q[0]) + 1
            if iw > 0:
                ih = min(p[3], q[3]) - max(p[1], q[1]) + 1
                if ih > 0:
                    ua = (p[2] - p[0] + 1) * (p[3] - p[1] + 1) + q_area - iw * ih
                    out[n, k] = iw * ih / ua
    return out


def iou_distance(tracks, dets):
    return 1 - ref_ious([t.tlbr for t in tracks], [d.tlbr for d in dets])


def fuse_score(cost, dets):
    return 1 - (1 - cost) * np.array([d.score for d in dets])[None, :]


def ref_linear_assignment(cost, thresh):
    """lap.lapjv(cost, extend_cost=True, cost_limit=thresh): the (n+m) square extension."""
    n, m = cost.shape
    if cost.size == 0:
        return [], list(range(n)), list(range(m))
    ext = np.full((n + m, n + m), thresh / 2.0)
    ext[n:, m:] = 0
    ext[:n, :m] = cost
    rows, cols = linear_sum_assignment(ext)
    matches = [(r, c) for r, c in zip(rows, cols, strict=True) if r < n and c < m]
    mr = {r for r, _ in matches}
    mc = {c for _, c in matches}
    return matches, [i for i in range(n) if i not in mr], [j for j in range(m) if j not in mc]


class RefBYTETracker:
    def __init__(
        self,
        track_thresh=0.5,
        track_buffer=30,
        match_thresh=0.8,
        mot20=False,
        frame_rate=30,
        low_match_lost=False,
    ):
        self.low_match_lost = low_match_lost  # not official: the low stage also tries lost ones
        self.tracked, self.lost = [], []
        self.frame_id = 0
        self.track_thresh, self.match_thresh, self.mot20 = track_thresh, match_thresh, mot20
        self.det_thresh = track_thresh + 0.1
        self.max_time_lost = int(frame_rate / 30.0 * track_buffer)
        self.kf = RefKalman()
        self.count = 0
        self.removed_ids = set()  # the official ``self.removed_stracks``, as ids

    def next_id(self):
        self.count += 1
        return self.count

    def update(self, output):
        self.frame_id += 1
        activated, refind, lost, removed = [], [], [], []
        scores, bboxes = output[:, 4], output[:, :4]
        remain = scores > self.track_thresh
        second = (scores > 0.1) & (scores < self.track_thresh)

        def mk(b, s):
            return RefTrack([b[0], b[1], b[2] - b[0], b[3] - b[1]], s)

        dets = [mk(b, s) for b, s in zip(bboxes[remain], scores[remain], strict=True)]
        unconfirmed = [t for t in self.tracked if not t.is_activated]
        tracked = [t for t in self.tracked if t.is_activated]
        pool = tracked + [t for t in self.lost if t.track_id not in {x.track_id for x in tracked}]
        for t in pool:
            if t.state != R_TRACKED:
                t.mean[7] = 0
            t.mean, t.cov = self.kf.predict(t.mean, t.cov)
        dists = iou_distance(pool, dets)
        if not self.mot20:
            dists = fuse_score(dists, dets)
        matches, u_track, u_det = ref_linear_assignment(dists, self.match_thresh)
        for it, idet in matches:
            t = pool[it]
            if t.state == R_TRACKED:
                t.update(dets[idet], self.frame_id)
                activated.append(t)
            else:
                t.re_activate(dets[idet], self.frame_id)
                refind.append(t)
        dets2 = [mk(b, s) for b, s in zip(bboxes[second], scores[second], strict=True)]
        r_tracked = [pool[i] for i in u_track if self.low_match_lost or pool[i].state == R_TRACKED]
        matches, u_track, _ = ref_linear_assignment(iou_distance(r_tracked, dets2), 0.5)
        for it, idet in matches:
            t = r_tracked[it]
            (activated if t.state == R_TRACKED else refind).append(t)
            t.update(dets2[idet], self.frame_id)
        for it in u_track:
            t = r_tracked[it]
            if t.state != R_LOST:
                t.state = R_LOST
                lost.append(t)
        dets = [dets[i] for i in u_det]
        dists = iou_distance(unconfirmed, dets)
        if not self.mot20:
            dists = fuse_score(dists, dets)
        matches, u_unc, u_det = ref_linear_assignment(dists, 0.7)
        for it, idet in matches:
            unconfirmed[it].update(dets[idet], self.frame_id)
            activated.append(unconfirmed[it])
        for it in u_unc:
            unconfirmed[it].state = R_REMOVED
            removed.append(unconfirmed[it])
        for inew in u_det:
            t = dets[inew]
            if t.score < self.det_thresh:
                continue
            t.activate(self.kf, self.frame_id, self.next_id())
            activated.append(t)
        for t in self.lost:
            if self.frame_id - t.frame_id > self.max_time_lost:
                t.state = R_REMOVED
                removed.append(t)

        def joint(a, b):
            ids = {t.track_id for t in a}
            return a + [t for t in b if t.track_id not in ids]

        def sub(a, b):
            ids = {t.track_id for t in b}
            return [t for t in a if t.track_id not in ids]

        self.tracked = [t for t in self.tracked if t.state == R_TRACKED]
        self.tracked = joint(joint(self.tracked, activated), refind)
        self.lost = sub(self.lost, self.tracked) + lost
        self.lost = [t for t in self.lost if t.track_id not in self.removed_ids]  # official order:
        self.removed_ids |= {t.track_id for t in removed}  # this frame's removals count next frame
        # remove_duplicate_stracks
        pdist = iou_distance(self.tracked, self.lost)
        dupa, dupb = set(), set()
        for p, q in zip(*np.where(pdist < 0.15), strict=True):
            tp = self.tracked[p].frame_id - self.tracked[p].start_frame
            tq = self.lost[q].frame_id - self.lost[q].start_frame
            if tp > tq:
                dupb.add(q)
            else:
                dupa.add(p)
        self.tracked = [t for i, t in enumerate(self.tracked) if i not in dupa]
        self.lost = [t for i, t in enumerate(self.lost) if i not in dupb]
        return [t for t in self.tracked if t.is_activated]


# ---- comparison --------------------------------------------------------------------------------
def _compare(frames, ref_kwargs, our_kwargs):
    ref = RefBYTETracker(**ref_kwargs)
    ours = build("bytetrack", mode="iou", **our_kwargs)
    n_out = 0
    for f, dets in enumerate(frames, start=1):
        expected = sorted(
            ((t.track_id, *t.tlbr, t.score) for t in ref.update(dets.astype(np.float64))),
        )
        got = ours.update(dets).as_array()
        exp = np.array(expected, dtype=np.float64).reshape(-1, 6)
        assert got[:, 4].astype(int).tolist() == exp[:, 0].astype(int).tolist(), f"frame {f}"
        np.testing.assert_allclose(got[:, :4], exp[:, 1:5], atol=2e-3, err_msg=f"frame {f}")
        np.testing.assert_allclose(got[:, 5], exp[:, 5], atol=1e-6, err_msg=f"frame {f}")
        n_out += len(got)
    return n_out


@pytest.mark.integration
def test_iou_mode_matches_reference_on_uavdt(uavdt_root):
    frames = uavdt_detections(uavdt_root, "M0101", 150, seed=0)
    n = _compare(frames, {}, {})
    assert n > 150 * 10  # M0101 has ~13 vehicles a frame: the comparison covers real tracks


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"track_thresh": 0.6, "match_thresh": 0.9, "track_buffer": 10},
        {"mot20": True, "frame_rate": 15},
    ],
)
def test_iou_mode_matches_reference_synthetic(kwargs):
    frames = synthetic_detections(120, 15, seed=3)
    ours = {k: v for k, v in kwargs.items()}
    n = _compare(frames, kwargs, ours)
    assert n > 300


@pytest.mark.parametrize("kwargs", [{}, {"track_buffer": 5}])
def test_low_match_lost_matches_reference(kwargs):
    """The opt-in low_match_lost against the reference with the same change (lost tracks in
    the low-score stage)."""
    frames = synthetic_detections(150, 20, seed=7)
    n = _compare(frames, {**kwargs, "low_match_lost": True}, {**kwargs, "low_match_lost": True})
    assert n > 300


@pytest.mark.parametrize("mode", ["iou", "reid"])
def test_low_match_lost_refinds_a_lost_track_with_a_low_score_box(mode):
    emb = np.array([[1.0, 0, 0]], np.float32)

    def frame(score):
        return Detections.from_array(np.array([[100, 100, 140, 180, score, 0]], float), emb)

    seq = [frame(0.9)] * 4 + [Detections.empty(3)] + [frame(0.3)] * 2 + [frame(0.9)]
    official = build("bytetrack", mode=mode)
    lost_too = build("bytetrack", mode=mode, low_match_lost=True)
    got_official = [official.update(d).ids.tolist() for d in seq]
    got_lost_too = [lost_too.update(d).ids.tolist() for d in seq]
    # lost at frame 5; the low-score boxes of frames 6-7 re-find it only with the option
    assert got_official[4:] == [[], [], [], [1]]
    assert got_lost_too[4:] == [[], [1], [1], [1]]
    assert official.low_match_lost is False  # official by default


@pytest.mark.parametrize("dense_frame", [0, 1 << 30])
def test_iou_mode_matches_reference_on_either_frame_path(dense_frame, monkeypatch):
    """Large frames use the overlapping pairs (iou_pairs), small ones one dense IoU matrix."""
    from stcmot.trackers import matching

    monkeypatch.setattr(matching, "DENSE_PAIRS", dense_frame)
    frames = synthetic_detections(120, 15, seed=11)
    assert _compare(frames, {}, {}) > 300
    assert _compare(frames, {"low_match_lost": True}, {"low_match_lost": True}) > 300


def test_buffer_scales_with_frame_rate():
    assert build("bytetrack", mode="iou", track_buffer=30, frame_rate=10).max_time_lost == 10
    assert build("bytetrack", mode="iou", track_buffer=30, frame_rate=60).max_time_lost == 60


def test_defaults_are_official():
    t = build("bytetrack", mode="iou")
    assert (t.track_thresh, t.low_thresh, t.match_thresh, t.new_track_thresh) == (
        0.5,
        0.1,
        0.8,
        0.5 + 0.1,
    )
    assert t.min_box_area is None and t.max_aspect_ratio is None  # no MOT17 post-filters
    r = build("bytetrack")
    assert r.mode == "reid"
    assert (r.track_thresh, r.low_thresh, r.new_track_thresh) == (0.4, 0.2, 0.4)
    assert (r.match_thresh, r.iou_thresh, r.low_match_thresh, r.unconfirmed_thresh) == (
        0.7,
        0.5,
        0.4,
        0.7,
    )
    assert (r.embedding_weight, r.gating_threshold, r.feature_momentum) == (0.98, 9.4877, 0.9)
    assert r.max_time_lost == 30


def test_mode_specific_parameters_are_checked():
    with pytest.raises(StcmotError, match="mot20"):
        build("bytetrack", mode="reid", mot20=True)
    with pytest.raises(StcmotError, match="embedding_weight"):
        build("bytetrack", mode="iou", embedding_weight=0.5)
    with pytest.raises(StcmotError, match="mode"):
        build("bytetrack", mode="deep")


# ---- reid mode -----------------------------------------------------------------------------
def _bounce(n=40, speed=2.0, size=80.0):
    """Two boxes that approach, meet in the same place at frame n/2 and bounce back."""
    out = []
    for f in range(n):
        d = f if f <= n // 2 else n - f  # distance travelled, back after the meeting
        xa = 100 + speed * d
        xb = 100 + speed * n - speed * d
        out.append(
            np.array(
                [[xa, 100, xa + size, 100 + size, 0.9, 0], [xb, 100, xb + size, 100 + size, 0.9, 0]]
            )
        )
    return out


def test_reid_keeps_ids_when_objects_cross_and_swap():
    emb = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]], np.float32)  # A, B: orthogonal embeddings
    reid = build("bytetrack", mode="reid")
    iou = build("bytetrack", mode="iou")
    ids_reid, ids_iou = [], []
    for dets in _bounce():
        tr = reid.update(Detections.from_array(dets, emb))
        ti = iou.update(dets)
        assert len(tr) == 2 and len(ti) == 2
        ids_reid.append(tr.ids[np.argsort(tr.det_index)].tolist())  # ids of [A, B]
        ids_iou.append(ti.ids[np.argsort(ti.det_index)].tolist())
    assert all(i == ids_reid[0] for i in ids_reid), ids_reid
    assert ids_iou[-1] == ids_iou[0][::-1]  # motion alone follows the bounce wrongly: swapped


def test_reid_embedding_smoothing_and_gate():
    t = build("bytetrack", mode="reid")
    box = np.array([[100, 100, 140, 180, 0.9, 0]], float)
    e1, e2 = np.array([[1.0, 0, 0]], np.float32), np.array([[0.0, 1, 0]], np.float32)
    t.update(Detections.from_array(box, e1))
    t.update(Detections.from_array(box, e2))
    feat = t._pools[0]["feat"][0]
    expected = 0.9 * e1[0] + 0.1 * e2[0]
    np.testing.assert_allclose(feat, expected / np.linalg.norm(expected), atol=1e-6)
    # a detection far beyond the Mahalanobis gate with the same embedding does not match in
    # stage 1, and has no IoU with the track: the track is lost, a new one is started
    t.update(Detections.from_array(box + [400, 0, 400, 0, 0, 0], e1))
    far = t.update(Detections.from_array(box + [400, 0, 400, 0, 0, 0], e1))
    assert far.ids.tolist() == [2]


def test_reid_without_embeddings_raises():
    t = build("bytetrack", mode="reid")
    with pytest.raises(StcmotError, match="embeddings.*mode='iou'"):
        t.update(np.array([[0, 0, 10, 10, 0.9, 0]]))
    assert len(t.update(np.zeros((0, 6)))) == 0  # an empty frame needs no embeddings


def test_reid_mode_recovers_lost_track_by_embedding():
    """A track lost for 10 frames is re-found at a displaced position by its embedding."""
    t = build("bytetrack", mode="reid")
    emb = np.array([[0.0, 1, 0]], np.float32)
    for f in range(5):
        t.update(Detections.from_array(np.array([[100 + f, 100, 140 + f, 180, 0.9, 0]]), emb))
    for _ in range(10):
        t.update(np.zeros((0, 6)))
    # back 6 px away: no IoU-based matcher would need the embedding, but stage 1 uses it
    out = t.update(Detections.from_array(np.array([[110, 102, 150, 182, 0.9, 0]]), emb))
    assert out.ids.tolist() == [1]


def test_expired_track_can_be_refound_once_as_official():
    """The official list bookkeeping keeps an expired lost track for one more frame."""

    def frame(x):
        return np.array([[x, 100, x + 40, 180, 0.9, 0]], float)

    empty = np.zeros((0, 5))
    seq = [frame(100)] * 5 + [empty] * 6 + [frame(100)] * 3 + [empty] * 2 + [frame(100)] * 3
    ours = build("bytetrack", mode="iou", track_buffer=5)
    ref = RefBYTETracker(track_buffer=5)
    got_ids = []
    for dets in seq:
        got = ours.update(dets).ids.tolist()
        assert got == sorted(t.track_id for t in ref.update(dets.astype(np.float64)))
        got_ids.append(got)
    # lost after frame 5, expired at frame 11 (6 > 5 frames), re-found at frame 12: same id;
    assert got_ids[11] == [1]
    # lost again at frame 15, it is dropped at once: the box of frame 17 starts track 2,
    # reported from its second frame
    assert got_ids[16] == [] and got_ids[17] == [2]
