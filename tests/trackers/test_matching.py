"""IoU, cosine distance and the cost-limited assignment."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from stcmot.trackers import matching
from stcmot.trackers.matching import (
    candidate_pairs,
    cosine_distance,
    iou_matrix,
    linear_assignment,
)


def test_iou_values_and_plus_one_convention():
    a = np.array([[0.0, 0, 10, 10]])
    b = np.array([[5.0, 0, 15, 10], [20, 20, 30, 30], [0, 0, 10, 10]])
    np.testing.assert_allclose(iou_matrix(a, b), [[50 / 150, 0, 1]])
    # cython_bbox: widths x2 - x1 + 1 -> 11 x 11 boxes, intersection 6 x 11
    np.testing.assert_allclose(iou_matrix(a, b, plus_one=True), [[66 / (242 - 66), 0, 1]])
    assert iou_matrix(np.zeros((0, 4)), b).shape == (0, 3)


def test_cosine_distance_is_clipped_and_normalised():
    a = np.array([[2.0, 0], [0, 1]])
    b = np.array([[1.0, 0], [-1, 0], [1, 1]])
    np.testing.assert_allclose(
        cosine_distance(a, b), [[0, 2, 1 - 2**-0.5], [1, 1, 1 - 2**-0.5]], atol=1e-12
    )


def _brute(cost, thresh):
    """Minimum of sum(matched cost) + thresh/2 per unmatched row and column, by enumeration."""
    n, m = cost.shape
    best = (n + m) * thresh / 2, []
    for k in range(1, min(n, m) + 1):
        for rows in itertools.combinations(range(n), k):
            for cols in itertools.permutations(range(m), k):
                pairs = list(zip(rows, cols, strict=True))
                if any(cost[r, c] >= thresh for r, c in pairs):
                    continue
                total = sum(cost[r, c] for r, c in pairs) + (n + m - 2 * k) * thresh / 2
                if total < best[0] - 1e-12:
                    best = total, pairs
    return sorted(best[1])


@pytest.mark.parametrize("dense_limit", [0, 1 << 16])  # component split / one dense problem
@pytest.mark.parametrize("seed", range(12))
def test_assignment_is_the_cost_limited_optimum(seed, dense_limit, monkeypatch):
    monkeypatch.setattr(matching, "DENSE_LIMIT", dense_limit)
    rng = np.random.default_rng(seed)
    n, m = rng.integers(1, 5, 2)
    cost = rng.uniform(0, 1, (n, m))
    cost[rng.random((n, m)) < 0.3] = np.inf  # gated pairs
    m_, um_r, um_c = linear_assignment(cost, 0.6)
    assert sorted(map(tuple, m_.tolist())) == _brute(cost, 0.6)
    assert sorted([*m_[:, 0], *um_r]) == list(range(n))
    assert sorted([*m_[:, 1], *um_c]) == list(range(m))


def test_cost_limit_differs_from_hungarian_then_filter():
    # A plain Hungarian takes (0,1) + (1,0) = 1.1 over (0,0) + (1,1) = 5.1, then drops (0,1) >
    # 0.5 and keeps (1,0). lapjv with cost_limit 0.5 keeps (0,0): 0.1 + 0.5 for the unmatched
    # row and column = 0.6 < 0.2 + 0.5.
    cost = np.array([[0.1, 0.9], [0.2, 5.0]])
    m, um_r, um_c = linear_assignment(cost, 0.5)
    assert m.tolist() == [[0, 0]] and um_r.tolist() == [1] and um_c.tolist() == [1]


def test_blocks_bound_memory(monkeypatch):
    monkeypatch.setattr(matching, "BLOCK", 10)
    calls = []

    def block(r0, r1):
        calls.append(r1 - r0)
        return np.full((r1 - r0, 7), 0.1)

    r, c, v = candidate_pairs(9, 7, block, 0.5)
    assert max(calls) == 1 and len(r) == 63  # 10 // 7 = 1 row per block


def _candidate_assignment(cost, thresh, cap=None):
    r, c, v = candidate_pairs(*cost.shape, lambda r0, r1: cost[r0:r1], thresh, cap)
    return matching.sparse_assignment(r, c, v, cost.shape, fill=thresh)


@pytest.mark.parametrize("seed", range(40))
def test_dense_assignment_equals_the_candidate_path(seed):
    """Same matches as candidate_pairs + sparse_assignment: ties, gated pairs, one-to-one
    candidates, crowded rows (the per-row cap) and large problems included."""
    rng = np.random.default_rng(seed)
    n, m = rng.integers(0, 12, 2)
    kind = seed % 4
    if kind == 0:  # exact ties: duplicated columns and rows
        cost = rng.choice([0.1, 0.3, 0.5, 0.9], (n, m))
    elif kind == 1:  # mostly one-to-one
        cost = np.full((n, m), 0.95)
        k = min(n, m)
        cost[rng.permutation(n)[:k], rng.permutation(m)[:k]] = rng.uniform(0, 0.5, k)
    else:
        cost = rng.uniform(0, 1, (n, m))
    cost[rng.random((n, m)) < 0.2] = np.inf
    cap = 2 if kind == 3 else None
    got = matching.dense_assignment(cost, 0.6, cap)
    want = _candidate_assignment(cost, 0.6, cap)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g.reshape(-1), w.reshape(-1))
        assert g.dtype == np.int64 or g.size == 0


def test_dense_assignment_of_a_large_problem_uses_the_components(monkeypatch):
    monkeypatch.setattr(matching, "DENSE_LIMIT", 4)
    cost = np.array([[0.1, 0.2, 0.9], [0.2, 0.1, 0.9], [0.9, 0.9, 0.3]])
    m, um_r, um_c = matching.dense_assignment(cost, 0.5)
    assert m.tolist() == [[0, 0], [1, 1], [2, 2]] and not len(um_r) and not len(um_c)


@pytest.mark.parametrize("plus_one", [False, True])
@pytest.mark.parametrize("seed", range(6))
def test_iou_pairs_are_the_overlapping_entries_of_iou_matrix(seed, plus_one):
    rng = np.random.default_rng(seed)
    n, m = rng.integers(0, 60, 2)
    scale = [1.0, 1e3, 1e6][seed % 3]
    xy = rng.uniform(0, 10, (n + m, 2)) * scale
    wh = rng.uniform(-0.5, 3, (n + m, 2)) * scale  # some inverted boxes (predicted states)
    boxes = np.concatenate([xy, xy + wh], axis=1)
    a, b = boxes[:n], boxes[n:]
    full = iou_matrix(a, b, plus_one=plus_one)
    r, c, v = matching.iou_pairs(a, b, plus_one=plus_one)
    want_r, want_c = np.nonzero(full > 0)
    np.testing.assert_array_equal(r, want_r)
    np.testing.assert_array_equal(c, want_c)
    np.testing.assert_array_equal(v, full[want_r, want_c])  # the same bits
    assert r.dtype == c.dtype == np.int64


def test_iou_pairs_gives_up_on_too_many_pairs_or_non_finite_boxes():
    column = np.array([[0.0, float(y), 10, y + 5] for y in range(40)])  # one x range
    assert matching.iou_pairs(column, column, max_pairs=100) is None
    assert len(matching.iou_pairs(column, column)[0]) == np.count_nonzero(
        iou_matrix(column, column)
    )
    assert matching.iou_pairs(np.array([[0, 0, np.inf, 1.0]]), column) is None


def test_sparse_assignment_takes_lone_pairs_directly():
    rows, cols = np.array([2, 0, 1]), np.array([0, 3, 1])
    m, um_r, um_c = matching.sparse_assignment(rows, cols, np.array([0.1, 0.2, 0.3]), (4, 4), 0.5)
    assert m.tolist() == [[0, 3], [1, 1], [2, 0]]
    assert um_r.tolist() == [3] and um_c.tolist() == [2]


# ---- the entry points: assign and PairwiseIoU, the same result on every path ------------------
def _boxes(rng, n, spread=200.0):
    xy = rng.uniform(0, spread, (n, 2))
    return np.hstack([xy, xy + rng.uniform(10, 40, (n, 2))])


def _paths(monkeypatch, path):
    """Force one path: one dense matrix, the overlapping pairs, or costs in row blocks."""
    if path == "dense":
        monkeypatch.setattr(matching, "DENSE_PAIRS", 1 << 30)
    else:
        monkeypatch.setattr(matching, "DENSE_PAIRS", 0)
    if path == "blocks":  # iou_pairs refuses (too many pairs): the costs come in blocks
        monkeypatch.setattr(matching, "BLOCK", 8)


@pytest.mark.parametrize("seed", range(6))
def test_assign_a_matrix_or_a_cost_function_on_either_path(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    cost = rng.uniform(0, 1, (30, 25))
    cost[rng.random(cost.shape) < 0.3] = np.inf
    want = linear_assignment(cost, 0.4)
    for limit in (0, 1 << 30):
        monkeypatch.setattr(matching, "DENSE_PAIRS", limit)
        for got in (
            matching.assign(cost, 0.4),
            matching.assign(lambda r0, r1: cost[r0:r1], 0.4, cost.shape),
        ):
            assert isinstance(got, matching.Assignment)
            for g, w in zip(got, want, strict=True):
                np.testing.assert_array_equal(g, w)
    assert matching.assign(np.zeros((0, 3)), 0.5).unmatched_cols.tolist() == [0, 1, 2]
    with pytest.raises(TypeError, match="shape"):
        matching.assign(lambda r0, r1: cost[r0:r1], 0.4)


@pytest.mark.parametrize("plus_one", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_pairwise_iou_gives_the_same_on_every_path(seed, plus_one, monkeypatch):
    rng = np.random.default_rng(seed)
    a, b = _boxes(rng, 40), _boxes(rng, 50)
    rows = np.sort(rng.choice(40, 25, replace=False))
    cols = np.sort(rng.choice(50, 30, replace=False))
    scores = rng.uniform(0.1, 1, 30)
    iou = iou_matrix(a, b, plus_one=plus_one)
    results = {}
    for path in ("dense", "pairs", "blocks"):
        with monkeypatch.context() as m:
            _paths(m, path)
            p = matching.PairwiseIoU(a, b, plus_one=plus_one)
            assert (p.matrix is not None, p.pairs is not None) == {
                "dense": (True, False),
                "pairs": (False, True),
                "blocks": (False, False),
            }[path]
            results[path] = (
                p.assign(0.7, rows=rows, cols=cols),
                p.assign(0.8, rows=rows, cols=cols, scores=scores),
                p.candidates(0.5),
                p.overlaps(),
            )
    for path in ("pairs", "blocks"):
        for got, want in zip(results[path], results["dense"], strict=True):
            for g, w in zip(got, want, strict=True):
                np.testing.assert_array_equal(g, w)
    plain, fused, cand, over = results["dense"]
    sub = 1.0 - iou[rows[:, None], cols]
    for g, w in zip(plain, linear_assignment(sub, 0.7), strict=True):
        np.testing.assert_array_equal(g, w)
    for g, w in zip(
        fused, linear_assignment(1.0 - iou[rows[:, None], cols] * scores, 0.8), strict=True
    ):
        np.testing.assert_array_equal(g, w)
    r, c = np.nonzero(1.0 - iou < 0.5)
    np.testing.assert_array_equal(cand[0], r)
    np.testing.assert_array_equal(cand[2], 1.0 - iou[r, c])
    r, c = np.nonzero(iou > 0)
    np.testing.assert_array_equal(over[2], iou[r, c])
