"""Seeded noisy detections for tracker tests: from the real UAVDT GT or from synthetic motion.

The noise model is the benchmark's (docs/benchmarks.md section 4): 10 %
of boxes dropped, 30 % of tracks get one 8-frame occlusion gap, centres jittered by 5 % of the
box size, about a quarter of the true boxes get a low score U(0.1, 0.5) (the others U(0.5, 1)),
about one false positive per frame, 85 % of them low-scored.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np


def add_noise(frames, ids, boxes, classes, n_frames, seed=0, image_size=(1024, 540)):
    """GT rows (frame 1-based, id, xyxy box, class) to a list of (N, 6) detection arrays."""
    rng = np.random.default_rng(seed)
    keep = rng.random(len(frames)) >= 0.10
    for tid in np.unique(ids):
        if rng.random() < 0.30:
            f = frames[ids == tid]
            start = rng.integers(f.min(), f.max() + 1)
            keep &= ~((ids == tid) & (frames >= start) & (frames < start + 8))
    b = boxes[keep].astype(np.float64)
    wh = b[:, 2:] - b[:, :2]
    b += np.tile(rng.normal(0, 0.05, (len(b), 2)) * wh, 2)  # centre jitter, size unchanged
    low = rng.random(len(b)) < 0.25
    scores = np.where(low, rng.uniform(0.1, 0.5, len(b)), rng.uniform(0.5, 1.0, len(b)))
    out_f, out = frames[keep], np.concatenate([b, scores[:, None], classes[keep, None]], axis=1)
    fp_f = np.arange(1, n_frames + 1)[rng.random(n_frames) < 0.9]
    xy = rng.uniform(0, 1, (len(fp_f), 2)) * (np.array(image_size) - 60)
    size = rng.uniform(15, 60, (len(fp_f), 2))
    fp_s = np.where(
        rng.random(len(fp_f)) < 0.85,
        rng.uniform(0.1, 0.5, len(fp_f)),
        rng.uniform(0.5, 0.8, len(fp_f)),
    )
    fp_c = rng.integers(0, max(1, int(classes.max()) + 1), len(fp_f))
    fps = np.concatenate([xy, xy + size, fp_s[:, None], fp_c[:, None]], axis=1)
    all_f = np.concatenate([out_f, fp_f])
    all_d = np.concatenate([out, fps])
    result = []
    for f in range(1, n_frames + 1):
        d = all_d[all_f == f]
        result.append(d[rng.permutation(len(d))].astype(np.float32))  # detector order is arbitrary
    return result


@functools.lru_cache(maxsize=4)
def _uavdt_gt(root: str, seq: str):
    import stcmot

    for s in stcmot.load_sequences(root, "uavdt", require_images=False):
        if s.name == seq:
            a = s.annotations
            xyxy = np.concatenate([a.boxes[:, :2], a.boxes[:, :2] + a.boxes[:, 2:]], axis=1)
            return a.frame.astype(np.int64), a.track_id.astype(np.int64), xyxy, a.category - 1
    raise KeyError(seq)


def uavdt_detections(root: Path, seq: str = "M0101", n_frames: int = 150, seed: int = 0):
    """Noisy (N, 6) detections for the first ``n_frames`` frames of a real UAVDT sequence."""
    frames, ids, boxes, classes = _uavdt_gt(str(root), seq)
    sel = frames <= n_frames
    return add_noise(
        frames[sel], ids[sel], boxes[sel], classes[sel].astype(np.float64), n_frames, seed
    )


def synthetic_detections(n_frames: int = 120, n_objects: int = 15, seed: int = 0):
    """Noisy detections of boxes moving at constant velocity (with entries and exits)."""
    rng = np.random.default_rng(seed + 1000)
    frames, ids, boxes, classes = [], [], [], []
    for k in range(n_objects):
        start = int(rng.integers(1, n_frames // 2))
        length = int(rng.integers(20, n_frames))
        xy = rng.uniform(50, 900, 2)
        v = rng.normal(0, 3, 2)
        wh = rng.uniform(20, 80, 2)
        for f in range(start, min(n_frames, start + length) + 1):
            p = xy + v * (f - start)
            frames.append(f)
            ids.append(k)
            boxes.append([*p, *(p + wh)])
            classes.append(k % 3)
    return add_noise(
        np.array(frames),
        np.array(ids),
        np.array(boxes, float),
        np.array(classes, float),
        n_frames,
        seed,
    )
