"""Frame-pair samplers: gaps respect each sampler's rule, at sequence starts too."""

from __future__ import annotations

import numpy as np
import pytest

from stcmot import SAMPLERS, StcmotError


def _gaps(spec, frames, seed=0):
    s = SAMPLERS.build(spec)
    t = np.asarray(frames)
    p = s.previous(t, int(t.max()), np.random.default_rng(seed))
    return t - p


def test_adjacent_is_uniform_within_max_gap():
    t = np.full(30_000, 50)
    g = _gaps({"name": "adjacent", "max_gap": 3}, t)
    counts = np.bincount(g, minlength=4)
    assert counts[0] == 0 and counts[4:].sum() == 0
    assert np.allclose(counts[1:] / len(t), 1 / 3, atol=0.015)


def test_adjacent_at_sequence_start():
    assert _gaps("adjacent", [1, 1, 1]).tolist() == [0, 0, 0]  # frame 1 pairs with itself
    assert set(_gaps("adjacent", np.full(2000, 2)).tolist()) == {1}
    assert set(_gaps("adjacent", np.full(2000, 3)).tolist()) == {1, 2}


def test_official_clamps_to_first_frame():
    g = _gaps("official", np.full(20_000, 3))
    # t - U{1..5} clamped to 1: gap 1 with p 1/5, gap 2 (clamped) with p 4/5
    assert set(g.tolist()) == {1, 2}
    assert np.mean(g == 2) == pytest.approx(0.8, abs=0.02)
    assert _gaps("official", np.full(5000, 100)).max() == 5


def test_fixed_is_deterministic():
    assert _gaps({"name": "fixed", "gap": 2}, [1, 2, 3, 10]).tolist() == [0, 1, 2, 2]
    assert _gaps({"name": "fixed", "gap": 0}, [4]).tolist() == [0]


def test_bad_parameters():
    with pytest.raises(StcmotError):
        SAMPLERS.build({"name": "adjacent", "max_gap": 0})
    with pytest.raises(StcmotError):
        SAMPLERS.build({"name": "adjacent", "max_gap": 2, "min_gap": 3})
