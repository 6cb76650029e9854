"""A tracker of your own, plugged into ``stcmot track --tracker``.

The minimal IoU tracker of docs/trackers.md ("Writing a tracker"): boxes linked frame to
frame by IoU, no motion model. One file, one decorator; the base class gives ``update``,
``reset()``, per-class tracking and per-instance ids:

    stcmot track --import examples/custom_tracker.py --detections path/to/dets \\
        --tracker iou_linker tracker.max_age=10 --out results_iou
"""

import numpy as np

from stcmot.trackers import TRACKERS, Tracker, Tracks
from stcmot.trackers.base import TrackStore
from stcmot.trackers.matching import PairwiseIoU


@TRACKERS.register("iou_linker")
class IoULinker(Tracker):
    """Boxes linked frame to frame by IoU, without a motion model."""

    def __init__(self, iou_threshold: float = 0.3, max_age: int = 5, **options):
        super().__init__(**options)
        self.iou_threshold = float(iou_threshold)  # a match needs IoU > this
        self.max_age = int(max_age)  # frames a track is kept without a match

    def _new_pool(self) -> TrackStore:
        return TrackStore(
            box=np.zeros((0, 4), np.float32),
            track_id=np.zeros(0, np.int64),
            score=np.zeros(0, np.float32),
            cls=np.zeros(0, np.int64),
            det=np.zeros(0, np.int64),
            missed=np.zeros(0, np.int64),
        )

    def _step(self, pool: TrackStore, dets, warp) -> Tracks:
        matches, _, new = PairwiseIoU(pool["box"], dets.boxes).assign(1.0 - self.iou_threshold)
        rows, cols = matches[:, 0], matches[:, 1]
        pool["missed"] += 1
        pool["missed"][rows] = 0
        pool["det"][rows] = cols
        pool["box"][rows] = dets.boxes[cols]
        pool["score"][rows] = dets.scores[cols]
        pool["cls"][rows] = dets.classes[cols]
        pool.append(
            box=dets.boxes[new],
            track_id=self._new_ids(len(new)),
            score=dets.scores[new],
            cls=dets.classes[new],
            det=new,
            missed=np.zeros(len(new), np.int64),
        )
        pool.keep(pool["missed"] <= self.max_age)
        out = np.flatnonzero(pool["missed"] == 0)
        return Tracks(
            pool["box"][out],
            pool["track_id"][out],
            pool["score"][out],
            pool["cls"][out],
            pool["det"][out],
        )
