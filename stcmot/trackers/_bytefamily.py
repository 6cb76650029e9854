"""What ByteTrack and BoT-SORT share: the track states, the Kalman update of matched tracks and
the duplicate check (BoT-SORT is ByteTrack's association with another Kalman state layout).

Each tracker keeps its own cascade (``_step``) and pool columns; the pools hold at least
``mean, cov, state, activated, blacklisted, score, cls, frame, start, det, box``.
"""

from __future__ import annotations

import numpy as np

from stcmot.trackers.base import Tracker, TrackStore
from stcmot.trackers.kalman import xyah_to_xyxy, xywh_to_xyxy
from stcmot.trackers.matching import PairwiseIoU

TRACKED, LOST = 1, 2  # removed tracks are deleted from the pool
# Official quirk, kept for identical tracks: a lost track that expires is marked removed but
# stays in the lost list for one more frame (``lost_stracks`` is filtered against the removed
# list *before* this frame's removals are added), so it can still be re-found in stage 1 of the
# next frame and counts as lost in the duplicate check. A track re-found that way is in the
# removed list for good ("blacklisted"): the next time it is lost it is dropped at once.
EXPIRED = 3
_TO_XYXY = {"xyah": xyah_to_xyxy, "xywh": xywh_to_xyxy}  # Kalman means -> x1, y1, x2, y2


class ByteFamily(Tracker):
    """Base of the ByteTrack-style trackers: ``kf`` is the Kalman filter, ``state_layout``
    (``"xyah"`` or ``"xywh"``) its state, which gives the boxes of the duplicate check."""

    def _update_matched(self, pool, rows, det_rows, dets, meas) -> None:
        """Kalman update (official ``update`` / ``re_activate``) of pool rows with detections."""
        if len(rows) == 0:
            return
        pool["mean"][rows], pool["cov"][rows] = self.kf.update(
            pool["mean"][rows], pool["cov"][rows], meas[det_rows]
        )
        state = pool["state"]
        pool["blacklisted"][rows] |= state[rows] == EXPIRED
        state[rows] = TRACKED
        pool["activated"][rows] = True
        pool["score"][rows] = dets.scores[det_rows]
        pool["cls"][rows] = dets.classes[det_rows]
        pool["frame"][rows] = self.frame_id
        pool["det"][rows] = det_rows
        pool["box"][rows] = dets.boxes[det_rows]

    def _expire(self, pool: TrackStore, state0: np.ndarray, remove: np.ndarray) -> None:
        """End of a frame's association: lost tracks (lost before this frame and not found)
        expire after ``max_time_lost`` frames; expired ones not re-found go now, re-found
        expired ones as soon as they are lost again; rows in ``remove`` go too. ``state0``:
        the states at the start of the frame."""
        state = pool["state"]
        lost = state == LOST
        expire = lost & (state0 == LOST) & (self.frame_id - pool["frame"] > self.max_time_lost)
        state[expire] = EXPIRED
        remove = remove | ((state0 == EXPIRED) & (state == EXPIRED))
        remove |= (state0 == TRACKED) & lost & pool["blacklisted"]
        if remove.any():
            pool.keep(~remove)

    def _remove_duplicates(self, pool: TrackStore) -> np.ndarray:
        """Tracked and lost tracks with IoU > 0.85: keep the one tracked for longer (official
        ``remove_duplicate_stracks``; a tie drops the tracked one). Returns the (T, 4) ``x1, y1,
        x2, y2`` boxes of the tracks kept."""
        b = _TO_XYXY[self.state_layout](pool["mean"])
        state = pool["state"]
        tracked = (state == TRACKED).nonzero()[0]
        lost = (state >= LOST).nonzero()[0]
        if not len(tracked) or not len(lost):
            return b
        r, c, _ = PairwiseIoU(b[tracked], b[lost], plus_one=self.iou_plus_one).candidates(0.15)
        if not len(r):
            return b
        p, q = tracked[r], lost[c]
        age = pool["frame"] - pool["start"]
        drop = np.where(age[p] > age[q], q, p)
        keep = np.ones(len(pool), bool)
        keep[drop] = False
        pool.keep(keep)
        return b[keep]


def normalise(x: np.ndarray) -> np.ndarray:
    """Rows scaled to unit L2 norm (zero rows stay zero), as float32."""
    x = np.asarray(x, dtype=np.float64)  # the norm of a large float32 vector overflows float32
    return (x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)).astype(np.float32)
