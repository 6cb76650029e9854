"""ByteTrack: the STCMOT/FairMOT embedding cascade (``mode="reid"``) and the original IoU-only
BYTETracker of ifzhang/ByteTrack (``mode="iou"``), vectorized over tracks and detections.

The steps are the published ones, in their order (docs/trackers.md lists them); every
assignment goes through :mod:`stcmot.trackers.matching`, which holds the speed switches."""

from __future__ import annotations

from typing import Any

import numpy as np

from stcmot.detections import Detections
from stcmot.errors import StcmotError
from stcmot.trackers import TRACKERS
from stcmot.trackers._bytefamily import LOST, TRACKED, ByteFamily, normalise
from stcmot.trackers.base import Tracks, TrackStore
from stcmot.trackers.cmc import warp_states
from stcmot.trackers.kalman import XYAHKalmanFilter, xyah_to_xyxy, xyxy_to_xyah
from stcmot.trackers.matching import PairwiseIoU, assign, cosine_distance

__all__ = ["ByteTrack"]

# Defaults per mode. iou: ifzhang/ByteTrack BYTETracker and its demo arguments; reid: the STCMOT
# (= FairMOT/MCMOT byte) tracker, the cascade of the official multitracker_byte.py (its steps and
# values in docs/trackers.md, "The cascade, step by step").
_DEFAULTS = {
    "iou": {
        "track_thresh": 0.5,  # high-score band: score > track_thresh
        "low_thresh": 0.1,  # low band: low_thresh < score < track_thresh
        "match_thresh": 0.8,  # stage 1, 1 - IoU * score
        "low_match_thresh": 0.5,  # stage 2 (low band), 1 - IoU
        "unconfirmed_thresh": 0.7,  # 1 - IoU * score
        "mot20": False,
    },
    "reid": {
        "track_thresh": 0.4,  # conf_thres
        "low_thresh": 0.2,
        "match_thresh": 0.7,  # stage 1, embedding + motion
        "iou_thresh": 0.5,  # stage 2, 1 - IoU, high band
        "low_match_thresh": 0.4,  # stage 3, 1 - IoU, low band
        "unconfirmed_thresh": 0.7,
        "embedding_weight": 0.98,  # lambda: 0.98 cosine + 0.02 squared Mahalanobis
        "gating_threshold": 9.4877,  # chi2(4 dof, 0.95)
        "feature_momentum": 0.9,  # smooth = 0.9 smooth + 0.1 new
    },
}
_REID_ONLY = ("iou_thresh", "embedding_weight", "gating_threshold", "feature_momentum")
_IOU_ONLY = ("mot20",)


@TRACKERS.register("bytetrack")
class ByteTrack(ByteFamily):
    """ByteTrack association with a high and a low score band (two modes).

    ``mode="reid"`` (default) is the STCMOT tracker: stage 1 matches high-score detections to
    tracked and lost tracks by the smoothed-embedding cosine distance fused with the gated
    Mahalanobis distance; stage 2 by IoU; stage 3 matches low-score detections by IoU.
    It needs ``Detections.embeddings``. ``mode="iou"`` is the original ByteTrack (no
    embeddings). Defaults are the official values of each mode; None means "the mode's
    default" (see ``docs/trackers.md``).

    Args:
        mode: ``"reid"`` or ``"iou"``.
        track_thresh: high band, ``score > track_thresh`` (iou 0.5, reid 0.4).
        low_thresh: low band, ``low_thresh < score < track_thresh`` (iou 0.1, reid 0.2).
        new_track_thresh: a leftover high detection starts a track if ``score >=`` this
            (iou ``track_thresh + 0.1``, reid ``track_thresh``).
        match_thresh: stage-1 cost limit (iou 0.8 on ``1 - IoU * score``; reid 0.7 on the
            fused embedding/motion cost).
        iou_thresh: reid stage-2 limit on ``1 - IoU`` (0.5).
        low_match_thresh: low-band stage limit on ``1 - IoU`` (iou 0.5, reid 0.4).
        low_match_lost: the low-band stage also matches the lost tracks left after stage 1
            (re-finding them with a low-score box), not only the tracks tracked in the previous
            frame. False (default) is the official ByteTrack; True is what Roboflow's
            ``trackers`` ByteTrackTracker does, and on noisy UAV streams (a quarter of the true
            boxes with a low score) it recovers many more boxes.
        unconfirmed_thresh: limit for tracks seen once (0.7; iou mode fuses the score).
        mot20: iou mode: do not multiply IoU by the detection score (ByteTrack's ``--mot20``).
        embedding_weight: reid: weight of the cosine distance against the squared
            Mahalanobis distance (0.98).
        gating_threshold: reid: squared Mahalanobis gate (9.4877 = chi2 0.95, 4 dof).
        feature_momentum: reid: EMA weight of the smoothed embedding (0.9).
        track_buffer: frames a lost track is kept, at 30 frames/s (30).
        frame_rate: the video's frames per second; the buffer is
            ``int(frame_rate / 30 * track_buffer)`` frames, as in ByteTrack (30).
        iou_plus_one: IoU with ``cython_bbox``'s +1 pixel convention, as both official codes.
        output_box: ``"kalman"`` (the filtered state, official) or ``"detection"`` (the
            matched input box).
        **options: the options every tracker has (``per_class``, ``cmc``, ``min_box_area``,
            ``max_aspect_ratio``, ``class_vote``): :class:`~stcmot.trackers.TrackerOptions`.
    """

    def __init__(
        self,
        mode: str = "reid",
        *,
        track_thresh: float | None = None,
        low_thresh: float | None = None,
        new_track_thresh: float | None = None,
        match_thresh: float | None = None,
        iou_thresh: float | None = None,
        low_match_thresh: float | None = None,
        unconfirmed_thresh: float | None = None,
        low_match_lost: bool = False,
        mot20: bool | None = None,
        embedding_weight: float | None = None,
        gating_threshold: float | None = None,
        feature_momentum: float | None = None,
        track_buffer: int = 30,
        frame_rate: float = 30,
        iou_plus_one: bool = True,
        output_box: str = "kalman",
        **options: Any,
    ) -> None:
        if mode not in _DEFAULTS:
            raise StcmotError(f"bytetrack mode must be 'reid' or 'iou', got {mode!r}", field="mode")
        if output_box not in ("kalman", "detection"):
            raise StcmotError(
                f"output_box must be 'kalman' or 'detection', got {output_box!r}",
                field="output_box",
            )
        given = {
            "track_thresh": track_thresh,
            "low_thresh": low_thresh,
            "match_thresh": match_thresh,
            "iou_thresh": iou_thresh,
            "low_match_thresh": low_match_thresh,
            "unconfirmed_thresh": unconfirmed_thresh,
            "mot20": mot20,
            "embedding_weight": embedding_weight,
            "gating_threshold": gating_threshold,
            "feature_momentum": feature_momentum,
        }
        other = _IOU_ONLY if mode == "reid" else _REID_ONLY
        wrong = [k for k in other if given[k] is not None]
        if wrong:
            raise StcmotError(
                f"bytetrack mode={mode!r} has no parameter {', '.join(wrong)}", field=wrong[0]
            )
        p = {**_DEFAULTS[mode], **{k: v for k, v in given.items() if v is not None}}
        self.mode = mode
        self.track_thresh = float(p["track_thresh"])
        self.low_thresh = float(p["low_thresh"])
        if new_track_thresh is None:
            new_track_thresh = self.track_thresh + 0.1 if mode == "iou" else self.track_thresh
        self.new_track_thresh = float(new_track_thresh)
        self.match_thresh = float(p["match_thresh"])
        self.low_match_thresh = float(p["low_match_thresh"])
        self.unconfirmed_thresh = float(p["unconfirmed_thresh"])
        self.mot20 = bool(p.get("mot20", False))
        self.iou_thresh = p.get("iou_thresh")
        self.embedding_weight = p.get("embedding_weight")
        self.gating_threshold = p.get("gating_threshold")
        self.feature_momentum = p.get("feature_momentum")
        self.low_match_lost = bool(low_match_lost)
        self.track_buffer = int(track_buffer)
        self.frame_rate = float(frame_rate)
        self.max_time_lost = int(self.frame_rate / 30.0 * self.track_buffer)  # frames
        self.iou_plus_one = bool(iou_plus_one)
        self.output_box = output_box
        self.kf = XYAHKalmanFilter()
        super().__init__(**options)

    # -- Tracker hooks ------------------------------------------------------------------------
    def _validate(self, dets: Detections) -> None:
        if self.mode != "reid" or not len(dets):
            return
        if dets.embeddings is None:
            raise StcmotError(
                "bytetrack mode='reid' needs detection embeddings (Detections.embeddings); "
                "pass Detections with embeddings or use mode='iou'"
            )
        dim = dets.embeddings.shape[1]
        held = {p["feat"].shape[1] for p in self._pools.values() if len(p)}
        if held - {dim}:
            raise StcmotError(
                f"bytetrack mode='reid': embeddings of size {dim}, but the tracks hold size "
                f"{(held - {dim}).pop()}; one tracker instance needs one embedding size (reset() it first)"
            )

    def _new_pool(self) -> TrackStore:
        return TrackStore(
            mean=np.zeros((0, 8)),  # (T, 8) cx, cy, a, h and velocities
            cov=np.zeros((0, 8, 8)),  # (T, 8, 8)
            track_id=np.zeros(0, np.int64),
            state=np.zeros(0, np.int8),  # TRACKED or LOST
            activated=np.zeros(0, bool),  # False: seen once, not reported yet ("unconfirmed")
            blacklisted=np.zeros(0, bool),  # re-found after expiring: dropped when lost again
            score=np.zeros(0, np.float32),
            cls=np.zeros(0, np.int64),
            frame=np.zeros(0, np.int64),  # last frame matched ("end_frame")
            start=np.zeros(0, np.int64),  # frame created ("start_frame")
            det=np.zeros(0, np.int64),  # detection matched in this frame, -1 if none
            box=np.zeros((0, 4), np.float32),  # that detection's box
            feat=np.zeros((0, 0), np.float32),  # (T, D) smoothed embedding (reid mode)
        )

    def _update_matched(self, pool, rows, det_rows, dets, meas):
        """Kalman update (ByteTrack ``update``/``re_activate``) of pool rows with detections;
        reid mode also smooths their embeddings."""
        super()._update_matched(pool, rows, det_rows, dets, meas)
        if self.mode == "reid" and len(rows):
            new = normalise(dets.embeddings[det_rows])
            m = self.feature_momentum
            pool["feat"][rows] = normalise(m * pool["feat"][rows] + (1 - m) * new)

    def _step(self, pool: TrackStore, dets: Detections, warp: np.ndarray | None) -> Tracks:
        f = self.frame_id
        if not len(pool) and not len(dets):
            return Tracks.empty()
        if self.mode == "reid" and dets.embeddings is None:  # only an empty frame gets here
            dets = Detections(dets.boxes, dets.scores, dets.classes, np.zeros((0, 1), np.float32))
        scores = dets.scores
        boxes = dets.boxes.astype(np.float64)
        meas = xyxy_to_xyah(boxes)  # (N, 4)
        high = (scores > self.track_thresh).nonzero()[0]
        low = ((scores > self.low_thresh) & (scores < self.track_thresh)).nonzero()[0]
        pool["det"][:] = -1
        state0 = pool["state"].copy()
        tracked0 = state0 == TRACKED
        is_unconfirmed = tracked0 & ~pool["activated"]
        unconfirmed = is_unconfirmed.nonzero()[0]
        strack_pool = (~is_unconfirmed).nonzero()[0]  # activated tracked, lost and expired

        # Predict tracked and lost tracks (not the unconfirmed ones, as official); a lost
        # track's height velocity is zeroed first.
        if len(strack_pool) == len(pool) > 0:  # every track: in place, no gather
            pool["mean"][~tracked0, 7] = 0.0
            pool["mean"], pool["cov"] = self.kf.predict(pool["mean"], pool["cov"])
        elif len(strack_pool):
            mean, cov = pool["mean"][strack_pool], pool["cov"][strack_pool]
            mean[~tracked0[strack_pool], 7] = 0.0
            pool["mean"][strack_pool], pool["cov"][strack_pool] = self.kf.predict(mean, cov)
        if warp is not None and len(pool):
            pool["mean"], pool["cov"] = warp_states(pool["mean"], pool["cov"], warp, "xyah")
        # The IoU of every predicted track with every detection, shared by the stages below.
        iou = PairwiseIoU(xyah_to_xyxy(pool["mean"]), boxes, plus_one=self.iou_plus_one)
        fuse = self.mode == "iou" and not self.mot20  # iou mode: 1 - IoU * score

        # The stages below only read the predicted states: the Kalman updates of all matched
        # tracks (disjoint rows) are applied together at the end.
        matched_rows, matched_dets = [], []

        # Stage 1: high-score detections vs tracked + lost tracks.
        if self.mode == "iou":
            m, u_trk, u_det = iou.assign(
                self.match_thresh,
                rows=strack_pool,
                cols=high,
                scores=scores[high] if fuse else None,
            )
        else:
            cost = self._embedding_cost(pool, strack_pool, dets, meas, high)
            m, u_trk, u_det = assign(cost, self.match_thresh, (len(strack_pool), len(high)))
        matched_rows.append(strack_pool[m[:, 0]])
        matched_dets.append(high[m[:, 1]])
        r_tracked = strack_pool[u_trk]
        # lost tracks wait for stage 1 of the next frame (official), or try the low band too
        r_lost = r_tracked[~tracked0[r_tracked]] if self.low_match_lost else None
        r_tracked = r_tracked[tracked0[r_tracked]]
        r_high = high[u_det]

        if self.mode == "reid":
            # Stage 2: remaining high detections vs remaining tracked tracks, 1 - IoU.
            m, u_trk, u_det = iou.assign(self.iou_thresh, rows=r_tracked, cols=r_high)
            matched_rows.append(r_tracked[m[:, 0]])
            matched_dets.append(r_high[m[:, 1]])
            r_tracked, r_high = r_tracked[u_trk], r_high[u_det]

        # Low-score stage (BYTE): low detections vs the still unmatched tracked tracks (and,
        # with low_match_lost, the lost ones, in pool order).
        rows = np.sort(np.concatenate([r_tracked, r_lost])) if self.low_match_lost else r_tracked
        m, u_trk, _ = iou.assign(self.low_match_thresh, rows=rows, cols=low)
        matched_rows.append(rows[m[:, 0]])
        matched_dets.append(low[m[:, 1]])
        unmatched = rows[u_trk]
        if self.low_match_lost:
            unmatched = unmatched[tracked0[unmatched]]  # lost and expired ones stay so
        pool["state"][unmatched] = LOST  # unmatched low detections are dropped

        # Unconfirmed tracks (seen once) vs the remaining high detections.
        m, u_unc, u_det = iou.assign(
            self.unconfirmed_thresh,
            rows=unconfirmed,
            cols=r_high,
            scores=scores[r_high] if fuse else None,
        )
        matched_rows.append(unconfirmed[m[:, 0]])
        matched_dets.append(r_high[m[:, 1]])
        self._update_matched(
            pool, np.concatenate(matched_rows), np.concatenate(matched_dets), dets, meas
        )
        remove = np.zeros(len(pool), bool)
        remove[unconfirmed[u_unc]] = True
        new = r_high[u_det]
        new = new[scores[new] >= self.new_track_thresh]

        self._expire(pool, state0, remove)

        # New tracks, ids in detection order; reported at once only on the first frame.
        if len(new):
            mean, cov = self.kf.initiate(meas[new])
            k = len(new)
            feat = (
                normalise(dets.embeddings[new])
                if self.mode == "reid"
                else np.zeros((k, pool["feat"].shape[1]), np.float32)
            )
            pool.append(
                mean=mean,
                cov=cov,
                track_id=self._new_ids(k),
                state=np.full(k, TRACKED, np.int8),
                activated=np.full(k, f == 1),
                blacklisted=np.zeros(k, bool),
                score=scores[new],
                cls=dets.classes[new],
                frame=np.full(k, f),
                start=np.full(k, f),
                det=new,
                box=dets.boxes[new],
                feat=feat,
            )
        track_boxes = self._remove_duplicates(pool)  # (T, 4) boxes of the states kept

        out = ((pool["state"] == TRACKED) & pool["activated"]).nonzero()[0]
        box = track_boxes[out] if self.output_box == "kalman" else pool["box"][out]
        return Tracks(
            box.astype(np.float32),
            pool["track_id"][out],
            pool["score"][out],
            pool["cls"][out],
            pool["det"][out],
        )

    def _embedding_cost(self, pool, rows, dets, meas, det_rows):
        """cost_block: ``w * cosine + (1 - w) * maha^2``, inf where ``maha^2 > gate`` (FairMOT
        ``fuse_motion``)."""
        feat = pool["feat"][rows]
        emb = dets.embeddings[det_rows]
        z = meas[det_rows]
        mean, cov = pool["mean"][rows], pool["cov"][rows]
        w, gate = self.embedding_weight, self.gating_threshold

        def block(r0, r1):
            cos = cosine_distance(feat[r0:r1], emb)  # (r, M)
            maha = self.kf.gating_distance(mean[r0:r1], cov[r0:r1], z)  # (r, M)
            cost = w * cos + (1 - w) * maha
            cost[maha > gate] = np.inf
            return cost

        return block
