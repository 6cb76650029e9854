"""Identity measures (IDF1, IDP, IDR; Ristani et al. 2016) by one global GT-to-track assignment.

IDTP is the largest total number of frames in which an assigned (GT id, hypothesis id) pair
overlaps with IoU >= 0.5, over all one-to-one assignments of GT ids to hypothesis ids; it is
unique whatever the solver's tie-breaks (docs/evaluation.md). Minimising IDFP + IDFN, as the
devkit's IDmeasures does, is the same problem since IDFN = GT - IDTP and IDFP = PRED - IDTP.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stcmot.eval.clear import IOU_THRESHOLD, matching_pairs

__all__ = ["IdentityCounts", "identity"]


@dataclass(frozen=True)
class IdentityCounts:
    """IDTP, IDFP and IDFN of one unit; IDF1 = 2 IDTP / (2 IDTP + IDFP + IDFN)."""

    idtp: int
    idfp: int
    idfn: int


def identity(
    gt_frame: np.ndarray,
    gt_id: np.ndarray,
    gt_box: np.ndarray,
    hyp_frame: np.ndarray,
    hyp_id: np.ndarray,
    hyp_box: np.ndarray,
    *,
    threshold: float = IOU_THRESHOLD,
    num_pred: int | None = None,
    pairs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> IdentityCounts:
    """Identity counts of one unit.

    Args:
        gt_frame, gt_id, gt_box: (N,), (N,), (N, 4) GT boxes sorted by frame.
        hyp_frame, hyp_id, hyp_box: (M,), (M,), (M, 4) hypotheses sorted by frame.
        threshold: the IoU a frame of a pair needs to count (``1 - IoU <= 1 - threshold``).
        num_pred: the number of predictions IDFP is counted against; ``M`` when None (the
            toolkits count every row, duplicates included; see protocols ``keep-last``).
        pairs: :func:`~stcmot.eval.clear.matching_pairs` of these inputs, if computed.

    Returns:
        The counts.
    """
    from scipy.sparse import coo_matrix  # lazy: keeps `import stcmot` light

    n_gt = len(gt_frame)
    n_pred = len(hyp_frame) if num_pred is None else int(num_pred)
    if pairs is None:
        pairs = matching_pairs(gt_frame, gt_box, hyp_frame, hyp_box, min_iou=threshold)
    pg, ph, _ = pairs
    idtp = 0
    if len(pg):
        ug, g = np.unique(gt_id[pg], return_inverse=True)
        uh, h = np.unique(hyp_id[ph], return_inverse=True)
        # (G, T) overlap frame counts; duplicate (g, h) entries are summed by the conversion.
        weight = coo_matrix((np.ones(len(g)), (g, h)), shape=(len(ug), len(uh))).tocsr()
        weight.sum_duplicates()
        idtp = _max_weight_matching(weight)
    return IdentityCounts(idtp=idtp, idfp=n_pred - idtp, idfn=n_gt - idtp)


def _max_weight_matching(weight) -> int:
    """Total weight of a maximum-weight bipartite matching of a sparse (G, T) count matrix.

    Solved per connected component (most are one GT id and one track id), so the dense
    assignment problems stay small on long sequences with thousands of ids.
    """
    from scipy.optimize import linear_sum_assignment
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n_g, n_t = weight.shape
    coo = weight.tocoo()
    rows, cols, vals = coo.row, coo.col, coo.data
    graph = coo_matrix(
        (np.ones(len(rows)), (rows, cols + n_g)), shape=(n_g + n_t, n_g + n_t)
    )  # GT nodes 0..G-1, track nodes G..G+T-1
    _, label = connected_components(graph, directed=False)
    comp = label[rows]  # (E,) component of each edge
    edges_per_comp = np.bincount(comp)
    single = edges_per_comp[comp] == 1
    total = int(vals[single].sum())  # a lone edge is its own best matching
    multi = np.flatnonzero(~single)
    if len(multi):
        order = multi[np.argsort(comp[multi], kind="stable")]
        splits = np.flatnonzero(np.diff(comp[order])) + 1
        for part in np.split(order, splits):
            ug, gi = np.unique(rows[part], return_inverse=True)
            uh, hi = np.unique(cols[part], return_inverse=True)
            dense = np.zeros((len(ug), len(uh)))
            dense[gi, hi] = vals[part]
            r, c = linear_sum_assignment(dense, maximize=True)
            total += int(round(dense[r, c].sum()))
    return total
