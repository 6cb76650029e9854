"""Run one Roboflow ``trackers`` class on detection streams, in another Python environment.

``benchmarks/trackers.py --peer-python PYTHON`` calls this file with that interpreter for the
peers it cannot import (an environment that holds ``trackers`` but not stcmot or torch)::

    PYTHON benchmarks/_peer.py OCSORTTracker streams.npz out.npz RUNS

``streams.npz`` holds, per stream ``i``, ``rows_i`` (M, 6) ``x1, y1, x2, y2, score, class``
and ``frame_i`` (M,) 0-based frame numbers, plus ``n_frames_i``. The ``sv.Detections`` inputs
are built before the clock starts; one warm-up run on the first stream, then ``RUNS`` timed
runs over every stream; ``out.npz`` gets ``seconds`` (RUNS,) and, per stream, the reported
``ids_i``, ``boxes_i`` (xyxy) and ``frame_i`` of the last run, and ``version``. Needs only numpy, supervision
and trackers.
"""

from __future__ import annotations

import importlib.metadata
import sys
import time
from pathlib import Path

import numpy as np

# this folder holds trackers.py: with it on the path, `import trackers` would import that file
HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != HERE]


def main(argv: list[str]) -> int:
    import supervision as sv
    import trackers

    cls_name, src, dst, runs = argv[0], argv[1], argv[2], int(argv[3])
    data = np.load(src)
    n_streams = sum(1 for k in data.files if k.startswith("n_frames_"))
    inputs = []
    for i in range(n_streams):
        rows, frame = data[f"rows_{i}"], data[f"frame_{i}"]
        frames = [rows[frame == f] for f in range(int(data[f"n_frames_{i}"]))]
        inputs.append(
            [
                sv.Detections(
                    xyxy=d[:, :4].astype(np.float32),
                    confidence=d[:, 4].astype(np.float32),
                    class_id=d[:, 5].astype(int),
                )
                for d in frames
            ]
        )

    def run(streams):
        seconds, outputs = 0.0, []
        for dets in streams:
            tracker = getattr(trackers, cls_name)()
            start = time.perf_counter()
            outs = [tracker.update(d) for d in dets]
            seconds += time.perf_counter() - start
            outputs.append(outs)
        return seconds, outputs

    run(inputs[:1])  # warm-up
    times, outputs = [], []
    for _ in range(runs):
        dt, outputs = run(inputs)
        times.append(dt)
    result = {
        "seconds": np.array(times),
        "version": np.array(importlib.metadata.version("trackers")),
    }
    for i, outs in enumerate(outputs):
        ids, boxes, frame = [], [], []
        for f, out in enumerate(outs):
            tid = np.asarray(out.tracker_id if out.tracker_id is not None else [], np.int64)
            keep = tid >= 0
            ids.append(tid[keep])
            boxes.append(np.asarray(out.xyxy, np.float64).reshape(-1, 4)[keep])
            frame.append(np.full(int(keep.sum()), f, np.int64))
        result[f"ids_{i}"] = np.concatenate(ids) if ids else np.zeros(0, np.int64)
        result[f"boxes_{i}"] = np.concatenate(boxes) if boxes else np.zeros((0, 4))
        result[f"frame_{i}"] = np.concatenate(frame) if frame else np.zeros(0, np.int64)
    np.savez(dst, **result)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
