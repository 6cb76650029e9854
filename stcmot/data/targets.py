"""CenterNet training targets of one frame: class heatmaps, size/offset/identity slots, ignore map.

Computed separately for frames t-1 and t from boxes in input pixels (after augmentation);
see ``docs/augmentation.md``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np


class TooManyObjectsWarning(UserWarning):
    """A frame has more objects than ``max_objects`` target slots (``data.max_objects``)."""


@dataclass
class FrameTargets:
    """Targets of one frame on the output map of ``(H, W) = (h // stride, w // stride)``.

    ``K = max_objects``. Slots ``0 .. mask.sum() - 1`` hold objects (in input order); the rest
    are padding (zeros, ``ind`` 0, ``ids``/``cls``/``index`` -1).

    Attributes:
        hm: (C, H, W) float32 class heatmaps, Gaussian peaks of exactly 1.0 at the integer
            centres, merged by element-wise max. Every valid object is drawn, also those beyond
            ``K``.
        wh: (K, 2) float32 box width and height in output-map pixels (input pixels / stride).
        reg: (K, 2) float32 sub-pixel centre offset ``centre - floor(centre)``, in [0, 1).
        ind: (K,) int64 flat index ``y * W + x`` of the integer centre on the output map.
        mask: (K,) uint8, 1 for filled slots (official ``reg_mask``).
        ids: (K,) int64 identity per slot, copied from the ``ids`` argument (-1: no identity).
        cls: (K,) int64 class per slot.
        index: (K,) int64 row of the input box in each slot.
        ignore: (H, W) float32, 1 on output pixels touched by an ignore region: the heatmap
            loss must count no negatives there.
        num_objects: valid objects (w > 0 and h > 0) in the frame, before truncation to K.
        truncated: True when ``num_objects > K``.
    """

    hm: np.ndarray
    wh: np.ndarray
    reg: np.ndarray
    ind: np.ndarray
    mask: np.ndarray
    ids: np.ndarray
    cls: np.ndarray
    index: np.ndarray
    ignore: np.ndarray
    num_objects: int
    truncated: bool


# Official CenterNet / FairMOT target settings (``data.max_objects``, ``data.min_radius``,
# ``data.min_overlap`` of a recipe; every default below refers to these).
MAX_OBJECTS = 200  # K, target slots per frame
MIN_RADIUS = 0  # smallest Gaussian radius in output cells
MIN_OVERLAP = 0.7  # the IoU CenterNet's Gaussian radius keeps


def gaussian_radius(height, width, min_overlap: float = MIN_OVERLAP) -> np.ndarray:
    """CenterNet's Gaussian radius for boxes of the given size (vectorized).

    The smallest of the three radii from CornerNet's three cases (both corners moved inward,
    both outward, one in and one out) such that a box with corners within the radius still has
    IoU >= ``min_overlap`` with the ground truth. Each case solves ``a r^2 + b r + c = 0`` and
    takes ``(-b + sqrt(b^2 - 4ac)) / 2`` exactly as the CenterNet code does (without the
    ``/ a`` of the textbook root; kept so that radii match the official models)::

        case 1: a = 1,       b = -(h + w),       c = w h (1 - o) / (1 + o)
        case 2: a = 4,       b = -2 (h + w),     c = (1 - o) w h
        case 3: a = 4 o,     b = 2 o (h + w),    c = (o - 1) w h

    Args:
        height: box height(s) in output pixels (the official code passes ``ceil(h)``).
        width: box width(s), same shape.
        min_overlap: ``o``, the IoU to keep. Official 0.7.

    Returns:
        float64 array of radii (not yet truncated to integers).
    """
    h = np.asarray(height, dtype=np.float64)
    w = np.asarray(width, dtype=np.float64)
    o = float(min_overlap)
    radii = []
    for a, b, c in (
        (1.0, -(h + w), w * h * (1 - o) / (1 + o)),
        (4.0, -2 * (h + w), (1 - o) * w * h),
        (4 * o, 2 * o * (h + w), (o - 1) * w * h),
    ):
        radii.append((-b + np.sqrt(b * b - 4 * a * c)) / 2)
    return np.minimum(np.minimum(radii[0], radii[1]), radii[2])


def gaussian_window(radius: int) -> np.ndarray:
    """(2r+1, 2r+1) float64 Gaussian with sigma = (2r+1) / 6, peak 1 at the centre.

    Values below ``eps * peak`` are set to 0, as in CenterNet's ``gaussian2D``.
    """
    diameter = 2 * radius + 1
    sigma = diameter / 6.0
    d = np.arange(-radius, radius + 1, dtype=np.float64)
    g = np.exp(-(d[:, None] ** 2 + d[None, :] ** 2) / (2 * sigma * sigma))  # (d, d)
    g[g < np.finfo(np.float64).eps * g.max()] = 0
    return g


def build_targets(
    boxes_xyxy: np.ndarray,
    classes: np.ndarray,
    ids: np.ndarray,
    ignore_boxes: np.ndarray | None = None,
    *,
    num_classes: int,
    input_size: tuple[int, int],
    stride: int = 4,
    max_objects: int = MAX_OBJECTS,
    min_overlap: float = MIN_OVERLAP,
    min_radius: int = MIN_RADIUS,
) -> FrameTargets:
    """CenterNet targets of one frame (official ``jde_stcmot.py`` target loop, vectorized).

    Objects with width or height <= 0 are skipped. The centre is clipped to the output map;
    the radius is ``int(gaussian_radius(ceil(h), ceil(w)))`` (>= ``min_radius``) in output
    pixels.

    More than ``max_objects`` valid objects: all are drawn into ``hm`` (so none becomes a
    negative), the ``max_objects`` largest by area get slots (ties: input order), and one
    :class:`TooManyObjectsWarning` is emitted. Two objects on the same centre pixel each keep
    their own slot (same ``ind``); their Gaussians merge by max.

    Args:
        boxes_xyxy: (N, 4) boxes in input pixels.
        classes: (N,) class indices in ``[0, num_classes)``.
        ids: (N,) identity per box (whatever the ReID loss expects; -1 for none).
        ignore_boxes: (P, 4) ignore regions in input pixels, or None.
        num_classes: ``C``, heatmap channels.
        input_size: ``(h, w)`` of the network input in pixels.
        stride: input pixels per output pixel. Official 4.
        max_objects: ``K``, slots per frame. Official 200 (``opt.K``).
        min_overlap: IoU for :func:`gaussian_radius`. Official 0.7.
        min_radius: the smallest radius drawn, in output pixels. Official 0 (a single-cell
            peak for the smallest objects).

    Returns:
        The :class:`FrameTargets`.

    Raises:
        ValueError: mismatched shapes or a class outside ``[0, num_classes)``.
    """
    h_in, w_in = (int(v) for v in input_size)
    out_h, out_w = h_in // stride, w_in // stride
    k = int(max_objects)
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    n = boxes.shape[0]
    classes = np.asarray(classes, dtype=np.int64).reshape(-1)
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    if classes.shape[0] != n or ids.shape[0] != n:
        raise ValueError(
            f"boxes, classes and ids must have the same length, got {n}, {classes.shape[0]}, {ids.shape[0]}"
        )
    if n and (classes.min() < 0 or classes.max() >= num_classes):
        raise ValueError(
            f"class indices must be in [0, {num_classes}), got {classes.min()}..{classes.max()}"
        )

    hm = np.zeros((num_classes, out_h, out_w), dtype=np.float32)
    wh = np.zeros((k, 2), dtype=np.float32)
    reg = np.zeros((k, 2), dtype=np.float32)
    ind = np.zeros(k, dtype=np.int64)
    mask = np.zeros(k, dtype=np.uint8)
    slot_ids = np.full(k, -1, dtype=np.int64)
    slot_cls = np.full(k, -1, dtype=np.int64)
    slot_index = np.full(k, -1, dtype=np.int64)

    scaled = boxes / stride  # (N, 4) output-map pixels
    bw = scaled[:, 2] - scaled[:, 0]
    bh = scaled[:, 3] - scaled[:, 1]
    valid = np.flatnonzero((bw > 0) & (bh > 0))  # also drops NaN boxes
    num_objects = int(valid.size)
    truncated = num_objects > k

    if num_objects:
        bw, bh, cls_v = bw[valid], bh[valid], classes[valid]
        cx = np.clip((scaled[valid, 0] + scaled[valid, 2]) / 2, 0, out_w - 1)
        cy = np.clip((scaled[valid, 1] + scaled[valid, 3]) / 2, 0, out_h - 1)
        cx_int = cx.astype(np.int64)  # floor: the centre is non-negative after clipping
        cy_int = cy.astype(np.int64)
        radius = np.maximum(
            gaussian_radius(np.ceil(bh), np.ceil(bw), min_overlap), int(min_radius)
        ).astype(np.int64)
        _draw_gaussians(hm, cls_v, cx_int, cy_int, radius)

        chosen = np.arange(num_objects)
        if truncated:
            by_area = np.argsort(-(bw * bh), kind="stable")  # largest first, ties in input order
            chosen = np.sort(by_area[:k])
            warnings.warn(
                f"{num_objects} objects in one frame but only max_objects={k} target slots: "
                f"the {num_objects - k} smallest keep their heatmap peaks but get no size, offset "
                f"or identity target. Raise the limit with data.max_objects={num_objects} (or "
                f"more) in the recipe or on the command line.",
                TooManyObjectsWarning,
                stacklevel=2,
            )
        m = chosen.size
        wh[:m, 0] = bw[chosen]
        wh[:m, 1] = bh[chosen]
        reg[:m, 0] = cx[chosen] - cx_int[chosen]
        reg[:m, 1] = cy[chosen] - cy_int[chosen]
        ind[:m] = cy_int[chosen] * out_w + cx_int[chosen]
        mask[:m] = 1
        slot_ids[:m] = ids[valid[chosen]]
        slot_cls[:m] = cls_v[chosen]
        slot_index[:m] = valid[chosen]

    return FrameTargets(
        hm=hm,
        wh=wh,
        reg=reg,
        ind=ind,
        mask=mask,
        ids=slot_ids,
        cls=slot_cls,
        index=slot_index,
        ignore=ignore_map(ignore_boxes, (out_h, out_w), stride),
        num_objects=num_objects,
        truncated=truncated,
    )


def ignore_map(
    ignore_boxes: np.ndarray | None, map_size: tuple[int, int], stride: int
) -> np.ndarray:
    """Rasterise ignore regions onto the output map.

    An output pixel ``[x, x+1) x [y, y+1)`` (in map units) is marked when the scaled ignore
    box overlaps it at all, i.e. the ignored area is rounded outward.

    Args:
        ignore_boxes: (P, 4) xyxy in input pixels, or None.
        map_size: ``(H, W)`` of the output map.
        stride: input pixels per output pixel.

    Returns:
        (H, W) float32, 1 inside ignore regions and 0 elsewhere.
    """
    out_h, out_w = map_size
    if ignore_boxes is None or np.size(ignore_boxes) == 0:
        return np.zeros((out_h, out_w), dtype=np.float32)
    b = np.asarray(ignore_boxes, dtype=np.float64).reshape(-1, 4) / stride  # (P, 4)
    x0 = np.clip(np.floor(b[:, 0]), 0, out_w).astype(np.int64)
    y0 = np.clip(np.floor(b[:, 1]), 0, out_h).astype(np.int64)
    x1 = np.clip(np.ceil(b[:, 2]), 0, out_w).astype(np.int64)  # exclusive
    y1 = np.clip(np.ceil(b[:, 3]), 0, out_h).astype(np.int64)
    ok = (x1 > x0) & (y1 > y0) & (b[:, 2] > b[:, 0]) & (b[:, 3] > b[:, 1])  # no empty boxes
    x0, y0, x1, y1 = x0[ok], y0[ok], x1[ok], y1[ok]
    # 2-D difference array: +1/-1 at the four corners, then two cumulative sums.
    diff = np.zeros((out_h + 1, out_w + 1), dtype=np.int32)
    np.add.at(diff, (y0, x0), 1)
    np.add.at(diff, (y0, x1), -1)
    np.add.at(diff, (y1, x0), -1)
    np.add.at(diff, (y1, x1), 1)
    cover = diff.cumsum(axis=0).cumsum(axis=1)[:out_h, :out_w]  # (H, W) regions per pixel
    return (cover > 0).astype(np.float32)


def _draw_gaussians(
    hm: np.ndarray, cls: np.ndarray, cx: np.ndarray, cy: np.ndarray, radius: np.ndarray
) -> None:
    """Max-merge one Gaussian per object into ``hm`` (C, H, W), in place.

    Objects are grouped by radius; each group is drawn with one broadcast over its windows
    and all groups meet in one ``np.maximum.at``, so there is no loop over objects or pixels.
    """
    _, out_h, out_w = hm.shape
    flat_idx, values = [], []
    for r in np.unique(radius):
        sel = np.flatnonzero(radius == r)
        g = gaussian_window(int(r))  # (d, d)
        d = np.arange(-r, r + 1)
        ys = cy[sel, None, None] + d[None, :, None]  # (n, d, 1)
        xs = cx[sel, None, None] + d[None, None, :]  # (n, 1, d)
        inside = (ys >= 0) & (ys < out_h) & (xs >= 0) & (xs < out_w)  # (n, d, d)
        flat = (cls[sel, None, None] * out_h + ys) * out_w + xs  # (n, d, d)
        inside &= g[None] > 0
        flat_idx.append(flat[inside])
        values.append(np.broadcast_to(g, inside.shape)[inside])
    np.maximum.at(
        hm.reshape(-1), np.concatenate(flat_idx), np.concatenate(values).astype(np.float32)
    )


__all__ = [
    "FrameTargets",
    "TooManyObjectsWarning",
    "build_targets",
    "gaussian_radius",
    "gaussian_window",
    "ignore_map",
]
