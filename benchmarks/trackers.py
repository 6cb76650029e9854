"""Tracker update throughput on noisy detections made from a real UAVDT sequence.

Usage: ``python benchmarks/trackers.py [UAVDT_ROOT] [SEQ]`` (default ../shared/data/uavdt,
M0101). Prints frames/s and boxes/s of ``update`` alone (input made beforehand, one warm-up run).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "trackers"))

from _noisy_dets import _uavdt_gt, uavdt_detections  # noqa: E402

from stcmot.trackers import build  # noqa: E402

CONFIGS = {
    "bytetrack iou": ("bytetrack", {"mode": "iou"}),
    "bytetrack iou per_class": ("bytetrack", {"mode": "iou", "per_class": True}),
    "sort": ("sort", {}),
}


def main(root: str = str(REPO.parent / "shared" / "data" / "uavdt"), seq: str = "M0101") -> None:
    n_frames = int(_uavdt_gt(str(Path(root)), seq)[0].max())
    frames = uavdt_detections(Path(root), seq, n_frames=n_frames, seed=0)
    n_boxes = sum(len(f) for f in frames)
    print(f"{seq}: {len(frames)} frames, {n_boxes} boxes ({n_boxes / len(frames):.1f}/frame)")
    for label, (name, params) in CONFIGS.items():
        for _ in range(2):  # warm-up, then timed
            t = build(name, **params)
            start = time.perf_counter()
            for dets in frames:
                t.update(dets)
            dt = time.perf_counter() - start
        print(f"{label:>24}: {len(frames) / dt:8.0f} frames/s {n_boxes / dt:10.0f} boxes/s")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    default_root = str(REPO.parent / "shared" / "data" / "uavdt")
    parser.add_argument("root", nargs="?", default=default_root, help="folder holding GT/")
    parser.add_argument("seq", nargs="?", default="M0101", help="sequence (M0101)")
    args = parser.parse_args()
    if not (Path(args.root) / "GT").is_dir():
        print(f"UAVDT ground truth not found at {args.root} (no GT/ folder): nothing to benchmark.")
    else:
        main(args.root, args.seq)
