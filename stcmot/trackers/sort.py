"""SORT (Bewley et al. 2016, abewley/sort): Kalman on (x, y, s, r) and one IoU assignment,
vectorized over tracks, with per-instance ids."""

from __future__ import annotations

from typing import Any

import numpy as np

from stcmot.detections import Detections
from stcmot.errors import StcmotError
from stcmot.trackers import TRACKERS
from stcmot.trackers.base import Tracker, Tracks, TrackStore
from stcmot.trackers.cmc import warp_states
from stcmot.trackers.kalman import XYSRKalmanFilter, xysr_to_xyxy, xyxy_to_xysr
from stcmot.trackers.matching import PairwiseIoU, sparse_assignment

__all__ = ["Sort"]


@TRACKERS.register("sort")
class Sort(Tracker):
    """SORT as published: every detection is associated by IoU with the predicted tracks.

    A track is reported in a frame when it was matched in that frame and has been matched in
    ``min_hits`` consecutive frames, or while the tracker is in its first ``min_hits`` frames;
    it is deleted after ``max_age`` frames without a match. The reported box is the Kalman
    state after the update (``output_box="kalman"``, as published) or the matched detection.

    Args:
        max_age: frames a track survives without a match (official 1).
        min_hits: consecutive matches before a track is reported (official 3).
        iou_threshold: a match needs IoU >= this (official 0.3).
        det_thresh: ignore detections with score < this; None (official) uses every box.
        output_box: ``"kalman"`` or ``"detection"``.
        **options: the options every tracker has (``per_class``, ``cmc``, ``min_box_area``,
            ``max_aspect_ratio``, ``class_vote``): :class:`~stcmot.trackers.TrackerOptions`.

    Differences from abewley/sort, on purpose: ids count per instance (its class-level counter
    never resets); new tracks born in one frame get ids in detection order.
    """

    state_layout = "xysr"

    def __init__(
        self,
        max_age: int = 1,
        min_hits: int = 3,
        iou_threshold: float = 0.3,
        det_thresh: float | None = None,
        output_box: str = "kalman",
        **options: Any,
    ) -> None:
        if output_box not in ("kalman", "detection"):
            raise StcmotError(
                f"output_box must be 'kalman' or 'detection', got {output_box!r}",
                field="output_box",
            )
        self.max_age = int(max_age)
        self.min_hits = int(min_hits)
        self.iou_threshold = float(iou_threshold)
        self.det_thresh = det_thresh
        self.output_box = output_box
        self.kf = XYSRKalmanFilter()
        super().__init__(**options)

    def _new_pool(self) -> TrackStore:
        return TrackStore(
            mean=np.zeros((0, 7)),  # (T, 7) cx, cy, s, r, vx, vy, vs
            cov=np.zeros((0, 7, 7)),
            track_id=np.zeros(0, np.int64),
            time_since_update=np.zeros(0, np.int64),  # frames
            hit_streak=np.zeros(0, np.int64),
            score=np.zeros(0, np.float32),
            cls=np.zeros(0, np.int64),
            det=np.zeros(0, np.int64),
            box=np.zeros((0, 4), np.float32),
        )

    def associate(self, det_boxes: np.ndarray, trk_boxes: np.ndarray):
        """SORT's ``associate_detections_to_trackers``: matches (K, 2) ``(det, trk)``,
        unmatched detections and unmatched tracks.

        When every detection and track has at most one partner above ``iou_threshold``, those
        pairs are taken directly; otherwise total IoU is maximised and pairs below the
        threshold are dropped (the published algorithm, including its shortcut).
        """
        nd, nt = len(det_boxes), len(trk_boxes)
        r, c, iou = PairwiseIoU(det_boxes, trk_boxes).overlaps()  # the pairs with IoU > 0
        v = -iou  # the solver maximises the total IoU
        above = iou > self.iou_threshold
        if (
            above.any()
            and np.bincount(r[above], minlength=nd).max() == 1
            and np.bincount(c[above], minlength=nt).max() == 1
        ):
            m = np.stack([r[above], c[above]], axis=1)
        else:
            m, _, _ = sparse_assignment(r, c, v, (nd, nt), fill=0.0)
            pair_iou = np.zeros(len(m))
            if len(m):
                key = r * max(nt, 1) + c  # look the assigned pairs' IoU up among the candidates
                order = np.argsort(key)
                pos = order[np.searchsorted(key[order], m[:, 0] * max(nt, 1) + m[:, 1])]
                pair_iou = iou[pos]
            m = m[pair_iou >= self.iou_threshold]
        um_det = np.setdiff1d(np.arange(nd), m[:, 0])
        um_trk = np.setdiff1d(np.arange(nt), m[:, 1])
        return m.astype(np.int64).reshape(-1, 2), um_det, um_trk

    def _step(self, pool: TrackStore, dets: Detections, warp: np.ndarray | None) -> Tracks:
        if self.det_thresh is not None:
            dets_index = np.flatnonzero(dets.scores >= self.det_thresh)
        else:
            dets_index = np.arange(len(dets))
        d = dets.take(dets_index)
        pool["det"][:] = -1

        # Predict every track; the area velocity is zeroed when it would make the area <= 0.
        if len(pool):
            mean = pool["mean"]
            mean[mean[:, 6] + mean[:, 2] <= 0, 6] = 0.0
            pool["mean"], pool["cov"] = self.kf.predict(mean, pool["cov"])
            pool["hit_streak"][pool["time_since_update"] > 0] = 0
            pool["time_since_update"] += 1
            if warp is not None:
                pool["mean"], pool["cov"] = warp_states(pool["mean"], pool["cov"], warp, "xysr")
            pool.keep(np.isfinite(xysr_to_xyxy(pool["mean"])).all(1))  # as official: NaN boxes go
        trk_boxes = xysr_to_xyxy(pool["mean"])

        m, um_det, _ = self.associate(d.boxes.astype(np.float64), trk_boxes)
        rows, det_rows = m[:, 1], m[:, 0]
        if len(rows):
            z = xyxy_to_xysr(d.boxes[det_rows])
            pool["mean"][rows], pool["cov"][rows] = self.kf.update(
                pool["mean"][rows], pool["cov"][rows], z
            )
            pool["time_since_update"][rows] = 0
            pool["hit_streak"][rows] += 1
            pool["score"][rows] = d.scores[det_rows]
            pool["cls"][rows] = d.classes[det_rows]
            pool["det"][rows] = det_rows
            pool["box"][rows] = d.boxes[det_rows]
        if len(um_det):
            mean, cov = self.kf.initiate(xyxy_to_xysr(d.boxes[um_det]))
            k = len(um_det)
            pool.append(
                mean=mean,
                cov=cov,
                track_id=self._new_ids(k),
                time_since_update=np.zeros(k, np.int64),
                hit_streak=np.zeros(k, np.int64),
                score=d.scores[um_det],
                cls=d.classes[um_det],
                det=um_det,
                box=d.boxes[um_det],
            )

        out = np.flatnonzero(
            (pool["time_since_update"] < 1)
            & ((pool["hit_streak"] >= self.min_hits) | (self.frame_id <= self.min_hits))
        )
        box = xysr_to_xyxy(pool["mean"][out]) if self.output_box == "kalman" else pool["box"][out]
        tracks = Tracks(
            np.asarray(box, np.float32),
            pool["track_id"][out].copy(),
            pool["score"][out].copy(),
            pool["cls"][out].copy(),
            dets_index[pool["det"][out]],
        )
        pool.keep(pool["time_since_update"] <= self.max_age)
        return tracks
