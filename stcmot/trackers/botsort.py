"""BoT-SORT (Aharon et al., 2022): ByteTrack's high/low score association with a ``cx, cy, w, h``
Kalman state, camera motion compensation of the track states and IoU-gated appearance,
vectorized over tracks and detections.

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
from stcmot.trackers.cmc import warp_xywh_states
from stcmot.trackers.kalman import XYWHKalmanFilter, xywh_to_xyxy, xyxy_to_xywh
from stcmot.trackers.matching import PairwiseIoU, assign, cosine_distance, iou_matrix

__all__ = ["BoTSORT"]


@TRACKERS.register("botsort")
class BoTSORT(ByteFamily):
    """BoT-SORT: ByteTrack's score bands, an x, y, w, h Kalman state, CMC, gated appearance.

    Stage 1 matches the high-score detections to the tracked and lost tracks on ``1 - IoU *
    score``; with appearance, a pair that overlaps (``1 - IoU <= proximity_thresh``) and looks
    alike (half the cosine distance ``<= appearance_thresh``) may instead cost that half cosine
    distance (the smaller of the two). Stage 2 matches the low-score detections to the tracked
    tracks left, on ``1 - IoU``; then the tracks seen once meet the high detections left (stage
    1's cost). Defaults are the official ones (``tools/track.py`` of NirAharon/BoT-SORT; see
    docs/trackers.md for each parameter's source).

    Args:
        track_high_thresh: high band, ``score > track_high_thresh`` (0.6).
        track_low_thresh: detections with ``score <= track_low_thresh`` are dropped; the low
            band is ``track_low_thresh < score < track_high_thresh`` (0.1).
        new_track_thresh: a leftover high detection starts a track if ``score >=`` this (0.7).
        track_buffer: frames a lost track is kept, at 30 frames/s (30).
        match_thresh: stage-1 cost limit (0.8).
        proximity_thresh: appearance is used only for pairs with ``1 - IoU <=`` this (0.5).
        appearance_thresh: ... and half cosine distance ``<=`` this (0.25).
        with_reid: use the detections' embeddings (``Detections.embeddings``) for appearance.
            None (default): whenever the detections carry them; True: require them (an error
            otherwise); False: never (the official default, whose embeddings come from a
            separate ReID network).
        feature_momentum: the smoothed embedding ``m * old + (1 - m) * new``, re-normalised
            (0.9, the official ``STrack.alpha``).
        mot20: do not multiply IoU by the detection score in stage 1 and the unconfirmed stage
            (BoT-SORT's ``--mot20``; False).
        low_match_thresh: stage-2 limit on ``1 - IoU`` (0.5, fixed in the official code).
        unconfirmed_thresh: limit for the tracks seen once (0.7, fixed in the official code).
        output_unconfirmed: report tracks seen in one frame only, as the official code does (its
            ``is_activated`` filter is commented out; True); False reports confirmed tracks only,
            as ByteTrack.
        frame_rate: the video's frames per second; the buffer is ``int(frame_rate / 30 *
            track_buffer)`` frames (30).
        iou_plus_one: IoU with ``cython_bbox``'s +1 pixel convention, as the official code.
        output_box: ``"kalman"`` (the filtered state, official) or ``"detection"`` (the
            matched input box).
        **options: the options every tracker has (``per_class``, ``cmc``, ``min_box_area``,
            ``max_aspect_ratio``, ``class_vote``): :class:`~stcmot.trackers.TrackerOptions`.
            ``cmc`` moves the track states with the camera (the published BoT-SORT; off by
            default, as it needs the frames).
    """

    state_layout = "xywh"

    def __init__(
        self,
        track_high_thresh: float = 0.6,
        track_low_thresh: float = 0.1,
        new_track_thresh: float = 0.7,
        track_buffer: int = 30,
        match_thresh: float = 0.8,
        proximity_thresh: float = 0.5,
        appearance_thresh: float = 0.25,
        with_reid: bool | None = None,
        feature_momentum: float = 0.9,
        mot20: bool = False,
        low_match_thresh: float = 0.5,
        unconfirmed_thresh: float = 0.7,
        output_unconfirmed: bool = True,
        frame_rate: float = 30,
        iou_plus_one: bool = True,
        output_box: str = "kalman",
        **options: Any,
    ) -> None:
        if output_box not in ("kalman", "detection"):
            raise StcmotError(
                f"output_box must be 'kalman' or 'detection', got {output_box!r}",
                field="output_box",
            )
        if with_reid not in (None, True, False):
            raise StcmotError(
                f"with_reid must be true, false or null, got {with_reid!r}", field="with_reid"
            )
        if not 0.0 <= feature_momentum <= 1.0:
            raise StcmotError(
                f"feature_momentum must be in [0, 1], got {feature_momentum}",
                field="feature_momentum",
            )
        self.track_high_thresh = float(track_high_thresh)
        self.track_low_thresh = float(track_low_thresh)
        self.new_track_thresh = float(new_track_thresh)
        self.track_buffer = int(track_buffer)
        self.match_thresh = float(match_thresh)
        self.proximity_thresh = float(proximity_thresh)
        self.appearance_thresh = float(appearance_thresh)
        self.with_reid = with_reid
        self.feature_momentum = float(feature_momentum)
        self.mot20 = bool(mot20)
        self.low_match_thresh = float(low_match_thresh)
        self.unconfirmed_thresh = float(unconfirmed_thresh)
        self.output_unconfirmed = bool(output_unconfirmed)
        self.frame_rate = float(frame_rate)
        self.max_time_lost = int(self.frame_rate / 30.0 * self.track_buffer)  # frames
        self.iou_plus_one = bool(iou_plus_one)
        self.output_box = output_box
        self.kf = XYWHKalmanFilter()
        super().__init__(**options)

    # -- Tracker hooks ------------------------------------------------------------------------
    def _validate(self, dets: Detections) -> None:
        if self.with_reid is False or not len(dets):
            return
        if dets.embeddings is None:
            if self.with_reid:
                raise StcmotError(
                    "botsort with_reid=true needs detection embeddings (Detections.embeddings); "
                    "pass Detections with embeddings or leave with_reid unset"
                )
            return
        dim = dets.embeddings.shape[1]
        held = {p["feat"].shape[1] for p in self._pools.values() if p["has_feat"].any()}
        if held - {dim}:
            raise StcmotError(
                f"botsort: embeddings of size {dim}, but the tracks hold size "
                f"{(held - {dim}).pop()}; one tracker instance needs one embedding size "
                "(reset() it first)"
            )

    def _new_pool(self) -> TrackStore:
        return TrackStore(
            mean=np.zeros((0, 8)),  # (T, 8) cx, cy, w, h and velocities
            cov=np.zeros((0, 8, 8)),  # (T, 8, 8)
            track_id=np.zeros(0, np.int64),
            state=np.zeros(0, np.int8),  # TRACKED, LOST or EXPIRED
            activated=np.zeros(0, bool),  # False: seen once ("unconfirmed")
            blacklisted=np.zeros(0, bool),  # re-found after expiring: dropped when lost again
            score=np.zeros(0, np.float32),
            cls=np.zeros(0, np.int64),
            frame=np.zeros(0, np.int64),  # last frame matched ("end_frame")
            start=np.zeros(0, np.int64),  # frame created ("start_frame")
            det=np.zeros(0, np.int64),  # detection matched in this frame, -1 if none
            box=np.zeros((0, 4), np.float32),  # that detection's box
            feat=np.zeros((0, 0), np.float32),  # (T, D) smoothed embedding
            has_feat=np.zeros(0, bool),  # feat holds an embedding
        )

    def _step(self, pool: TrackStore, dets: Detections, warp: np.ndarray | None) -> Tracks:
        f = self.frame_id
        if not len(pool) and not len(dets):
            return Tracks.empty()
        scores = dets.scores
        boxes = dets.boxes.astype(np.float64)  # (N, 4)
        meas = xyxy_to_xywh(boxes)  # (N, 4) cx, cy, w, h
        high = (scores > self.track_high_thresh).nonzero()[0]
        low = ((scores > self.track_low_thresh) & (scores < self.track_high_thresh)).nonzero()[0]
        # appearance: the high-score detections' embeddings (the official code embeds only those)
        emb = None
        if self.with_reid is not False and dets.embeddings is not None and len(high):
            emb = np.zeros((len(dets), dets.embeddings.shape[1]), np.float32)
            emb[high] = normalise(dets.embeddings[high])
            if pool["feat"].shape[1] != emb.shape[1]:  # first embeddings of this pool
                pool["feat"] = np.zeros((len(pool), emb.shape[1]), np.float32)
        pool["det"][:] = -1
        state0 = pool["state"].copy()
        tracked0 = state0 == TRACKED
        is_unconfirmed = tracked0 & ~pool["activated"]
        unconfirmed = is_unconfirmed.nonzero()[0]
        strack_pool = (~is_unconfirmed).nonzero()[0]  # confirmed tracked, lost and expired

        # Predict tracked and lost tracks (not the unconfirmed ones, as official); a lost
        # track's size velocities are zeroed first.
        if len(strack_pool):
            mean, cov = pool["mean"][strack_pool], pool["cov"][strack_pool]
            mean[~tracked0[strack_pool], 6:] = 0.0
            pool["mean"][strack_pool], pool["cov"][strack_pool] = self.kf.predict(mean, cov)
        if warp is not None and len(pool):  # every track, unconfirmed ones too (official)
            pool["mean"], pool["cov"] = warp_xywh_states(pool["mean"], pool["cov"], warp)
        track_boxes = xywh_to_xyxy(pool["mean"])  # (T, 4)
        # The IoU of every predicted track with every detection, shared by the stages below.
        iou = PairwiseIoU(track_boxes, boxes, plus_one=self.iou_plus_one)
        stage = _Stages(self, iou, track_boxes, boxes, scores, pool, emb)

        # The stages only read the predicted states: the updates of all matched tracks
        # (disjoint rows) are applied together at the end.
        # Stage 1: high-score detections vs confirmed tracked + lost tracks.
        m, u_trk, u_det = stage.assign(strack_pool, high, self.match_thresh, fused=True)
        rows_1, dets_1 = strack_pool[m[:, 0]], high[m[:, 1]]
        r_tracked = strack_pool[u_trk]
        r_tracked = r_tracked[tracked0[r_tracked]]  # lost tracks wait for the next stage 1
        r_high = high[u_det]

        # Stage 2: low-score detections vs the tracked tracks left, 1 - IoU.
        m, u_trk, _ = stage.assign(r_tracked, low, self.low_match_thresh, fused=False)
        rows_2, dets_2 = r_tracked[m[:, 0]], low[m[:, 1]]
        pool["state"][r_tracked[u_trk]] = LOST  # unmatched low detections are dropped

        # Unconfirmed tracks (seen once) vs the high detections left, stage 1's cost.
        m, u_unc, u_det = stage.assign(unconfirmed, r_high, self.unconfirmed_thresh, fused=True)
        rows_3, dets_3 = unconfirmed[m[:, 0]], r_high[m[:, 1]]
        self._update_matched(
            pool,
            np.concatenate([rows_1, rows_2, rows_3]),
            np.concatenate([dets_1, dets_2, dets_3]),
            dets,
            meas,
        )
        if emb is not None:  # high-score matches update the appearance; low ones have none
            self._update_features(pool, np.concatenate([rows_1, rows_3]), emb[dets_1], emb[dets_3])
        remove = np.zeros(len(pool), bool)
        remove[unconfirmed[u_unc]] = True
        new = r_high[u_det]
        new = new[scores[new] >= self.new_track_thresh]

        self._expire(pool, state0, remove)

        # New tracks, ids in detection order; confirmed at once only on the first frame.
        if len(new):
            mean, cov = self.kf.initiate(meas[new])
            k = len(new)
            dim = pool["feat"].shape[1]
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
                feat=emb[new] if emb is not None else np.zeros((k, dim), np.float32),
                has_feat=np.full(k, emb is not None),
            )
        track_boxes = self._remove_duplicates(pool)  # (T, 4) boxes of the tracks kept

        out = pool["state"] == TRACKED
        if not self.output_unconfirmed:
            out &= pool["activated"]
        out = out.nonzero()[0]
        box = track_boxes[out] if self.output_box == "kalman" else pool["box"][out]
        return Tracks(
            box.astype(np.float32),
            pool["track_id"][out],
            pool["score"][out],
            pool["cls"][out],
            pool["det"][out],
        )

    def _update_features(self, pool, rows, *new_parts):
        """The official exponential moving average: ``m * smooth + (1 - m) * new``, then
        re-normalised; a track without an embedding takes the new one."""
        if not len(rows):
            return
        new = np.concatenate(new_parts)  # (K, D), normalised
        m = self.feature_momentum
        had = pool["has_feat"][rows]
        smooth = np.where(had[:, None], m * pool["feat"][rows] + (1 - m) * new, new)
        pool["feat"][rows] = normalise(smooth)
        pool["has_feat"][rows] = True


class _Stages:
    """The association of one frame: each stage's cost from the shared IoU, with or without the
    appearance term."""

    def __init__(self, tracker, iou, track_boxes, det_boxes, scores, pool, emb):
        self.t = tracker
        self.iou = iou
        self.track_boxes, self.det_boxes = track_boxes, det_boxes
        self.scores = scores
        self.feat, self.has_feat = pool["feat"], pool["has_feat"]
        self.emb = emb  # (N, D) normalised embeddings of the high detections, or None

    def assign(self, rows: np.ndarray, cols: np.ndarray, thresh: float, fused: bool):
        """Assign tracks ``rows`` to detections ``cols``; ``fused``: the cost of stage 1 and of
        the unconfirmed stage (IoU times the score unless mot20, appearance when available),
        else ``1 - IoU``."""
        t = self.t
        scores = self.scores[cols] if fused and not t.mot20 else None
        if not fused or self.emb is None or not len(rows) or not len(cols):
            return self.iou.assign(thresh, rows, cols, scores)
        feat, has = self.feat[rows], self.has_feat[rows]
        emb = self.emb[cols]
        matrix = self.iou.matrix
        a, b = self.track_boxes[rows], self.det_boxes[cols]

        def block(r0: int, r1: int) -> np.ndarray:
            if matrix is not None:
                overlap = matrix[rows[r0:r1, None], cols]  # (r, C)
            else:
                overlap = iou_matrix(a[r0:r1], b, plus_one=t.iou_plus_one)
            motion = 1.0 - (overlap if scores is None else overlap * scores)
            # appearance (half the cosine distance), only for near and look-alike pairs
            looks = cosine_distance(feat[r0:r1], emb) / 2.0
            far = (1.0 - overlap) > t.proximity_thresh
            looks[far | (looks > t.appearance_thresh) | ~has[r0:r1, None]] = 1.0
            return np.minimum(motion, looks)

        return assign(block, thresh, (len(rows), len(cols)))
