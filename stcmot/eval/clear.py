"""CLEAR MOT metrics with the MOTChallenge devkit semantics used by the VisDrone and UAVDT toolkits.

The devkit behaviour (docs/evaluation.md), kept on purpose where other implementations
differ:

* a GT-hypothesis pair matched in frame t-1 is kept at t while IoU >= 0.5 (only t-1: not the
  most recent match of any earlier frame, as in motmetrics, case S2);
* the others are assigned by a min-cost LAP that maximises the number of matches first and
  then minimises the summed 1 - IoU (case S3);
* an ID switch needs the GT to be annotated in frame t-1 (case S1);
* MT/PT/ML use the devkit rule with its "results end early" quirk (case S6);
* a fragmentation is a tracked -> untracked transition between the first and last tracked
  frame; frames where the GT is not annotated count as untracked.

Also here: the frame-block pair search every metric uses (all same-frame pairs of two
frame-sorted box lists, vectorized in chunks).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

__all__ = ["ClearCounts", "clear_mot", "frame_pairs", "box_iou", "matching_pairs"]

IOU_THRESHOLD = 0.5  # VisDrone Task 4b and UAVDT: CLEAR_MOT_HUN(gt, res, 0.5)


@dataclass(frozen=True)
class ClearCounts:
    """CLEAR counts of one evaluation unit (a sequence, or a (sequence, class) pair).

    ``tp + fn`` is the number of GT boxes and ``tp + fp`` the number of hypotheses.
    ``sum_iou`` is the summed IoU of the matches (MOTP = sum_iou / tp).
    ``num_gt_tracks`` may exceed ``mt + pt + ml`` (the devkit's MT/PT/ML quirk).
    """

    tp: int
    fn: int
    fp: int
    idsw: int
    mt: int
    pt: int
    ml: int
    fm: int
    sum_iou: float
    num_gt_tracks: int


def frame_pairs(
    a_frame: np.ndarray, b_frame: np.ndarray, *, chunk: int = 2_000_000
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """All (a row, b row) pairs with the same frame, in chunks of about ``chunk`` pairs.

    Args:
        a_frame: (Na,) frame numbers, sorted.
        b_frame: (Nb,) frame numbers, sorted.
        chunk: the most pairs per chunk (a single row with more pairs is its own chunk).

    Yields:
        (ia, ib): (P,) int64 row indices; pairs are ordered by a row, then b row, so the pairs
        of one frame form a row-major (na, nb) block.
    """
    lo = np.searchsorted(b_frame, a_frame, side="left")  # (Na,)
    cnt = np.searchsorted(b_frame, a_frame, side="right") - lo  # (Na,) pairs per a row
    yield from _range_pairs(lo, cnt, chunk)


def _range_pairs(
    lo: np.ndarray, cnt: np.ndarray, chunk: int
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(a row, j) for j in lo[a] .. lo[a] + cnt[a] - 1, every a row in order, chunked."""
    ends = np.cumsum(cnt)  # (Na,)
    start_row = 0
    while start_row < len(lo):
        base = ends[start_row - 1] if start_row else 0
        stop_row = int(np.searchsorted(ends, base + chunk, side="right"))
        stop_row = max(stop_row, start_row + 1)
        rows = np.arange(start_row, stop_row)
        c = cnt[start_row:stop_row]
        total = int(c.sum())
        if total:
            ia = np.repeat(rows, c)  # (P,)
            offset = np.repeat(np.cumsum(c) - c, c)  # (P,) first pair of each a row
            ib = np.arange(total) - offset + np.repeat(lo[start_row:stop_row], c)
            yield ia, ib
        start_row = stop_row


def overlap_pairs(
    a_frame: np.ndarray,
    a_box: np.ndarray,
    b_frame: np.ndarray,
    b_box: np.ndarray,
    *,
    chunk: int = 2_000_000,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Same-frame (a row, b row) pairs whose x ranges can overlap: a superset of IoU > 0.

    A sweep on x instead of every pair of a frame: b rows are sorted by (frame, left), and a
    row takes the b rows of its frame with ``left`` in ``[a.left - w_max, a.right)``, where
    ``w_max`` is the widest b box of that frame (any b box overlapping a in x lies there).
    On UAV frames (tens of boxes spread over the width) that is a few candidates per box
    instead of all of them. Falls back to :func:`frame_pairs` for non-finite or huge
    coordinates, where the sort key would lose precision.

    Args:
        a_frame, b_frame: (Na,), (Nb,) frame numbers, sorted.
        a_box, b_box: (Na, 4), (Nb, 4) ``left, top, width, height``.

    Yields:
        (ia, ib): (P,) int64 row indices, grouped by a row (b rows not in order).
    """
    if len(a_frame) == 0 or len(b_frame) == 0:
        return
    a_box, b_box = np.asarray(a_box, np.float64), np.asarray(b_box, np.float64)
    bw = np.maximum(b_box[:, 2], 0.0)
    xs = np.concatenate([a_box[:, 0], a_box[:, 0] + a_box[:, 2], b_box[:, 0], b_box[:, 0] + bw])
    frames_max = float(max(abs(int(a_frame[-1])), abs(int(b_frame[-1])), abs(int(a_frame[0]))))
    wmax = float(bw.max())
    if not np.isfinite(xs).all():
        yield from frame_pairs(a_frame, b_frame, chunk=chunk)
        return
    xmin = float(xs.min()) - wmax - 1.0
    span = float(xs.max()) - xmin + 1.0
    if (frames_max + 1.0) * span > 2.0**40:  # keys keep ~12 bits below one pixel
        yield from frame_pairs(a_frame, b_frame, chunk=chunk)
        return
    # widest b box of each b frame, looked up for each a row's frame
    starts = np.flatnonzero(np.r_[True, b_frame[1:] != b_frame[:-1]])
    uniq = b_frame[starts]
    frame_wmax = np.maximum.reduceat(bw, starts)
    at = np.clip(np.searchsorted(uniq, a_frame), 0, len(uniq) - 1)
    a_wmax = np.where(uniq[at] == a_frame, frame_wmax[at], 0.0)
    key = b_frame.astype(np.float64) * span + (b_box[:, 0] - xmin)
    order = np.argsort(key, kind="stable")
    key = key[order]
    base = a_frame.astype(np.float64) * span
    lo = np.searchsorted(key, base + (a_box[:, 0] - xmin) - a_wmax, side="left")
    hi = np.searchsorted(key, base + (a_box[:, 0] + a_box[:, 2] - xmin), side="left")
    for ia, j in _range_pairs(lo, np.maximum(hi - lo, 0), chunk):
        yield ia, order[j]


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Element-wise IoU of (P, 4) ``left, top, width, height`` boxes; x2 = x + w, no +1.

    Zero-area boxes have IoU 0 with everything.
    """
    ax2, ay2 = a[:, 0] + a[:, 2], a[:, 1] + a[:, 3]
    bx2, by2 = b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
    iw = np.clip(np.minimum(ax2, bx2) - np.maximum(a[:, 0], b[:, 0]), 0, None)
    ih = np.clip(np.minimum(ay2, by2) - np.maximum(a[:, 1], b[:, 1]), 0, None)
    inter = iw * ih
    union = a[:, 2] * a[:, 3] + b[:, 2] * b[:, 3] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
    return iou


def matching_pairs(
    gt_frame: np.ndarray,
    gt_box: np.ndarray,
    hyp_frame: np.ndarray,
    hyp_box: np.ndarray,
    *,
    min_iou: float = IOU_THRESHOLD,
    inclusive: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Same-frame (GT row, hypothesis row) pairs whose IoU passes a threshold.

    With ``inclusive`` the test is the devkit's ``1 - IoU <= 1 - min_iou`` (IoU 0.5 counts);
    otherwise ``IoU > min_iou`` (used with 0 to get every overlapping pair).

    Returns:
        (gi, hi, iou): (P,) GT rows, hypothesis rows and IoU, ordered by GT row then
        hypothesis row (inputs sorted by frame).
    """
    if min_iou > 0 or (min_iou == 0 and not inclusive):  # a pair must overlap: sweep on x
        candidates = overlap_pairs(gt_frame, gt_box, hyp_frame, hyp_box)
    else:  # every same-frame pair passes
        candidates = frame_pairs(gt_frame, hyp_frame)
    out_g, out_h, out_iou = [], [], []
    for ia, ib in candidates:
        iou = box_iou(gt_box[ia], hyp_box[ib])  # (P,)
        ok = (1.0 - iou) <= (1.0 - min_iou) if inclusive else iou > min_iou
        out_g.append(ia[ok])
        out_h.append(ib[ok])
        out_iou.append(iou[ok])
    if not out_g:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    gi, hi, iou = np.concatenate(out_g), np.concatenate(out_h), np.concatenate(out_iou)
    order = np.lexsort((hi, gi))  # by GT row, then hypothesis row
    return gi[order], hi[order], iou[order]


def _renumber(ids: np.ndarray) -> tuple[np.ndarray, int]:
    """Ids to 0..K-1 (the devkit's ``unique``), and K."""
    uniq, inverse = np.unique(ids, return_inverse=True)
    return inverse.reshape(-1).astype(np.int64), len(uniq)


def clear_mot(
    gt_frame: np.ndarray,
    gt_id: np.ndarray,
    gt_box: np.ndarray,
    hyp_frame: np.ndarray,
    hyp_id: np.ndarray,
    hyp_box: np.ndarray,
    *,
    threshold: float = IOU_THRESHOLD,
    pairs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> ClearCounts:
    """CLEAR MOT counts of one unit with the devkit semantics (module docstring).

    Args:
        gt_frame: (N,) int frames of the GT boxes, sorted (then by id).
        gt_id: (N,) GT track ids, unique per frame.
        gt_box: (N, 4) ``left, top, width, height`` pixels.
        hyp_frame: (M,) frames of the hypotheses, sorted (then by id).
        hyp_id: (M,) hypothesis track ids, unique per frame.
        hyp_box: (M, 4) boxes.
        threshold: the IoU a match needs (``1 - IoU <= 1 - threshold``).
        pairs: the output of :func:`matching_pairs` for these inputs, if already computed.

    Returns:
        The counts.
    """
    from scipy.optimize import linear_sum_assignment  # lazy: keeps `import stcmot` light

    n_gt, n_hyp = len(gt_frame), len(hyp_frame)
    gid, num_ids = _renumber(gt_id)
    hid, _ = _renumber(hyp_id)
    if pairs is None:
        pairs = matching_pairs(gt_frame, gt_box, hyp_frame, hyp_box, min_iou=threshold)
    pg, ph, piou = pairs
    pair_g = gid[pg]  # (P,) renumbered ids of each candidate pair
    pair_h = hid[ph]

    matched_hyp_row = np.full(n_gt, -1, np.int64)  # (N,) the hypothesis row matched to each GT
    matched_iou = np.zeros(n_gt)
    last_h = np.full(num_ids, -1, np.int64)  # partner of each GT id in its latest match
    last_f = np.full(num_ids, -(2**62), np.int64)  # frame of that match
    used_g = np.zeros(num_ids, bool)  # scratch marks, reset after each frame
    used_h = np.zeros(max(int(hid.max(initial=-1)) + 1, 1), bool)

    # The candidate pairs of one frame are contiguous (ordered by GT row, GT sorted by frame).
    pair_frame = gt_frame[pg]
    bounds = np.flatnonzero(np.diff(pair_frame)) + 1
    starts = np.concatenate([[0], bounds]) if len(pg) else np.zeros(0, np.int64)
    stops = np.concatenate([bounds, [len(pg)]]) if len(pg) else np.zeros(0, np.int64)
    for s, e in zip(starts.tolist(), stops.tolist(), strict=True):
        t = int(pair_frame[s])
        g, h = pair_g[s:e], pair_h[s:e]
        # Devkit step 1: keep the pairs matched in frame t-1 that are still valid.
        cont = (last_h[g] == h) & (last_f[g] == t - 1)  # (p,)
        keep = np.flatnonzero(cont)
        rest = ~cont
        if len(keep):
            used_g[g[keep]] = True
            used_h[h[keep]] = True
            rest &= ~used_g[g] & ~used_h[h]
            used_g[g[keep]] = False
            used_h[h[keep]] = False
        rest_idx = np.flatnonzero(rest)
        if len(rest_idx):
            ug, gi = np.unique(g[rest_idx], return_inverse=True)
            uh, hi = np.unique(h[rest_idx], return_inverse=True)
            if len(ug) == len(rest_idx) and len(uh) == len(rest_idx):
                chosen = rest_idx  # a perfect matching already: nothing competes
            else:
                # Step 2: max-cardinality, then min summed (1 - IoU). Any valid pair costs at
                # most 1, so a big-M above the largest possible valid total makes one more
                # match always cheaper than a smaller assignment.
                big = float(min(len(ug), len(uh)) + 1)
                cost = np.full((len(ug), len(uh)), big)
                cost[gi, hi] = 1.0 - piou[s + rest_idx]
                rows, cols = linear_sum_assignment(cost)
                ok = cost[rows, cols] < big
                lookup = np.full((len(ug), len(uh)), -1, np.int64)
                lookup[gi, hi] = rest_idx
                chosen = lookup[rows[ok], cols[ok]]
            keep = np.concatenate([keep, chosen])
        sel = s + keep
        matched_hyp_row[pg[sel]] = ph[sel]
        matched_iou[pg[sel]] = piou[sel]
        last_h[pair_g[sel]] = pair_h[sel]
        last_f[pair_g[sel]] = t

    matched = matched_hyp_row >= 0  # (N,)
    tp = int(matched.sum())

    # ID switches and fragmentations from the matched rows of each GT id, in frame order.
    rows = np.flatnonzero(matched)
    rows = rows[np.lexsort((gt_frame[rows], gid[rows]))]
    same = gid[rows][1:] == gid[rows][:-1]  # consecutive matches of one GT id
    partner = hid[matched_hyp_row[rows]]
    # "GT annotated at t-1": is (id, frame - 1) one of the GT rows?
    key = gid.astype(np.int64) * (int(gt_frame.max(initial=0)) + 2) + gt_frame
    prev_present = np.isin(key[rows] - 1, key)  # (TP,)
    idsw = int((same & (partner[1:] != partner[:-1]) & prev_present[1:]).sum())
    fm = int((same & (gt_frame[rows][1:] - gt_frame[rows][:-1] > 1)).sum())

    # MT / PT / ML, devkit rule: F = last hypothesis frame, L_i = number of GT i frames.
    length = np.bincount(gid, minlength=num_ids)  # (G,)
    hits = np.bincount(gid[matched], minlength=num_ids)  # (G,)
    last_hyp_frame = int(hyp_frame.max(initial=0))
    ml_mask = 5 * hits < length  # ratio < 0.2, exact in integers
    pt_mask = ~ml_mask & (last_hyp_frame >= length) & (5 * hits <= 4 * length)
    mt_mask = ~ml_mask & ~pt_mask & (5 * hits >= 4 * length)
    return ClearCounts(
        tp=tp,
        fn=n_gt - tp,
        fp=n_hyp - tp,
        idsw=idsw,
        mt=int(mt_mask.sum()),
        pt=int(pt_mask.sum()),
        ml=int(ml_mask.sum()),
        fm=fm,
        sum_iou=float(matched_iou[matched].sum()),
        num_gt_tracks=num_ids,
    )
