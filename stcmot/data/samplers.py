"""Frame-pair samplers: for a current frame t, which earlier frame is the reference t - gap.

A sampler is registered in ``SAMPLERS`` and implements ``previous(frames, num_frames, rng)``
vectorized over an array of current frames. The reference frame is drawn inside the data set's
``__getitem__``, so any index sampler (shuffle, Lightning's distributed sampler) works unchanged.
"""

from __future__ import annotations

import numpy as np

from stcmot.data.registries import SAMPLERS
from stcmot.errors import StcmotError


class PairSampler:
    """Base contract: ``previous(frames (N,) int, num_frames, rng) -> (N,) int`` 1-based frames.

    Every returned frame p satisfies ``1 <= p <= t``: a pair never looks into the future, and at
    the first frame of a sequence the frame is paired with itself (the official behaviour, also
    what the streaming tracker does on its first frame).
    """

    max_gap: int = 0

    def previous(self, frames, num_frames: int, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in vars(self).items())
        return f"{type(self).__name__}({args})"


def _check_gap(name: str, value: int, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise StcmotError(f"expected an integer >= {low}, got {value!r}", field=name)
    return int(value)


@SAMPLERS.register("adjacent")
class AdjacentSampler(PairSampler):
    """Paper: the reference frame is t - g, g uniform in {min_gap..max_gap} (max_gap 3).

    Near the start of a sequence g is drawn uniformly among the gaps that stay inside it
    (so frame 2 always pairs with frame 1); frame 1 pairs with itself.
    """

    def __init__(self, max_gap: int = 3, min_gap: int = 1) -> None:
        self.max_gap = _check_gap("max_gap", max_gap)
        self.min_gap = _check_gap("min_gap", min_gap)
        if self.min_gap > self.max_gap:
            raise StcmotError(
                f"min_gap {min_gap} is larger than max_gap {max_gap}", field="min_gap"
            )

    def previous(self, frames, num_frames: int, rng: np.random.Generator) -> np.ndarray:
        t = np.asarray(frames, dtype=np.int64)  # (N,)
        hi = np.minimum(self.max_gap, t - 1)  # largest gap that stays in the sequence
        lo = np.minimum(self.min_gap, hi)
        gap = lo + np.floor(rng.random(t.shape) * (hi - lo + 1)).astype(np.int64)
        return t - gap


@SAMPLERS.register("official")
class OfficialSampler(PairSampler):
    """The authors' code: t - U{1..max_gap} (max_gap 5), clamped to frame 1."""

    def __init__(self, max_gap: int = 5) -> None:
        self.max_gap = _check_gap("max_gap", max_gap)

    def previous(self, frames, num_frames: int, rng: np.random.Generator) -> np.ndarray:
        t = np.asarray(frames, dtype=np.int64)
        gap = rng.integers(1, self.max_gap + 1, size=t.shape)
        return np.maximum(t - gap, 1)


@SAMPLERS.register("fixed")
class FixedSampler(PairSampler):
    """Deterministic gap for evaluation: t - gap, clamped to frame 1 (gap 0 = the frame itself)."""

    def __init__(self, gap: int = 1) -> None:
        self.gap = self.max_gap = _check_gap("gap", gap, low=0)

    def previous(self, frames, num_frames: int, rng: np.random.Generator) -> np.ndarray:
        t = np.asarray(frames, dtype=np.int64)
        return np.maximum(t - self.gap, 1)
