"""Association: costs (IoU, cosine) and the cost-limited assignment, behind two entry points.

A tracker calls :func:`assign` (any cost: a matrix, or a function giving rows of it) or
:class:`PairwiseIoU` (the IoU of a frame's tracks and detections, computed once and shared by
every stage). Both hide the one speed switch of this module: a problem with up to
:data:`DENSE_PAIRS` pairs computes every cost at once; a larger one only the pairs that can
match. The two paths give the same assignment.

Costs are computed in row blocks of at most ``BLOCK`` entries and kept only where they can
match (cost below the threshold), so a frame with 10,000 tracks and 10,000 boxes never holds a
dense 10,000 x 10,000 matrix (:func:`iou_pairs` lists the overlapping pairs of such a frame
directly, when they are not too many). The assignment is then solved per connected component
of the candidate graph; that is exact, because a pair above the limit is never matched.
Small problems take :func:`dense_assignment`, with the same result.

Two bounds keep pathological frames (thousands of boxes all overlapping, e.g. detections
without NMS) linear in memory: a row keeps at most ``MAX_PER_ROW`` candidates (its cheapest;
exact whenever no row has more), and a component larger than ``DENSE_LIMIT`` entries is solved
with scipy's sparse LAPJVsp (``min_weight_full_bipartite_matching``) instead of a dense matrix.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components, min_weight_full_bipartite_matching

__all__ = [
    "Assignment",
    "assign",
    "PairwiseIoU",
    "iou_cost",
    "DENSE_PAIRS",
    "BLOCK",
    "DENSE_LIMIT",
    "MAX_PER_ROW",
    "iou_matrix",
    "iou_pairs",
    "cosine_distance",
    "candidate_pairs",
    "sparse_assignment",
    "dense_assignment",
    "linear_assignment",
]

BLOCK = 1 << 20  # cost entries per block (8 MiB of float64)
DENSE_LIMIT = 1 << 16  # larger candidate sub-problems: connected components, then sparse
MAX_PER_ROW = 64  # candidates kept per row (its cheapest): memory stays O(rows * MAX_PER_ROW)
# The dense/sparse switch of assign() and PairwiseIoU: problems (rows x cols pairs) up to this
# size compute every cost in one matrix; larger ones list only the pairs that can match.
DENSE_PAIRS = 1 << 15

CostBlock = Callable[[int, int], np.ndarray]  # (r0, r1) -> (r1 - r0, n_cols) costs of rows r0:r1


class Assignment(NamedTuple):
    """The result of an assignment; unpacks as ``matches, unmatched_rows, unmatched_cols``.

    Attributes:
        matches: (K, 2) int64 ``(row, col)`` pairs, sorted by row.
        unmatched_rows: (R - K,) int64 rows without a partner, ascending.
        unmatched_cols: (C - K,) int64 columns without a partner, ascending.
    """

    matches: np.ndarray
    unmatched_rows: np.ndarray
    unmatched_cols: np.ndarray


# an Assignment from a (matches, rows, cols) tuple in one C call (this runs a few times a frame)
_assignment = functools.partial(tuple.__new__, Assignment)


def _no_match(n_rows: int, n_cols: int) -> Assignment:
    return _assignment((np.zeros((0, 2), np.int64), np.arange(n_rows), np.arange(n_cols)))


def assign(
    cost: np.ndarray | CostBlock, thresh: float, shape: tuple[int, int] | None = None
) -> Assignment:
    """The minimum-cost assignment in which a pair with ``cost >= thresh`` never matches.

    Leaving a row and a column unmatched costs ``thresh`` in total, so a pair is taken only if
    it lowers the total: the optimum of the official trackers' ``lap.lapjv(cost,
    extend_cost=True, cost_limit=thresh)``. NaN and inf costs never match.

    Args:
        cost: the (R, C) cost matrix, or ``cost(r0, r1)`` giving the (r1 - r0, C) costs of rows
            r0:r1 (then ``shape`` is required). A function is called once for all rows when
            ``R * C <= DENSE_PAIRS``, else in row blocks of which only the candidates (cost
            below ``thresh``, at most :data:`MAX_PER_ROW` a row) are kept: a frame of 10,000
            tracks and boxes never holds the dense matrix.
        thresh: the cost limit.
        shape: ``(R, C)``, for a cost function.

    Returns:
        The :class:`Assignment`.
    """
    if callable(cost):
        if shape is None:
            raise TypeError("assign(cost_function, thresh, shape): shape is required")
        n_rows, n_cols = shape
        if not n_rows or not n_cols:
            return _no_match(n_rows, n_cols)
        if n_rows * n_cols <= DENSE_PAIRS:  # one block: no candidate triples
            return _assignment(dense_assignment(cost(0, n_rows), thresh))
        r, c, v = candidate_pairs(n_rows, n_cols, cost, thresh)
        return _assignment(sparse_assignment(r, c, v, (n_rows, n_cols), fill=thresh))
    cost = np.asarray(cost, dtype=np.float64)
    if not cost.size:
        return _no_match(*cost.shape)
    return _assignment(dense_assignment(cost, thresh))


def iou_cost(
    a: np.ndarray, b: np.ndarray, plus_one: bool = False, scores: np.ndarray | None = None
) -> CostBlock:
    """The cost function ``1 - IoU`` (``1 - IoU * score`` with the (M,) detection scores) of
    boxes a (N, 4) and b (M, 4), rows of a, for :func:`assign` and :func:`candidate_pairs`."""

    def block(r0: int, r1: int) -> np.ndarray:
        iou = iou_matrix(a[r0:r1], b, plus_one=plus_one)  # (r, M)
        return 1.0 - (iou if scores is None else iou * scores[None, :])

    return block


class PairwiseIoU:
    """The IoU of boxes a (T, 4) and b (N, 4) (tracks and detections of one frame), computed once.

    A small problem (``T * N <= DENSE_PAIRS``) holds the (T, N) matrix; a large one the
    overlapping pairs only (:func:`iou_pairs`), or nothing when even those are too many (then
    each call computes its costs in row blocks). Every method gives the same result on each
    path. Costs are ``1 - IoU``, or ``1 - IoU * score`` with per-column scores.

    Args:
        a: (T, 4) ``x1, y1, x2, y2`` boxes, the rows.
        b: (N, 4) boxes, the columns.
        plus_one: the ``cython_bbox`` +1 pixel convention (see :func:`iou_matrix`).
    """

    __slots__ = ("a", "b", "plus_one", "shape", "matrix", "pairs")  # built once or twice a frame

    def __init__(self, a: np.ndarray, b: np.ndarray, plus_one: bool = False) -> None:
        self.a, self.b = a, b  # iou_matrix / iou_pairs take them as float64
        self.plus_one = plus_one
        self.shape = n, m = len(a), len(b)
        self.matrix: np.ndarray | None = None  # (T, N), small problems
        self.pairs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # large ones
        if n * m <= DENSE_PAIRS:
            self.matrix = iou_matrix(a, b, plus_one=plus_one)
        else:  # None if too many: then costs in blocks
            self.pairs = iou_pairs(a, b, plus_one=plus_one)

    def assign(
        self,
        thresh: float,
        rows: np.ndarray | None = None,
        cols: np.ndarray | None = None,
        scores: np.ndarray | None = None,
    ) -> Assignment:
        """:func:`assign` of the rows ``rows`` to the columns ``cols`` (None: all; ascending
        indices), on the cost ``1 - IoU`` (``1 - IoU * score`` with ``scores`` (len(cols),)),
        limit ``thresh``.

        Returns:
            The :class:`Assignment`, in positions of ``rows`` and ``cols``.
        """
        if rows is None or cols is None:
            rows, cols = self._select(rows, cols)
        if not len(rows) or not len(cols):
            return _no_match(len(rows), len(cols))
        if self.matrix is not None:  # the IoU of every pair is already there
            iou = self.matrix[rows[:, None], cols]  # (R, C)
            return _assignment(
                dense_assignment(1.0 - (iou if scores is None else iou * scores), thresh)
            )
        found = self._sparse_candidates(rows, cols, thresh, scores)
        if found is not None:
            r, c, cost = found
            return _assignment(sparse_assignment(r, c, cost, (len(rows), len(cols)), fill=thresh))
        cost = iou_cost(self.a[rows], self.b[cols], self.plus_one, scores)
        return assign(cost, thresh, (len(rows), len(cols)))

    def candidates(
        self,
        thresh: float,
        rows: np.ndarray | None = None,
        cols: np.ndarray | None = None,
        scores: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pairs of ``rows`` and ``cols`` (None: all; ascending indices) with cost below
        ``thresh``, as :func:`candidate_pairs` lists them.

        Returns:
            ``(r, c, cost)``: (K,) int64 positions in ``rows`` and ``cols``, (K,) float64
            costs, row-major; at most :data:`MAX_PER_ROW` a row (its cheapest).
        """
        if self.matrix is not None:
            if rows is None and cols is None:
                iou, (n_rows, n_cols) = self.matrix, self.shape
            else:
                rows, cols = self._select(rows, cols)
                iou, n_rows, n_cols = self.matrix[rows[:, None], cols], len(rows), len(cols)
            cost = 1.0 - (iou if scores is None else iou * scores)  # (R, C)
            if n_cols <= MAX_PER_ROW:  # no row can be crowded: every candidate
                r, c = np.nonzero(cost < thresh)  # int64 (intp), row-major
                return r, c, cost[r, c]
            return candidate_pairs(n_rows, n_cols, lambda r0, r1: cost[r0:r1], thresh)
        rows, cols = self._select(rows, cols)
        n_rows, n_cols = len(rows), len(cols)
        found = self._sparse_candidates(rows, cols, thresh, scores)
        if found is not None:
            return found
        cost_fn = iou_cost(self.a[rows], self.b[cols], self.plus_one, scores)
        return candidate_pairs(n_rows, n_cols, cost_fn, thresh)

    def overlaps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every pair with IoU > 0 and its IoU, at most :data:`MAX_PER_ROW` a row (its largest).

        Returns:
            ``(r, c, iou)``: (K,) int64 rows and columns, (K,) float64 IoU, row-major.
        """
        n_rows, n_cols = self.shape
        pairs = self.pairs
        if pairs is not None and (
            not len(pairs[0]) or np.bincount(pairs[0]).max() <= MAX_PER_ROW
        ):  # the overlapping pairs directly (candidate_pairs' cap not reached)
            return pairs
        if self.matrix is not None:
            neg = -self.matrix

            def neg_iou(r0, r1):
                return neg[r0:r1]

        else:

            def neg_iou(r0, r1):
                return -iou_matrix(self.a[r0:r1], self.b, plus_one=self.plus_one)

        r, c, v = candidate_pairs(n_rows, n_cols, neg_iou, 0.0)  # -IoU < 0: IoU > 0
        return r, c, -v

    # -- helpers ------------------------------------------------------------------------------
    def _select(self, rows, cols) -> tuple[np.ndarray, np.ndarray]:
        """Row and column indices (integer arrays, as given; None: all)."""
        return (
            np.arange(self.shape[0]) if rows is None else rows,
            np.arange(self.shape[1]) if cols is None else cols,
        )

    def _sparse_candidates(self, rows, cols, thresh, scores):
        """The candidates from the overlapping pairs, or None when those are not there, a pair
        without overlap could match (``thresh > 1``), or a row has more than MAX_PER_ROW
        (candidate_pairs keeps its cheapest: the caller computes the costs in blocks)."""
        if self.pairs is None or thresh > 1.0:  # a pair without overlap costs 1
            return None
        r, c, iou = self.pairs
        row_at = np.full(len(self.a), -1)
        row_at[rows] = np.arange(len(rows))
        col_at = np.full(len(self.b), -1)
        col_at[cols] = np.arange(len(cols))
        lr, lc = row_at[r], col_at[c]  # rows and cols ascending: still row-major
        sel = (lr >= 0) & (lc >= 0)
        lr, lc, iou = lr[sel], lc[sel], iou[sel]
        cost = 1.0 - (iou if scores is None else iou * scores[lc])
        ok = cost < thresh
        lr, lc, cost = lr[ok], lc[ok], cost[ok]
        if len(lr) and np.bincount(lr).max() > MAX_PER_ROW:
            return None
        return lr.astype(np.int64), lc.astype(np.int64), cost


def iou_matrix(a: np.ndarray, b: np.ndarray, plus_one: bool = False) -> np.ndarray:
    """(N, M) IoU of boxes a (N, 4) and b (M, 4), both ``x1, y1, x2, y2``.

    Args:
        plus_one: count both border pixels (width = x2 - x1 + 1), as ``cython_bbox``, which the
            official ByteTrack and FairMOT/STCMOT trackers use; SORT does not.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    off = 1.0 if plus_one else 0.0
    # in place on the (N, M) temporaries: a few numpy calls per matrix, as it is built per frame
    iw = np.minimum(a[:, 2, None], b[:, 2])
    iw -= np.maximum(a[:, 0, None], b[:, 0])
    ih = np.minimum(a[:, 3, None], b[:, 3])
    ih -= np.maximum(a[:, 1, None], b[:, 1])
    if off:
        iw += off
        ih += off
    inter = np.maximum(iw, 0.0, out=iw)
    inter *= np.maximum(ih, 0.0, out=ih)  # (N, M)
    wh_a, wh_b = a[:, 2:] - a[:, :2] + off, b[:, 2:] - b[:, :2] + off
    union = np.add((wh_a[:, 0] * wh_a[:, 1])[:, None], wh_b[:, 0] * wh_b[:, 1])  # areas
    union -= inter
    out = np.zeros(inter.shape)
    np.divide(inter, union, out=out, where=inter > 0)
    return out


def iou_pairs(
    a: np.ndarray, b: np.ndarray, plus_one: bool = False, max_pairs: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The pairs of boxes a (N, 4) and b (M, 4) that overlap, without an (N, M) matrix.

    A sweep along x (b sorted by ``x1``) lists the pairs whose x ranges can overlap; their IoU
    is computed with :func:`iou_matrix`'s arithmetic, so every value is the one it gives.

    Returns:
        ``(rows, cols, iou)``: (K,) int64, int64, float64, every pair with IoU > 0, row-major
        (the order of :func:`candidate_pairs`); or None when the sweep would list more than
        ``max_pairs`` pairs (default ``BLOCK // 4``: temporaries of about a block's
        :func:`iou_matrix`; e.g. boxes all in one column) or a coordinate is not finite: use
        :func:`iou_matrix` in blocks then.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    n, m = len(a), len(b)
    if not n or not m:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return None
    off = 1.0 if plus_one else 0.0
    # widen the x window by a margin far above the rounding of the differences below, so that
    # no pair that iou_matrix finds overlapping is missed
    margin = 1.0 + 1e-6 * max(np.abs(a).max(), np.abs(b).max())
    order = np.argsort(b[:, 0], kind="stable")
    b_x1 = b[order, 0]
    widest = max(float((b[:, 2] - b[:, 0]).max()), 0.0)
    lo = np.searchsorted(b_x1, a[:, 0] - (off + margin + widest), "left")
    hi = np.searchsorted(b_x1, a[:, 2] + (off + margin), "right")
    counts = np.maximum(hi - lo, 0)
    k = int(counts.sum())
    if k > (BLOCK // 4 if max_pairs is None else max_pairs):
        return None
    rows = np.repeat(np.arange(n), counts)
    cols = order[np.arange(k) + np.repeat(lo - (np.cumsum(counts) - counts), counts)]
    pa, pb = a[rows], b[cols]
    iw = np.minimum(pa[:, 2], pb[:, 2])
    iw -= np.maximum(pa[:, 0], pb[:, 0])
    ih = np.minimum(pa[:, 3], pb[:, 3])
    ih -= np.maximum(pa[:, 1], pb[:, 1])
    if off:
        iw += off
        ih += off
    inter = np.maximum(iw, 0.0, out=iw)
    inter *= np.maximum(ih, 0.0, out=ih)
    hit = inter > 0
    rows, cols, inter = rows[hit], cols[hit], inter[hit]
    wh_a, wh_b = a[:, 2:] - a[:, :2] + off, b[:, 2:] - b[:, :2] + off
    union = np.add((wh_a[:, 0] * wh_a[:, 1])[rows], (wh_b[:, 0] * wh_b[:, 1])[cols])
    union -= inter
    iou = inter / union
    key = np.argsort(rows * m + cols, kind="stable")  # row-major
    return rows[key], cols[key], iou[key]


def cosine_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) ``max(0, 1 - cos)`` of embeddings a (N, D) and b (M, D) (official: cdist cosine)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    b = b / np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-12)
    return np.maximum(0.0, 1.0 - a @ b.T)


def candidate_pairs(
    n_rows: int,
    n_cols: int,
    cost_block: Callable[[int, int], np.ndarray],
    thresh: float,
    max_per_row: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (row, col, cost) triples with ``cost < thresh``, computed in row blocks.

    Args:
        cost_block: ``cost_block(r0, r1)`` returns the (r1 - r0, n_cols) costs of rows r0:r1;
            NaN and inf entries never match.
        max_per_row: a row with more candidates keeps only its ``max_per_row`` cheapest (ties
            at the cut broken arbitrarily); None: :data:`MAX_PER_ROW`.
    Returns:
        rows (K,), cols (K,) int64 and costs (K,) float64, row-major order.
    """
    cap = MAX_PER_ROW if max_per_row is None else int(max_per_row)
    rows, cols, costs = [], [], []
    if n_rows and n_cols:
        step = max(1, BLOCK // n_cols)
        for r0 in range(0, n_rows, step):
            block = cost_block(r0, min(n_rows, r0 + step))
            ok = block < thresh  # NaN compares False
            if n_cols > cap:
                crowded = np.flatnonzero(ok.sum(1) > cap)  # rows with too many candidates
                if len(crowded):
                    sub = np.where(ok[crowded], block[crowded], np.inf)  # (k, n_cols)
                    best = np.argpartition(sub, cap - 1, axis=1)[:, :cap]  # all finite
                    keep = np.zeros(sub.shape, bool)
                    np.put_along_axis(keep, best, True, axis=1)
                    ok[crowded] = keep
            r, c = np.nonzero(ok)
            rows.append(r + r0)
            cols.append(c)
            costs.append(block[r, c])
    if not rows:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return (
        np.concatenate(rows).astype(np.int64),
        np.concatenate(cols).astype(np.int64),
        np.concatenate(costs).astype(np.float64),
    )


def sparse_assignment(
    rows: np.ndarray,
    cols: np.ndarray,
    costs: np.ndarray,
    shape: tuple[int, int],
    fill: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-cost assignment over candidate pairs; every other pair costs ``fill``.

    ``fill`` must not be below any candidate cost. Equivalent to a dense assignment of the
    matrix (``fill`` everywhere, candidate costs where given) followed by dropping the pairs
    that got ``fill``; solved independently per connected component of the candidate graph.

    Returns:
        matches (K, 2) int64 ``(row, col)`` sorted by row; unmatched rows and unmatched cols
        (ascending).
    """
    n_rows, n_cols = shape
    if len(rows) == 0:
        return np.zeros((0, 2), np.int64), np.arange(n_rows), np.arange(n_cols)
    per_row, per_col = np.bincount(rows, minlength=n_rows), np.bincount(cols, minlength=n_cols)
    if per_row.max() == 1 and per_col.max() == 1:  # lone pairs only: all of them are taken
        order = np.argsort(rows)
        m = np.stack([rows[order], cols[order]], axis=1).astype(np.int64)
        return m, (per_row == 0).nonzero()[0], (per_col == 0).nonzero()[0]
    ur, ri = np.unique(rows, return_inverse=True)
    uc, ci = np.unique(cols, return_inverse=True)
    if len(ur) * len(uc) <= DENSE_LIMIT:  # small: one dense problem over the involved rows/cols
        sub = np.full((len(ur), len(uc)), fill, dtype=np.float64)
        sub[ri, ci] = costs
        a, b = linear_sum_assignment(sub)
        ok = sub[a, b] < fill
        m = np.stack([ur[a[ok]], uc[b[ok]]], axis=1).astype(np.int64)  # rows ascending
        return m, np.setdiff1d(np.arange(n_rows), m[:, 0]), np.setdiff1d(np.arange(n_cols), m[:, 1])
    graph = coo_matrix(
        (np.ones(len(rows)), (rows, cols + n_rows)), shape=(n_rows + n_cols,) * 2
    )  # bipartite: rows are nodes 0..R-1, cols R..R+C-1
    _, label = connected_components(graph, directed=False)
    comp = label[rows]  # (K,) component of each candidate
    n_edges = np.bincount(comp, minlength=label.max() + 1)
    single = n_edges[comp] == 1  # a lone candidate pair is always taken
    matched = [np.stack([rows[single], cols[single]], axis=1)]
    multi = ~single
    if multi.any():
        order = np.argsort(comp[multi], kind="stable")
        r_m, c_m, v_m, k_m = (
            rows[multi][order],
            cols[multi][order],
            costs[multi][order],
            comp[multi][order],
        )
        bounds = np.flatnonzero(np.diff(k_m)) + 1
        for r, c, v in zip(
            np.split(r_m, bounds), np.split(c_m, bounds), np.split(v_m, bounds), strict=True
        ):
            ur, ri = np.unique(r, return_inverse=True)
            uc, ci = np.unique(c, return_inverse=True)
            if len(ur) * len(uc) > DENSE_LIMIT:  # a large component: never a dense matrix
                a, b = _sparse_lsa(ri, ci, v, len(ur), len(uc), fill)
                matched.append(np.stack([ur[a], uc[b]], axis=1))
                continue
            sub = np.full((len(ur), len(uc)), fill, dtype=np.float64)  # (r, c) of one component
            sub[ri, ci] = v
            a, b = linear_sum_assignment(sub)
            ok = sub[a, b] < fill
            matched.append(np.stack([ur[a[ok]], uc[b[ok]]], axis=1))
    m = np.concatenate(matched).astype(np.int64)
    m = m[np.argsort(m[:, 0], kind="stable")]
    um_rows = np.setdiff1d(np.arange(n_rows), m[:, 0])
    um_cols = np.setdiff1d(np.arange(n_cols), m[:, 1])
    return m, um_rows, um_cols


def dense_assignment(
    cost: np.ndarray, thresh: float, max_per_row: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`sparse_assignment` of the candidates :func:`candidate_pairs` keeps from a dense
    (N, M) cost matrix (``cost < thresh``, at most ``max_per_row`` a row), with the same result.

    The per-frame path of small problems (N * M <= :data:`DENSE_LIMIT`, no crowded row): one
    assignment over the rows and columns that have a candidate, without building the candidate
    triples. Anything else goes through ``candidate_pairs`` and ``sparse_assignment``.

    Returns:
        matches (K, 2) int64 ``(row, col)`` sorted by row; unmatched rows and unmatched cols
        (ascending).
    """
    n_rows, n_cols = cost.shape
    ok = cost < thresh  # NaN compares False
    cap = MAX_PER_ROW if max_per_row is None else int(max_per_row)
    per_row = ok.sum(1)
    most = per_row.max(initial=0)
    if most == 0:
        return np.zeros((0, 2), np.int64), np.arange(n_rows), np.arange(n_cols)
    per_col = ok.sum(0)
    if most == 1 and per_col.max() == 1:
        # every candidate is alone in its row and column: the optimum takes them all (any
        # other assignment replaces one by the limit), so no solver is needed
        rows = per_row.nonzero()[0]
        m = np.empty((len(rows), 2), np.int64)
        m[:, 0] = rows
        m[:, 1] = ok[rows].argmax(1)  # the one candidate of each row
        return m, (per_row == 0).nonzero()[0], (per_col == 0).nonzero()[0]
    if n_rows * n_cols > DENSE_LIMIT or most > cap:
        r, c, v = candidate_pairs(n_rows, n_cols, lambda r0, r1: cost[r0:r1], thresh, cap)
        return sparse_assignment(r, c, v, (n_rows, n_cols), fill=thresh)
    ur, uc = per_row.nonzero()[0], per_col.nonzero()[0]
    sub = np.where(ok, cost, np.float64(thresh))[ur[:, None], uc]  # as sparse_assignment's
    a, b = linear_sum_assignment(sub)
    good = sub[a, b] < thresh
    m = np.stack([ur[a[good]], uc[b[good]]], axis=1)  # rows ascending
    free_rows, free_cols = np.ones(n_rows, bool), np.ones(n_cols, bool)
    free_rows[m[:, 0]] = False
    free_cols[m[:, 1]] = False
    return m, free_rows.nonzero()[0], free_cols.nonzero()[0]


def _sparse_lsa(
    rows: np.ndarray, cols: np.ndarray, costs: np.ndarray, n_rows: int, n_cols: int, fill: float
) -> tuple[np.ndarray, np.ndarray]:
    """The cost-limited optimum over sparse candidates, with memory linear in their number.

    lapjv's ``extend_cost`` as a sparse graph of R + C nodes a side: row i may also take its
    own dummy column (cost ``fill``), column j its own dummy row (cost 0), and the dummies of a
    candidate pair (i, j) pair up at cost 0. A perfect matching of it is a partial matching of
    the candidates costing ``sum(matched - fill)`` plus a constant: the dense problem's optimum.
    Costs and ``fill`` are first shifted by the same amount so that the smallest cost is 0 (the
    optimum is unchanged, and LAPJVsp is many times faster with the unmatched cost on the row
    side), then every weight by 1 (scipy drops zero weights). Returns matched (row, col).
    """
    k = len(rows)
    low = float(costs.min())
    r = np.concatenate([rows, np.arange(n_rows), n_rows + np.arange(n_cols), n_rows + cols])
    c = np.concatenate([cols, n_cols + np.arange(n_rows), np.arange(n_cols), n_cols + rows])
    w = np.concatenate([costs - low, np.full(n_rows, fill - low), np.zeros(n_cols), np.zeros(k)])
    graph = csr_matrix((w + 1.0, (r, c)), shape=(n_rows + n_cols, n_cols + n_rows))
    a, b = min_weight_full_bipartite_matching(graph)  # (R + C,) row nodes, their col nodes
    real = (a < n_rows) & (b < n_cols)
    return a[real].astype(np.int64), b[real].astype(np.int64)


def linear_assignment(cost: np.ndarray, thresh: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Assignment of a dense (N, M) cost matrix where pairs with ``cost >= thresh`` never match.

    Same optimum as the official trackers' ``lap.lapjv(cost, extend_cost=True,
    cost_limit=thresh)``: leaving a row and a column unmatched costs ``thresh`` in total, so a
    pair is taken only if it lowers the total. Returns matches (K, 2), unmatched rows, cols.
    """
    cost = np.asarray(cost, dtype=np.float64)
    r, c = np.nonzero(cost < thresh)
    return sparse_assignment(r, c, cost[r, c], cost.shape, fill=float(thresh))
