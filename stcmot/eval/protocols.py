"""Protocols: from a GT :class:`~stcmot.data.Sequence` and its results to the evaluation units.

Each protocol reproduces one official toolkit's preprocessing (evaluation.md) and returns one
:class:`Stream` per unit it scores:

* ``visdrone``: VisDrone2019-MOT Task 4b (``evaluateTrackB``), one unit per (sequence, class);
* ``uavdt``: UAV-benchmark-MOTD ``evaluateTracking``, one class-agnostic unit per sequence;
* ``mot``: MOTChallenge MOT16/17 (flag and class filter, distractor removal);
* ``motmetrics``: class-agnostic, no ignore handling, scored by motmetrics' accumulator
  (what FairMOT/ByteTrack-style in-repo evaluators compute; differs from the toolkits).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stcmot.data.sequence import Sequence
from stcmot.errors import StcmotError
from stcmot.eval.clear import IOU_THRESHOLD, frame_pairs, matching_pairs
from stcmot.eval.results import Results, check_no_duplicates

__all__ = [
    "PROTOCOLS",
    "DUPLICATES",
    "VISDRONE_CLASSES",
    "MOT_DISTRACTORS",
    "Stream",
    "visdrone_streams",
    "uavdt_streams",
    "mot_streams",
    "motmetrics_streams",
    "visdrone_ignore_keep",
    "uavdt_ignore_keep",
]

PROTOCOLS = ("visdrone", "uavdt", "mot", "motmetrics")
DUPLICATES = ("error", "keep-last")
# Task 4b's evalClassSet (docs/evaluation.md): category id -> name, in the toolkit's order of ids.
VISDRONE_CLASSES = {1: "pedestrian", 4: "car", 5: "van", 6: "truck", 9: "bus"}
VISDRONE_IGNORE = (0, 11)  # ignored regions and "others": masked, never scored
# MOT16/17 distractors: person_on_vehicle, static_person, distractor, reflection (MOT20 adds 6).
MOT_DISTRACTORS = (2, 7, 8, 12)
MOT_PEDESTRIAN = 1
_NO_IMAGE_SIDE = 1 << 40  # image size unknown: the mask is not clipped at the border


@dataclass(frozen=True)
class Stream:
    """One evaluation unit after preprocessing: GT and hypotheses sorted by (frame, id).

    Attributes:
        sequence: sequence name.
        category: class name (``car``; ``vehicle`` for UAVDT, ``pedestrian`` for MOT,
            ``all`` in the motmetrics mode).
        gt_frame, gt_id, gt_box: (N,) int64, (N,) int64, (N, 4) float64 xywh pixels.
        hyp_frame, hyp_id, hyp_box: (M,) int64, (M,) int64, (M, 4) float64 xywh pixels; unique
            (frame, id).
        id_hyp: the hypotheses the identity measure sees when they differ from ``hyp_*``
            (``duplicates='keep-last'``: the first row of each duplicate), else None.
        num_pred: predictions counted by IDF1 (every row, duplicates included).
    """

    sequence: str
    category: str
    gt_frame: np.ndarray
    gt_id: np.ndarray
    gt_box: np.ndarray
    hyp_frame: np.ndarray
    hyp_id: np.ndarray
    hyp_box: np.ndarray
    id_hyp: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    num_pred: int | None = None

    @property
    def num_frames(self) -> int:
        """The last frame of the unit (GT or hypotheses); frames 1..num_frames are scored."""
        return int(max(self.gt_frame.max(initial=0), self.hyp_frame.max(initial=0)))

    def identity_hypotheses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            self.id_hyp if self.id_hyp is not None else (self.hyp_frame, self.hyp_id, self.hyp_box)
        )


Warn = Callable[[str], None]


def _by_frame_id(frame, ids, boxes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    order = np.lexsort((ids, frame))
    return (
        np.asarray(frame, np.int64)[order],
        np.asarray(ids, np.int64)[order],
        np.asarray(boxes, np.float64).reshape(-1, 4)[order],
    )


def _stream(sequence, category, gt_frame, gt_id, gt_box, res: Results, duplicates) -> Stream:
    """Sorted stream; ``res`` may hold repeated (frame, id) rows only in ``keep-last`` mode."""
    g = _by_frame_id(gt_frame, gt_id, gt_box)
    if duplicates == "keep-last" and len(res):
        # Official: CLEAR reads rows into a (frame, id) map, so the last row wins; IDmeasures'
        # merge walk pairs each frame with the first row; numPRED counts every row (S10/S13).
        order = np.lexsort((res.lines, res.track_id, res.frame))  # file order within a key
        f, t = res.frame[order], res.track_id[order]
        new_key = np.ones(len(order), bool)
        new_key[1:] = (f[1:] != f[:-1]) | (t[1:] != t[:-1])
        last_key = np.ones(len(order), bool)
        last_key[:-1] = new_key[1:]
        first_rows, last_rows = order[new_key], order[last_key]
        h = _by_frame_id(res.frame[last_rows], res.track_id[last_rows], res.boxes[last_rows])
        ih = _by_frame_id(res.frame[first_rows], res.track_id[first_rows], res.boxes[first_rows])
        return Stream(sequence, category, *g, *h, id_hyp=ih, num_pred=len(res))
    h = _by_frame_id(res.frame, res.track_id, res.boxes)
    return Stream(sequence, category, *g, *h, num_pred=len(res))


def _drop_past_end(res: Results, last_frame: int, sequence: str, warn: Warn) -> Results:
    past = res.frame > last_frame
    if past.any():
        first = int(np.flatnonzero(past)[0])
        warn(
            f"{res.where(first)}: {int(past.sum())} result row(s) after the last GT frame "
            f"({last_frame}) of {sequence} are ignored, as the toolkits do"
        )
        res = res.take(~past)
    return res


def _check_duplicates(res: Results, duplicates: str, by_category: bool) -> None:
    if duplicates not in DUPLICATES:
        raise StcmotError(
            f"unknown duplicates mode {duplicates!r} (expected {', '.join(DUPLICATES)})"
        )
    if duplicates == "error":
        check_no_duplicates(res, by_category=by_category)


# -- VisDrone Task 4b -------------------------------------------------------------------------
def _round_half_away(v: np.ndarray) -> np.ndarray:
    """MATLAB ``round``: halves go away from zero (Python and numpy round them to even)."""
    return np.sign(v) * np.floor(np.abs(v) + 0.5)


def visdrone_ignore_keep(
    frame: np.ndarray,
    boxes: np.ndarray,
    ignore_frame: np.ndarray,
    ignore_boxes: np.ndarray,
    image_size: tuple[int, int] | None,
) -> np.ndarray:
    """The toolkit's ``dropObjects`` test: which boxes are < 50 % inside the ignore mask.

    Per frame, the ignore boxes (rounded half away from zero, each value clamped to >= 1) are
    rasterised into a mask of pixels rows y..min(H, y+h), columns x..min(W, x+w) (1-based,
    inclusive). A candidate box (rounded, clamped to >= 1, x to <= W, y to <= H) is measured
    with the mask's integral image S as S(y,x) + S(y2,x2) - S(y,x2) - S(y2,x), x2 = min(W, x+w),
    y2 = min(H, y+h), i.e. the mask pixels in rows y+1..y2 and columns x+1..x2; the box is
    kept iff that count / (w*h) < 0.5. The mask is never built: the count is the area of the
    union of the ignore rectangles inside the query rectangle, computed exactly on the grid
    of the ignore boxes' edges (all coordinates are integers after rounding).

    Args:
        frame: (N,) frames of the candidate boxes (any order).
        boxes: (N, 4) xywh candidates.
        ignore_frame: (K,) frames of the ignore boxes (categories 0 and 11 of the GT).
        ignore_boxes: (K, 4) xywh ignore boxes.
        image_size: ``(W, H)`` pixels; None leaves the mask unclipped.

    Returns:
        (N,) bool, True for the boxes the toolkit keeps.
    """
    n = len(frame)
    keep = np.ones(n, bool)
    if n == 0 or len(ignore_frame) == 0:
        return keep
    W, H = image_size if image_size is not None else (_NO_IMAGE_SIDE, _NO_IMAGE_SIDE)
    c = np.maximum(_round_half_away(np.asarray(boxes, np.float64)), 1.0)  # (N, 4)
    qx, qy = np.minimum(c[:, 0], W), np.minimum(c[:, 1], H)
    qx2, qy2 = np.minimum(W, qx + c[:, 2]), np.minimum(H, qy + c[:, 3])
    area = c[:, 2] * c[:, 3]  # (N,) the toolkit divides by the unclipped w*h
    g = np.maximum(_round_half_away(np.asarray(ignore_boxes, np.float64)), 1.0)  # (K, 4)
    # Pixel column c spans (c-1, c]: the box covers (x-1, min(W, x+w)] x (y-1, min(H, y+h)].
    gx0, gy0 = g[:, 0] - 1, g[:, 1] - 1
    gx1, gy1 = np.minimum(W, g[:, 0] + g[:, 2]), np.minimum(H, g[:, 1] + g[:, 3])
    nonempty = (gx1 > gx0) & (gy1 > gy0)
    ignore_frame = np.asarray(ignore_frame)[nonempty]
    gx0, gy0, gx1, gy1 = gx0[nonempty], gy0[nonempty], gx1[nonempty], gy1[nonempty]

    corder = np.argsort(frame, kind="stable")
    gorder = np.argsort(ignore_frame, kind="stable")
    cf, gf = np.asarray(frame)[corder], ignore_frame[gorder]
    for f in np.intersect1d(cf, gf).tolist():
        lo, hi = np.searchsorted(cf, [f, f + 1])
        rows = corder[lo:hi]  # candidates of frame f
        lo, hi = np.searchsorted(gf, [f, f + 1])
        ig = gorder[lo:hi]  # ignore boxes of frame f
        # The grid of the ignore boxes' edges: cell (i, j) spans (ys[i], ys[i+1]] x
        # (xs[j], xs[j+1]] and is either all mask or all background.
        xs = np.unique(np.concatenate([gx0[ig], gx1[ig]]))  # (X,)
        ys = np.unique(np.concatenate([gy0[ig], gy1[ig]]))  # (Y,)
        a0, a1 = np.searchsorted(xs, gx0[ig]), np.searchsorted(xs, gx1[ig])
        b0, b1 = np.searchsorted(ys, gy0[ig]), np.searchsorted(ys, gy1[ig])
        diff = np.zeros((len(ys), len(xs)), np.int32)  # (Y, X) 2-D difference array
        np.add.at(diff, (b0, a0), 1)
        np.add.at(diff, (b0, a1), -1)
        np.add.at(diff, (b1, a0), -1)
        np.add.at(diff, (b1, a1), 1)
        covered = (diff.cumsum(0).cumsum(1)[:-1, :-1] > 0).astype(np.float64)  # (Y-1, X-1)
        # Overlap of each query rectangle with each cell column / row, then the covered area.
        ox = np.clip(
            np.minimum(qx2[rows, None], xs[None, 1:]) - np.maximum(qx[rows, None], xs[None, :-1]),
            0,
            None,
        )  # (n, X-1)
        oy = np.clip(
            np.minimum(qy2[rows, None], ys[None, 1:]) - np.maximum(qy[rows, None], ys[None, :-1]),
            0,
            None,
        )  # (n, Y-1)
        inside = np.einsum("ni,ij,nj->n", oy, covered, ox)  # (n,) mask pixels counted
        keep[rows] = 2.0 * inside < area[rows]  # fraction < 0.5, exact in integers
    return keep


def visdrone_streams(
    seq: Sequence,
    res: Results,
    *,
    image_size: tuple[int, int] | None = None,
    duplicates: str = "error",
    warn: Warn,
) -> list[Stream]:
    """Task 4b units of one sequence (docs/evaluation.md), one per evaluated class with GT.

    1. GT: the object rows (categories 1..10); the rows of categories 0 and 11 are the ignore
       boxes. GT boxes >= 50 % inside the ignore mask of their frame are dropped.
    2. Results: rows of categories 0 and 11 are dropped; the rest go through the same mask
       (built from the original GT); rows after the last remaining GT frame are dropped.
    3. Per class 1, 4, 5, 6, 9 with GT in the sequence: one unit. A class without GT is
       skipped, so its result rows count nowhere (case S4). Other categories (people, ...)
       are not scored. A GT id whose category changes becomes one track per class (S7).

    Args:
        seq: a VisDrone sequence (``ignore`` holds the category 0 and 11 rows).
        res: its results (VisDrone format).
        image_size: ``(W, H)`` for clipping the mask; ``seq.image_size`` when None.
        duplicates: ``error`` rejects a repeated (frame, id, category); ``keep-last`` does what
            the toolkit does (CLEAR sees the last row, IDF1 the first, PRED counts all).
        warn: receives warning texts.
    """
    res = res.take(~np.isin(res.category, VISDRONE_IGNORE))  # deleted before anything else
    _check_duplicates(res, duplicates, by_category=True)
    size = image_size if image_size is not None else seq.image_size
    gt, ign = seq.annotations, seq.ignore
    objects = ~np.isin(gt.category, VISDRONE_IGNORE)
    gt = gt.take(objects)
    gt = gt.take(visdrone_ignore_keep(gt.frame, gt.boxes, ign.frame, ign.boxes, size))
    res = res.take(visdrone_ignore_keep(res.frame, res.boxes, ign.frame, ign.boxes, size))
    res = _drop_past_end(res, int(gt.frame.max(initial=0)), seq.name, warn)
    streams = []
    for cat, name in VISDRONE_CLASSES.items():
        g = gt.category == cat
        if not g.any():
            continue  # classEval runs only for classes with GT
        r = res.take(res.category == cat)
        streams.append(
            _stream(
                seq.name,
                name,
                gt.frame[g],
                gt.track_id[g],
                gt.boxes[g],
                r,
                duplicates,
            )
        )
    return streams


# -- UAVDT -------------------------------------------------------------------------------------
def uavdt_ignore_keep(
    frame: np.ndarray, boxes: np.ndarray, ignore_frame: np.ndarray, ignore_boxes: np.ndarray
) -> np.ndarray:
    """UAVDT's ignore rule: drop a box lying strictly inside an ignore box of its frame.

    Strict on all four sides: x > ix, y > iy, x+w < ix+iw, y+h < iy+ih; partial overlap keeps
    the box (docs/evaluation.md).

    Returns:
        (N,) bool, True for the boxes kept.
    """
    keep = np.ones(len(frame), bool)
    if len(frame) == 0 or len(ignore_frame) == 0:
        return keep
    order = np.argsort(frame, kind="stable")
    gorder = np.argsort(ignore_frame, kind="stable")
    b = np.asarray(boxes, np.float64)[order]
    g = np.asarray(ignore_boxes, np.float64)[gorder]
    for ia, ib in frame_pairs(np.asarray(frame)[order], np.asarray(ignore_frame)[gorder]):
        bb, gg = b[ia], g[ib]
        inside = (
            (bb[:, 0] > gg[:, 0])
            & (bb[:, 1] > gg[:, 1])
            & (bb[:, 0] + bb[:, 2] < gg[:, 0] + gg[:, 2])
            & (bb[:, 1] + bb[:, 3] < gg[:, 1] + gg[:, 3])
        )
        keep[order[ia[inside]]] = False
    return keep


def uavdt_streams(seq: Sequence, res: Results, *, warn: Warn, **_) -> list[Stream]:
    """The UAVDT unit of one sequence (docs/evaluation.md).

    1. GT: ``<seq>_gt.txt`` rows with score != 0, class-agnostic.
    2. Results: a repeated (frame, id) is an error (the toolkit's "Invalid submission");
       rows after the last GT frame are dropped; rows strictly inside an ignore box of
       ``<seq>_gt_ignore.txt`` in the same frame are dropped. The category is not used.
    """
    check_no_duplicates(res)
    gt = seq.annotations
    gt = gt.take(gt.score != 0)
    res = _drop_past_end(res, int(gt.frame.max(initial=0)), seq.name, warn)
    res = res.take(uavdt_ignore_keep(res.frame, res.boxes, seq.ignore.frame, seq.ignore.boxes))
    return [_stream(seq.name, "vehicle", gt.frame, gt.track_id, gt.boxes, res, "error")]


# -- MOTChallenge ------------------------------------------------------------------------------
def mot_distractor_matches(
    res: Results, gt_frame: np.ndarray, gt_box: np.ndarray, is_distractor: np.ndarray
) -> np.ndarray:
    """Result rows that the per-frame preprocessing match pairs with a distractor GT box.

    Per frame, a Hungarian assignment maximising the summed IoU between the results and all
    GT boxes (every class, flag 0 included), with pairs below IoU 0.5 not allowed; results
    assigned to a distractor are returned (docs/evaluation.md).

    Returns:
        (N,) bool over the rows of ``res``.
    """
    from scipy.optimize import linear_sum_assignment  # lazy: keeps `import stcmot` light

    hit = np.zeros(len(res), bool)
    if len(res) == 0 or not is_distractor.any():
        return hit
    order = np.lexsort((res.track_id, res.frame))
    pg, ph, piou = matching_pairs(
        gt_frame, gt_box, res.frame[order], res.boxes[order], min_iou=IOU_THRESHOLD
    )
    frames = gt_frame[pg]
    for f in np.unique(frames[is_distractor[pg]]).tolist():
        lo, hi = np.searchsorted(frames, [f, f + 1])
        g, h, iou = pg[lo:hi], ph[lo:hi], piou[lo:hi]
        ug, gi = np.unique(g, return_inverse=True)
        uh, hi_ = np.unique(h, return_inverse=True)
        score = np.zeros((len(ug), len(uh)))
        score[gi, hi_] = iou
        r, c = linear_sum_assignment(score, maximize=True)
        ok = score[r, c] > 0
        hit[order[uh[c[ok]]]] |= is_distractor[ug[r[ok]]]
    return hit


def mot_streams(
    seq: Sequence,
    res: Results,
    *,
    duplicates: str = "error",
    distractors: tuple[int, ...] = MOT_DISTRACTORS,
    warn: Warn,
    category: str = "pedestrian",
    **_,
) -> list[Stream]:
    """The MOTChallenge unit of one sequence (MOT16/17 devkit and TrackEval preprocessing).

    1. Results after the sequence's last frame (``seqLength``, else the last GT frame) are
       dropped.
    2. Results matched (IoU >= 0.5, per-frame Hungarian) to a GT box of a distractor class
       are removed.
    3. GT: class 1 (pedestrian; MOT15 files have no class and count as 1) with flag != 0.
    """
    _check_duplicates(res, duplicates, by_category=False)
    gt = seq.annotations
    last = seq.num_frames or int(gt.frame.max(initial=0))
    res = _drop_past_end(res, last, seq.name, warn)
    drop = mot_distractor_matches(
        res, gt.frame, gt.boxes.astype(np.float64), np.isin(gt.category, distractors)
    )
    res = res.take(~drop)
    g = (gt.category == MOT_PEDESTRIAN) & (gt.score != 0)
    return [_stream(seq.name, category, gt.frame[g], gt.track_id[g], gt.boxes[g], res, duplicates)]


# -- motmetrics compatibility ------------------------------------------------------------------
def motmetrics_streams(seq: Sequence, res: Results, *, warn: Warn, **_) -> list[Stream]:
    """Class-agnostic unit as FairMOT/ByteTrack-style evaluators build it (not official).

    MOTChallenge GT gets the ``mot`` preprocessing; VisDrone and UAVDT GT are every object
    row (VisDrone categories 1..10, no ignore mask, no class split), results are every row
    up to the last GT frame. Duplicates are rejected.
    """
    if seq.format == "mot":
        return mot_streams(seq, res, warn=warn, category="all")
    check_no_duplicates(res)
    gt = seq.annotations
    if seq.format == "visdrone":
        gt = gt.take(~np.isin(gt.category, VISDRONE_IGNORE))
        res = res.take(~np.isin(res.category, VISDRONE_IGNORE))
    res = _drop_past_end(res, int(gt.frame.max(initial=0)), seq.name, warn)
    return [_stream(seq.name, "all", gt.frame, gt.track_id, gt.boxes, res, "error")]


def motmetrics_counts(stream: Stream) -> dict[str, float]:
    """Score one unit with ``motmetrics.MOTAccumulator`` and its metrics.

    IoU distances are computed here (motmetrics 1.4's ``iou_matrix`` fails under NumPy 2):
    1 - IoU, NaN where IoU < 0.5. Returns motmetrics' own counts, with ``sum_iou`` for MOTP.

    Raises:
        StcmotError: motmetrics is not installed.
    """
    try:
        import motmetrics as mm
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise StcmotError(
            "the motmetrics protocol needs motmetrics (pip install 'stcmot[eval]')"
        ) from exc
    import warnings

    acc = mm.MOTAccumulator(auto_id=False)
    pg, ph, piou = matching_pairs(
        stream.gt_frame, stream.gt_box, stream.hyp_frame, stream.hyp_box, min_iou=IOU_THRESHOLD
    )
    pair_frame = stream.gt_frame[pg]
    for f in range(1, stream.num_frames + 1):
        glo, ghi = np.searchsorted(stream.gt_frame, [f, f + 1])
        hlo, hhi = np.searchsorted(stream.hyp_frame, [f, f + 1])
        if glo == ghi and hlo == hhi:
            continue
        dist = np.full((ghi - glo, hhi - hlo), np.nan)  # (n_gt, n_hyp)
        plo, phi = np.searchsorted(pair_frame, [f, f + 1])
        dist[pg[plo:phi] - glo, ph[plo:phi] - hlo] = 1.0 - piou[plo:phi]
        acc.update(stream.gt_id[glo:ghi].tolist(), stream.hyp_id[hlo:hhi].tolist(), dist, frameid=f)
    names = [
        "num_detections",
        "num_misses",
        "num_false_positives",
        "num_switches",
        "mostly_tracked",
        "partially_tracked",
        "mostly_lost",
        "num_fragmentations",
        "idtp",
        "idfp",
        "idfn",
        "num_objects",
        "num_predictions",
        "motp",
        "num_unique_objects",
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pandas deprecation chatter inside motmetrics
        summary = mm.metrics.create().compute(acc, metrics=names, name="unit")
    row = {k: summary[k].iloc[0] for k in names}
    tp = int(row["num_detections"])
    motp = float(row["motp"]) if tp else 0.0
    row["sum_iou"] = (1.0 - motp) * tp if tp else 0.0  # motmetrics' motp is mean(1 - IoU)
    return row
