"""OC-SORT (Cao et al., "Observation-Centric SORT", CVPR 2023; noahcao/OC_SORT): SORT's Kalman
filter with the observation-centric re-update (ORU), momentum (OCM) and recovery (OCR), and the
optional BYTE low-score stage, vectorized over tracks (docs/trackers.md, ``ocsort``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from stcmot.detections import Detections
from stcmot.errors import StcmotError
from stcmot.trackers import TRACKERS
from stcmot.trackers.base import Tracker, Tracks, TrackStore
from stcmot.trackers.cmc import warp_states
from stcmot.trackers.kalman import XYSRKalmanFilter, xysr_to_xyxy
from stcmot.trackers.matching import PairwiseIoU, iou_matrix, sparse_assignment

__all__ = ["OCSort", "ASSO_FUNCS"]

# Detections with low_score < score < det_thresh feed the BYTE stage (official: 0.1, fixed).
LOW_SCORE = 0.1
# Problems up to this many (detection, track) pairs are solved on the full cost matrix, as the
# official code does; larger ones on the overlapping pairs only (see docs/trackers.md).
DENSE_PAIRS = 1 << 21
_NO_AGE = np.iinfo(np.int64).min // 2  # an empty slot of the observation ring


def _xyxy_to_z(boxes: np.ndarray) -> np.ndarray:
    """(N, 4) ``x1, y1, x2, y2`` to (N, 4) ``cx, cy, s = w h, r = w / (h + 1e-6)``.

    official ``convert_bbox_to_z``: the 1e-6 in the aspect ratio is kept, so a state made from
    a box gives back that box only to about 1e-6 pixels (rows of a track's first frame).
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
    return np.stack([b[:, 0] + w / 2.0, b[:, 1] + h / 2.0, w * h, w / (h + 1e-6)], axis=1)


def _centres(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (boxes[:, 0] + boxes[:, 2]) / 2.0, (boxes[:, 1] + boxes[:, 3]) / 2.0


def iou(dets: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N, M) plain IoU (no +1 pixel) of boxes (N, >=4) and (M, >=4), ``x1, y1, x2, y2``."""
    return iou_matrix(dets[:, :4], boxes[:, :4])


def _dense_iou(dets: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N, M) :func:`iou`; a large matrix is filled from its overlapping pairs (an x sweep,
    the same values), which is several times faster than computing every entry."""
    pairs = PairwiseIoU(dets[:, :4], boxes[:, :4])
    if pairs.matrix is not None:
        return pairs.matrix
    if pairs.pairs is None:  # too many overlapping pairs for the sweep
        return iou(dets, boxes)
    r, c, v = pairs.pairs
    out = np.zeros(pairs.shape)
    out[r, c] = v
    return out


def _pair_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K,) IoU of the box pairs a[k], b[k] (K, >=4), with :func:`iou`'s arithmetic."""
    iw = np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0])
    ih = np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1])
    inter = np.maximum(iw, 0.0) * np.maximum(ih, 0.0)
    union = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1]) + (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    out = np.zeros(len(a))
    np.divide(inter, union - inter, out=out, where=inter > 0)
    return out


def giou(dets: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N, M) generalized IoU rescaled to (0, 1), ``(GIoU + 1) / 2``, as OC-SORT's ``giou``."""
    a = np.asarray(dets, dtype=np.float64)[:, None, :4]  # (N, 1, 4)
    b = np.asarray(boxes, dtype=np.float64)[None, :, :4]  # (1, M, 4)
    w = np.maximum(0.0, np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]))
    h = np.maximum(0.0, np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]))
    inter = w * h  # (N, M)
    union = (
        (a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
        + (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
        - inter
    )
    enclose = (np.maximum(a[..., 2], b[..., 2]) - np.minimum(a[..., 0], b[..., 0])) * (
        np.maximum(a[..., 3], b[..., 3]) - np.minimum(a[..., 1], b[..., 1])
    )
    return (inter / union - (enclose - union) / enclose + 1.0) / 2.0


# The cost of the BYTE and OCR stages (official ``asso_func``; the first stage is always IoU).
ASSO_FUNCS = {"iou": iou, "giou": giou}


def _max_assignment(value: np.ndarray, thresh: float, gate: np.ndarray | None = None) -> np.ndarray:
    """The official ``linear_assignment(-value)`` (every row or every column assigned, total
    value largest), then only the pairs with ``gate >= thresh`` (``gate``: the IoU when the
    value adds a direction term; default the value itself): (K, 2) ``(row, col)``."""
    r, c = linear_sum_assignment(-value)
    keep = (value if gate is None else gate)[r, c] >= thresh
    return np.stack([r[keep], c[keep]], axis=1).astype(np.int64)


@TRACKERS.register("ocsort")
class OCSort(Tracker):
    """OC-SORT as published: SORT plus observation-centric re-update, momentum and recovery.

    Per frame: predict every track (SORT's Kalman filter on ``cx, cy, s, r``); associate the
    detections with ``score > det_thresh`` to the predictions by IoU plus ``inertia`` times the
    score-weighted agreement of directions (OCM: the track's last observed direction against
    the direction from its observation ``delta_t`` frames back to the detection); with
    ``use_byte``, the detections with ``0.1 < score < det_thresh`` to the predictions of the
    tracks left (``asso_func``); then the detections left to the tracks' last observations
    (OCR, ``asso_func``). A track matched again after missed frames is first re-run through the
    gap on observations interpolated from its last one (ORU). Unmatched high detections start
    tracks. A track is reported when matched in this frame with ``min_hits`` consecutive
    matches (its first box does not count), or while the tracker is in its first ``min_hits``
    frames; it is deleted after more than ``max_age`` frames without a match. The reported box
    is the matched detection (official: the last observation).

    Args:
        det_thresh: first stage and new tracks: ``score > det_thresh`` (official argparse 0.6).
        max_age: frames a track survives without a match (official 30).
        min_hits: consecutive matches before a track is reported (official 3).
        iou_threshold: a match needs IoU (``asso_func`` in the BYTE and OCR stages) >= this
            (official 0.3); a BYTE or OCR stage runs only when some pair is above it.
        delta_t: frames back to the observation OCM takes directions from (official 3).
        asso_func: ``"iou"`` or ``"giou"``: the cost of the BYTE and OCR stages (official
            ``"iou"``).
        inertia: weight of the direction term (official 0.2).
        use_byte: add ByteTrack's low-score stage (official False).
        **options: the options every tracker has (``per_class``, ``cmc``, ``min_box_area``,
            ``max_aspect_ratio``, ``class_vote``): :class:`~stcmot.trackers.TrackerOptions`.

    Differences from noahcao/OC_SORT, on purpose: ids count per instance (its class-level
    counter restarts only when a tracker is built); tracks born in one frame get ids in
    detection order; frames with more than :data:`DENSE_PAIRS` pairs solve the first stage on
    the overlapping pairs only.
    """

    state_layout = "xysr"

    def __init__(
        self,
        det_thresh: float = 0.6,
        max_age: int = 30,
        min_hits: int = 3,
        iou_threshold: float = 0.3,
        delta_t: int = 3,
        asso_func: str = "iou",
        inertia: float = 0.2,
        use_byte: bool = False,
        **options: Any,
    ) -> None:
        if asso_func not in ASSO_FUNCS:
            raise StcmotError(
                f"ocsort asso_func must be one of {', '.join(ASSO_FUNCS)}, got {asso_func!r}",
                field="asso_func",
            )
        if int(delta_t) < 1:
            raise StcmotError(
                f"ocsort delta_t must be >= 1 frame, got {delta_t!r}", field="delta_t"
            )
        self.det_thresh = float(det_thresh)
        self.max_age = int(max_age)
        self.min_hits = int(min_hits)
        self.iou_threshold = float(iou_threshold)
        self.delta_t = int(delta_t)
        self.asso_func = asso_func
        self.inertia = float(inertia)
        self.use_byte = bool(use_byte)
        self.kf = XYSRKalmanFilter()  # OC-SORT keeps SORT's matrices
        super().__init__(**options)

    def _new_pool(self) -> TrackStore:
        d = self.delta_t
        return TrackStore(
            mean=np.zeros((0, 7)),  # (T, 7) cx, cy, s, r, vx, vy, vs
            cov=np.zeros((0, 7, 7)),
            track_id=np.zeros(0, np.int64),
            score=np.zeros(0, np.float32),
            cls=np.zeros(0, np.int64),
            det=np.zeros(0, np.int64),  # row of dets matched in this frame, else -1
            time_since_update=np.zeros(0, np.int64),  # frames
            hit_streak=np.zeros(0, np.int64),
            age=np.zeros(0, np.int64),  # frames since birth (predictions)
            # the last observation x1, y1, x2, y2, score; official placeholder -1 x 5 before one
            last_obs=np.zeros((0, 5)),
            velocity=np.zeros((0, 2)),  # (T, 2) unit direction dy, dx of the last observations
            obs=np.zeros((0, d, 5)),  # (T, delta_t, 5) the last delta_t observations, oldest first
            obs_age=np.zeros((0, d), np.int64),  # (T, delta_t) the age of each, _NO_AGE: none
            observed=np.zeros(0, bool),  # the Kalman filter's last update had an observation
            frozen=np.zeros(0, bool),  # a state was saved at the first missed frame (ORU)
            frozen_mean=np.zeros((0, 7)),
            frozen_cov=np.zeros((0, 7, 7)),
            z_last=np.zeros((0, 4)),  # (T, 4) the last measurement cx, cy, s, r the filter took
        )

    # -- one frame --------------------------------------------------------------------------
    def _step(self, pool: TrackStore, dets: Detections, warp: np.ndarray | None) -> Tracks:
        thr = self.iou_threshold
        # score bands in the detections' float32: a score printed 0.6000 is not > 0.6
        scores = dets.scores
        high = np.flatnonzero(scores > np.float32(self.det_thresh))
        det_hi = np.empty((len(high), 5))  # (N, 5) x1, y1, x2, y2, score
        det_hi[:, :4], det_hi[:, 4] = dets.boxes[high], scores[high]
        pool["det"][:] = -1

        if len(pool):
            mean = pool["mean"]
            mean[mean[:, 6] + mean[:, 2] <= 0, 6] = 0.0  # official: no negative area
            pool["mean"], pool["cov"] = self.kf.predict(mean, pool["cov"])
            pool["age"] += 1
            pool["hit_streak"][pool["time_since_update"] > 0] = 0
            pool["time_since_update"] += 1
            if warp is not None:
                self._warp(pool, warp)
            trk_boxes = xysr_to_xyxy(pool["mean"])  # (T, 4) predictions
            finite = np.isfinite(trk_boxes).all(1)
            if not finite.all():  # official: a track whose box is NaN is deleted
                pool.keep(finite)
                trk_boxes = trk_boxes[finite]
        else:
            trk_boxes = np.zeros((0, 4))
        n_trk = len(pool)
        last_boxes = pool["last_obs"].copy()  # (T, 5) before this frame's updates (OCR)
        prev = self._previous_obs(pool)  # (T, 5) the observations OCM starts from

        # stage 1: IoU + OCM against the predictions
        m1 = self._associate(pool, det_hi, trk_boxes, prev)
        det_free, trk_free = np.ones(len(high), bool), np.ones(n_trk, bool)
        det_free[m1[:, 0]] = trk_free[m1[:, 1]] = False
        matched_trk, matched_det = [m1[:, 1]], [high[m1[:, 0]]]

        asso = ASSO_FUNCS[self.asso_func]
        if self.use_byte and trk_free.any():  # BYTE: low-score dets vs the predictions left
            low = np.flatnonzero(
                (scores > np.float32(LOW_SCORE)) & (scores < np.float32(self.det_thresh))
            )
            if len(low):
                um_trk = np.flatnonzero(trk_free)
                m = self._second(asso, dets.boxes[low].astype(np.float64), trk_boxes[um_trk], thr)
                matched_trk.append(um_trk[m[:, 1]])
                matched_det.append(low[m[:, 0]])
                trk_free[um_trk[m[:, 1]]] = False
        if det_free.any() and trk_free.any():  # OCR: high dets left vs the last observations
            um_det, um_trk = np.flatnonzero(det_free), np.flatnonzero(trk_free)
            m = self._second(asso, det_hi[um_det], last_boxes[um_trk], thr)
            matched_trk.append(um_trk[m[:, 1]])
            matched_det.append(high[um_det[m[:, 0]]])
            det_free[um_det[m[:, 0]]] = trk_free[um_trk[m[:, 1]]] = False

        rows = np.concatenate(matched_trk) if len(matched_trk) > 1 else matched_trk[0]
        if len(rows):
            det_rows = np.concatenate(matched_det) if len(matched_det) > 1 else matched_det[0]
            self._observe(pool, rows, dets, det_rows, prev[rows])
        # unmatched tracks: the filter saves its state at the first missed frame, for ORU
        miss = np.flatnonzero(trk_free & pool["observed"])
        if len(miss):
            pool["frozen_mean"][miss] = pool["mean"][miss]
            pool["frozen_cov"][miss] = pool["cov"][miss]
            pool["frozen"][miss] = True
            pool["observed"][miss] = False

        if det_free.any():  # new tracks, in detection order
            self._start(pool, dets, high[det_free])

        out = np.flatnonzero(
            (pool["time_since_update"] < 1)
            & ((pool["hit_streak"] >= self.min_hits) | (self.frame_id <= self.min_hits))
        )
        box = pool["last_obs"][out, :4]
        new = np.flatnonzero(pool["last_obs"][out].sum(1) < 0)
        if len(new):  # official: the last observation; without one (a first frame) the state
            box[new] = xysr_to_xyxy(pool["mean"][out[new]])
        tracks = Tracks(
            box.astype(np.float32),
            pool["track_id"][out],
            pool["score"][out],
            pool["cls"][out],
            pool["det"][out],
        )
        alive = pool["time_since_update"] <= self.max_age
        if not alive.all():
            pool.keep(alive)
        return tracks

    # -- association ------------------------------------------------------------------------
    def _previous_obs(self, pool: TrackStore) -> np.ndarray:
        """(T, 5) official ``k_previous_obs``: each track's observation ``delta_t`` frames back,
        else ``delta_t - 1``, ... 1; else its latest; -1 x 5 when it has none."""
        out = pool["last_obs"].copy()
        found = np.zeros(len(out), bool)
        age, ages = pool["age"], pool["obs_age"]  # (T,), (T, delta_t)
        for dt in range(self.delta_t, 0, -1):
            hit = ages == (age - dt)[:, None]  # (T, delta_t)
            take = np.flatnonzero(hit.any(1) & ~found)
            out[take] = pool["obs"][take, hit[take].argmax(1)]
            found[take] = True
        return out

    def _direction_cost(
        self, pool: TrackStore, det_hi: np.ndarray, prev: np.ndarray, rows=None, cols=None
    ) -> np.ndarray:
        """The OCM term of the first stage, ``inertia * score * (pi/2 - angle) / pi``, of the
        detections ``rows`` and tracks ``cols`` (None: all): (N, T), or (K,) for pairs;
        ``prev`` (T, 5) are the tracks' :meth:`_previous_obs`.

        A track without an observation (official ``valid_mask``) or without a direction yet
        (velocity 0: ``arccos(0) = pi/2``) has a term of exactly 0: only the others are
        computed, in place, with the official operations in the official order."""
        velocity = pool["velocity"]
        live = (prev[:, 4] >= 0) & velocity.any(1)  # (T,) tracks with a non-zero term
        if rows is not None:  # the pairs only
            out = np.zeros(len(rows))
            on = np.flatnonzero(live[cols])
            r, c = rows[on], cols[on]
            dcx, dcy = _centres(det_hi[r])
            out[on] = self._term(dcx, dcy, prev[c], velocity[c], det_hi[r, 4])
            return out
        out = np.zeros((len(det_hi), len(prev)))
        on = np.flatnonzero(live)
        if len(on) and len(det_hi):
            dcx, dcy = (c[:, None] for c in _centres(det_hi))
            out[:, on] = self._term(dcx, dcy, prev[on], velocity[on], det_hi[:, 4, None])
        return out

    def _term(self, dcx, dcy, prev, velocity, score) -> np.ndarray:
        """The direction term of detection centres (N, 1) or (K,) and tracks (T,) or (K,)."""
        pcx, pcy = _centres(prev)
        dx, dy = dcx - pcx, dcy - pcy  # from the track's previous observation to the detection
        norm = np.square(dx)
        norm += np.square(dy)
        np.sqrt(norm, out=norm)
        norm += 1e-6
        dx /= norm
        dy /= norm
        dx *= velocity[:, 1]  # cos = vx * dx + vy * dy (velocity holds dy, dx)
        dy *= velocity[:, 0]
        dx += dy
        np.clip(dx, -1.0, 1.0, out=dx)
        angle = np.arccos(dx, out=dx)
        np.abs(angle, out=angle)
        np.subtract(np.pi / 2.0, angle, out=angle)
        angle /= np.pi
        angle *= self.inertia
        angle *= score
        return angle

    def _associate(
        self, pool: TrackStore, det_hi: np.ndarray, trk_boxes: np.ndarray, prev: np.ndarray
    ):
        """The first stage (official ``associate``): (K, 2) ``(detection, track)`` matches.

        If every detection and track has at most one partner with IoU > ``iou_threshold``,
        those pairs; otherwise the full assignment of largest total ``IoU + direction term``,
        then only pairs with IoU >= ``iou_threshold``.
        """
        thr = self.iou_threshold
        n, t = len(det_hi), len(trk_boxes)
        if not n or not t:
            return np.zeros((0, 2), np.int64)
        if n * t <= DENSE_PAIRS:
            iou_dt = _dense_iou(det_hi, trk_boxes)  # (N, T)
            above = iou_dt > thr
            if above.any() and above.sum(1).max() == 1 and above.sum(0).max() == 1:
                return np.argwhere(above)
            # the direction term steers the assignment; the gate is the IoU alone (official)
            value = iou_dt + self._direction_cost(pool, det_hi, prev)
            return _max_assignment(value, thr, gate=iou_dt)
        # a large frame: the overlapping pairs only (the other pairs count as value 0)
        r, c, v = PairwiseIoU(det_hi[:, :4], trk_boxes).overlaps()
        above = v > thr
        if (
            above.any()
            and np.bincount(r[above], minlength=n).max() == 1
            and np.bincount(c[above], minlength=t).max() == 1
        ):
            return np.stack([r[above], c[above]], axis=1).astype(np.int64)
        value = v + self._direction_cost(pool, det_hi, prev, r, c)
        cost = -value
        m, _, _ = sparse_assignment(r, c, cost, (n, t), fill=float(cost.max(initial=0.0)))
        return m[_pair_iou(det_hi[m[:, 0]], trk_boxes[m[:, 1]]) >= thr]

    def _second(self, asso, dets: np.ndarray, boxes: np.ndarray, thr: float) -> np.ndarray:
        """The BYTE or OCR stage: if some pair has ``asso_func > thr``, the assignment of
        largest total ``asso_func``, then only pairs with ``asso_func >= thr``: (K, 2)."""
        n, t = len(dets), len(boxes)
        if asso is iou and n * t > DENSE_PAIRS:
            # largest total IoU = the assignment of the overlapping pairs only: the same result
            r, c, v = PairwiseIoU(dets[:, :4], boxes[:, :4]).overlaps()
            if not len(v) or v.max() <= thr:
                return np.zeros((0, 2), np.int64)
            m, _, _ = sparse_assignment(r, c, -v, (n, t), fill=0.0)
            return m[_pair_iou(dets[m[:, 0]], boxes[m[:, 1]]) >= thr]
        value = _dense_iou(dets, boxes) if asso is iou else asso(dets, boxes)  # (N, T)
        if value.max() <= thr:
            return np.zeros((0, 2), np.int64)
        return _max_assignment(value, thr)

    # -- track state ------------------------------------------------------------------------
    def _observe(self, pool: TrackStore, rows: np.ndarray, dets: Detections, det_rows, prev):
        """Update the tracks ``rows`` with the detections ``det_rows`` (official
        ``KalmanBoxTracker.update``): direction, observations, ORU, then the Kalman update.
        ``prev`` (K, 5): the tracks' :meth:`_previous_obs` of this frame."""
        obs = np.empty((len(rows), 5))  # (K, 5) x1, y1, x2, y2, score
        obs[:, :4], obs[:, 4] = dets.boxes[det_rows], dets.scores[det_rows]
        # OCM: the direction from the observation delta_t frames back (else the latest)
        had = pool["last_obs"][rows].sum(1) >= 0  # official test for "has an observation"
        pcx, pcy = _centres(prev)
        ocx, ocy = _centres(obs)
        dy, dx = ocy - pcy, ocx - pcx
        norm = np.sqrt(dy**2 + dx**2) + 1e-6
        pool["velocity"][rows[had]] = np.stack([dy / norm, dx / norm], axis=1)[had]
        ring, ring_age = pool["obs"], pool["obs_age"]
        ring[rows, :-1], ring_age[rows, :-1] = ring[rows, 1:], ring_age[rows, 1:]
        ring[rows, -1], ring_age[rows, -1] = obs, pool["age"][rows]
        pool["last_obs"][rows] = obs
        gap = pool["time_since_update"][rows].copy()  # frames since the last observation
        pool["time_since_update"][rows] = 0
        pool["hit_streak"][rows] += 1
        pool["score"][rows] = dets.scores[det_rows]
        pool["cls"][rows] = dets.classes[det_rows]
        pool["det"][rows] = det_rows

        z = _xyxy_to_z(obs[:, :4])
        mean, cov = pool["mean"][rows], pool["cov"][rows]
        z_last = z.copy()
        redo = np.flatnonzero(pool["frozen"][rows])
        if len(redo):  # ORU
            r = rows[redo]
            mean[redo], cov[redo], z_last[redo] = self._reupdate(
                pool["frozen_mean"][r], pool["frozen_cov"][r], pool["z_last"][r], z[redo], gap[redo]
            )
        pool["mean"][rows], pool["cov"][rows] = self.kf.update(mean, cov, z)
        pool["z_last"][rows] = z_last
        pool["observed"][rows] = True
        pool["frozen"][rows] = False

    def _reupdate(self, mean, cov, z1, z2, gap):
        """ORU: from the state saved at the first missed frame, re-run the filter through the
        gap on virtual observations on the line from the last measurement ``z1`` to the new one
        ``z2`` (centre, width and height linear); the last of them is ``z2`` itself (official
        ``unfreeze``). Returns the state and the last virtual measurement (R, 4)."""
        x1, y1 = z1[:, 0, None], z1[:, 1, None]  # (R, 1)
        w1, h1 = np.sqrt(z1[:, 2] * z1[:, 3])[:, None], np.sqrt(z1[:, 2] / z1[:, 3])[:, None]
        x2, y2 = z2[:, 0, None], z2[:, 1, None]
        w2, h2 = np.sqrt(z2[:, 2] * z2[:, 3])[:, None], np.sqrt(z2[:, 2] / z2[:, 3])[:, None]
        g = gap[:, None]
        dx, dy, dw, dh = (x2 - x1) / g, (y2 - y1) / g, (w2 - w1) / g, (h2 - h1) / g
        steps = np.arange(1, int(gap.max()) + 1)  # (G,)
        w, h = w1 + steps * dw, h1 + steps * dh  # (R, G)
        virtual = np.stack([x1 + steps * dx, y1 + steps * dy, w * h, w / h], axis=2)  # (R, G, 4)
        last = virtual[np.arange(len(gap)), gap - 1]  # (R, 4) the last one: the new detection
        if (gap == gap[0]).all():  # one gap length (the usual case): no row selection
            for i in range(int(gap[0])):
                mean, cov = self.kf.update(mean, cov, virtual[:, i])
                if i + 1 < gap[0]:
                    mean, cov = self.kf.predict(mean, cov)
            return mean, cov, last
        mean, cov = mean.copy(), cov.copy()
        for i in range(len(steps)):
            on = np.flatnonzero(gap > i)
            mean[on], cov[on] = self.kf.update(mean[on], cov[on], virtual[on, i])
            more = on[gap[on] > i + 1]
            if len(more):
                mean[more], cov[more] = self.kf.predict(mean[more], cov[more])
        return mean, cov, last

    def _start(self, pool: TrackStore, dets: Detections, det_rows: np.ndarray) -> None:
        k = len(det_rows)
        mean, cov = self.kf.initiate(_xyxy_to_z(dets.boxes[det_rows]))
        d = self.delta_t
        pool.append(
            mean=mean,
            cov=cov,
            track_id=self._new_ids(k),
            score=dets.scores[det_rows],
            cls=dets.classes[det_rows],
            det=det_rows,
            time_since_update=np.zeros(k, np.int64),
            hit_streak=np.zeros(k, np.int64),
            age=np.zeros(k, np.int64),
            last_obs=np.full((k, 5), -1.0),  # the first box is not an observation (official)
            velocity=np.zeros((k, 2)),
            obs=np.zeros((k, d, 5)),
            obs_age=np.full((k, d), _NO_AGE, np.int64),
            observed=np.zeros(k, bool),
            frozen=np.zeros(k, bool),
            frozen_mean=np.zeros((k, 7)),
            frozen_cov=np.zeros((k, 7, 7)),
            z_last=np.zeros((k, 4)),
        )

    def _warp(self, pool: TrackStore, warp: np.ndarray) -> None:
        """Camera motion: the Kalman states (live and saved) and the observations move into
        the current frame (centre through the affine, sizes by its scale)."""
        pool["mean"], pool["cov"] = warp_states(pool["mean"], pool["cov"], warp, "xysr")
        pool["frozen_mean"], pool["frozen_cov"] = warp_states(
            pool["frozen_mean"], pool["frozen_cov"], warp, "xysr"
        )
        a = np.asarray(warp, dtype=np.float64)
        scale = float(np.sqrt(abs(np.linalg.det(a[:, :2]))))

        def move(boxes: np.ndarray) -> np.ndarray:  # (K, >=4) x1, y1, x2, y2, ...
            cx, cy = _centres(boxes)
            c = np.stack([cx, cy], axis=1) @ a[:, :2].T + a[:, 2]
            half = (boxes[:, 2:4] - boxes[:, :2]) * (scale / 2.0)
            out = boxes.copy()
            out[:, :2], out[:, 2:4] = c - half, c + half
            return out

        real = pool["last_obs"].sum(1) >= 0
        pool["last_obs"][real] = move(pool["last_obs"][real])
        slots = pool["obs_age"] != _NO_AGE  # (T, delta_t)
        pool["obs"][slots] = move(pool["obs"][slots])
        z = pool["z_last"]
        z[:, :2] = z[:, :2] @ a[:, :2].T + a[:, 2]
        z[:, 2] *= scale**2
