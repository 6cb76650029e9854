"""Per-frame detections: the plain data passed from the network's decode to the trackers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Detections:
    """Detections of one frame.

    Attributes:
        boxes: (N, 4) float32 ``x1, y1, x2, y2`` in image pixels.
        scores: (N,) float32 confidences in [0, 1].
        classes: (N,) int64 class indices (the model's, 0..C-1).
        embeddings: (N, D) float32 L2-normalised ReID embeddings, or None.
    """

    boxes: np.ndarray
    scores: np.ndarray
    classes: np.ndarray
    embeddings: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.boxes.shape[0])

    @classmethod
    def empty(cls, dim: int | None = None) -> Detections:
        emb = None if dim is None else np.zeros((0, dim), np.float32)
        return cls(
            np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64), emb
        )

    @classmethod
    def from_array(cls, array, embeddings=None) -> Detections:
        """From an (N, 6) array ``x1, y1, x2, y2, score, class`` (or (N, 5) without class).

        A class that is NaN, infinite or beyond int64 cannot be an integer class: that row
        gets class -1 and a NaN score, so the trackers drop it (with an
        ``InvalidDetectionsWarning``) like any row with a non-finite value.
        """
        a = np.asarray(array, dtype=np.float64)
        if a.ndim != 2 or not a.size:
            a = a.reshape(-1, a.shape[-1] if a.size else 6)
        score = a[:, 4]
        classes = np.zeros(len(a), np.int64)
        if a.shape[1] > 5:
            bad = ~(np.abs(a[:, 5]) < 2.0**63)  # NaN compares False
            if bad.any():
                score = np.where(bad, np.nan, score)
                classes = np.where(bad, -1, a[:, 5]).astype(np.int64)
            else:
                classes = a[:, 5].astype(np.int64)
        emb = None
        if embeddings is not None:
            emb = np.asarray(embeddings, np.float32)
            emb = emb.reshape(len(a), -1 if len(a) else (emb.shape[-1] if emb.ndim > 1 else 0))
        with np.errstate(over="ignore"):  # beyond float32: inf, which the trackers drop
            return cls(a[:, :4].astype(np.float32), score.astype(np.float32), classes, emb)

    def as_array(self) -> np.ndarray:
        """(N, 6) float32 ``x1, y1, x2, y2, score, class``."""
        return np.concatenate(
            [self.boxes, self.scores[:, None], self.classes[:, None].astype(np.float32)], axis=1
        ).astype(np.float32)

    def take(self, index) -> Detections:
        emb = None if self.embeddings is None else self.embeddings[index]
        return Detections(self.boxes[index], self.scores[index], self.classes[index], emb)
