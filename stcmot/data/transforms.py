"""Pair-consistent training augmentation of frames t-1 and t (numpy + OpenCV).

Geometry is one 2x3 matrix per frame (the letterbox of :mod:`stcmot.data.letterbox`, random
affine and flip composed) applied with a single ``cv2.warpAffine`` from the original image to
the network input size; boxes go through the same matrix. See ``docs/augmentation.md`` for the pipeline and how it differs from the
official code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from stcmot.data.letterbox import (
    BORDER_VALUE,
    check_image,
    letterbox,
    letterbox_content_size,
    letterbox_matrix,
)

# --------------------------------------------------------------------------------------------
# Configuration and random draws
# --------------------------------------------------------------------------------------------


@dataclass
class AugmentConfig:
    """Training augmentation settings. Defaults are the official code's (``jde_stcmot.py``).

    Attributes:
        hsv: ``(lo, hi)`` range of the multiplicative factors for saturation and value, each
            drawn independently and uniformly; hue is untouched. Official (0.5, 1.5). None
            disables the colour jitter.
        degrees: rotation drawn uniformly in ``[-degrees, degrees]``, about the input centre.
            Official 5.
        translate: shift drawn uniformly in ``[-translate, translate]`` times the input width
            (x) and height (y). Official 0.1, scaling x by the height and y by the width (a quirk).
        scale: ``(lo, hi)`` isotropic zoom about the input centre. Official (0.5, 1.2).
        shear: x and y shear angles drawn independently in ``[-shear, shear]`` degrees.
            Official 2.
        flip: probability of a horizontal flip. Official 0.5.
        min_size: boxes whose width or height after the warp and clipping is not larger than
            this many input pixels are dropped. Official 4.
        min_area_ratio: boxes keeping no more than this fraction of their warped area inside
            the image are dropped. Official 0.1 (against the pre-warp area; see the docs).
        max_aspect: boxes with ``max(w / h, h / w)`` not below this are dropped. Official 10.
        pair_consistent: one random draw for frames t-1 and t (the paper's intent: the
            temporal heads see the true motion); False draws each frame independently, as the
            official code does.
        enabled: False (validation) letterboxes only: no random draw, no box filters beyond
            dropping boxes with no area left inside the image.
        antialias: downscale with ``cv2.INTER_AREA`` to the letterbox size before the warp
            (two OpenCV calls instead of one; closer to the official area resize and to what
            :func:`letterbox` feeds at inference). Default False: one bilinear warp.
        crop: ``(h, w)`` or None. Train on a random window of this size cut from the
            augmented input (one window for both frames of a pair): objects keep the scale
            they have at the full input size, and a step costs the window's pixels only.
            Validation and inference see the whole input. None: the whole input.
    """

    hsv: tuple[float, float] | None = (0.5, 1.5)
    degrees: float = 5.0
    translate: float = 0.1
    scale: tuple[float, float] = (0.5, 1.2)
    shear: float = 2.0
    flip: float = 0.5
    min_size: float = 4.0
    min_area_ratio: float = 0.1
    max_aspect: float = 10.0
    pair_consistent: bool = True
    enabled: bool = True
    antialias: bool = False
    crop: tuple[int, int] | None = None


@dataclass(frozen=True)
class AugmentParams:
    """One random draw of the augmentation, shared by both frames when pair-consistent.

    Attributes:
        saturation: multiplicative factor for the HSV saturation channel.
        value: multiplicative factor for the HSV value channel.
        angle: rotation in degrees, counter-clockwise on screen (OpenCV's convention).
        scale: isotropic zoom factor.
        translate: ``(dx, dy)`` shift in input pixels.
        shear: ``(x, y)`` shear angles in degrees.
        flip: horizontal flip.
        crop: ``(x0, y0)`` top-left corner of the training window in input pixels (whole
            pixels; (0, 0) without ``AugmentConfig.crop``).
    """

    saturation: float = 1.0
    value: float = 1.0
    angle: float = 0.0
    scale: float = 1.0
    translate: tuple[float, float] = (0.0, 0.0)
    shear: tuple[float, float] = (0.0, 0.0)
    flip: bool = False
    crop: tuple[int, int] = (0, 0)

    @property
    def is_identity(self) -> bool:
        return self == AugmentParams()


def sample_params(
    config: AugmentConfig, input_size: tuple[int, int], rng: np.random.Generator
) -> AugmentParams:
    """Draw one set of augmentation parameters.

    Always 9 uniforms from ``rng`` in a fixed order, then 2 more for the window corner when
    ``config.crop`` is set.

    Args:
        config: the ranges; ``enabled=False`` gives the identity without touching ``rng``.
        input_size: ``(h, w)`` of the network input, to turn ``translate`` into pixels.
        rng: the random generator.

    Returns:
        The parameters.
    """
    if not config.enabled:
        return AugmentParams()
    h, w = input_size
    u = rng.random(9)  # fixed number of draws: the stream does not depend on which are enabled
    if config.hsv is None:
        saturation = value = 1.0
    else:
        lo, hi = config.hsv
        saturation = lo + (hi - lo) * u[0]
        value = lo + (hi - lo) * u[1]
    lo_s, hi_s = config.scale
    crop = (0, 0)
    if config.crop is not None:
        ch, cw = check_crop(config.crop, input_size)
        v = rng.random(2)
        crop = (int(v[0] * (w - cw + 1)), int(v[1] * (h - ch + 1)))
    return AugmentParams(
        saturation=float(saturation),
        value=float(value),
        angle=float((2 * u[2] - 1) * config.degrees),
        scale=float(lo_s + (hi_s - lo_s) * u[3]),
        translate=(
            float((2 * u[4] - 1) * config.translate * w),
            float((2 * u[5] - 1) * config.translate * h),
        ),
        shear=(float((2 * u[6] - 1) * config.shear), float((2 * u[7] - 1) * config.shear)),
        flip=bool(u[8] < config.flip),
        crop=crop,
    )


def check_crop(crop, input_size: tuple[int, int]) -> tuple[int, int]:
    """``(h, w)`` of a training window, checked to fit inside ``input_size``.

    Raises:
        ValueError: not two positive integers, or larger than the input.
    """
    if len(crop) != 2 or any(int(v) != v or v <= 0 for v in crop):
        raise ValueError(f"crop must be two positive integers (h, w), got {list(crop)}")
    ch, cw = (int(v) for v in crop)
    h, w = input_size
    if ch > h or cw > w:
        raise ValueError(f"crop {[ch, cw]} is larger than the input size {[h, w]}")
    return ch, cw


def output_size(config: AugmentConfig, input_size: tuple[int, int]) -> tuple[int, int]:
    """``(h, w)`` of the images :func:`augment_pair` returns: the crop window in training."""
    if config.enabled and config.crop is not None:
        return check_crop(config.crop, input_size)
    return int(input_size[0]), int(input_size[1])


def random_matrix(params: AugmentParams, input_size: tuple[int, int]) -> np.ndarray:
    """The random part of the geometry, in input pixels, as a (3, 3) float64 matrix.

    Order (official): rotation and scale about the input centre, translation, shear, then the
    horizontal flip. Shear is applied about the centre here (official: about the top-left
    corner, which also shifts the image by up to ``tan(shear) * size``).
    """
    h, w = input_size
    cx, cy = w / 2.0, h / 2.0
    a = math.radians(params.angle)
    c, s = params.scale * math.cos(a), params.scale * math.sin(a)
    # Same convention as cv2.getRotationMatrix2D: positive angles turn counter-clockwise.
    rot = np.array([[c, s, (1 - c) * cx - s * cy], [-s, c, s * cx + (1 - c) * cy], [0, 0, 1]])
    shift = np.array([[1, 0, params.translate[0]], [0, 1, params.translate[1]], [0, 0, 1.0]])
    kx, ky = math.tan(math.radians(params.shear[0])), math.tan(math.radians(params.shear[1]))
    shear = np.array([[1, kx, -kx * cy], [ky, 1, -ky * cx], [0, 0, 1.0]])
    m = shear @ shift @ rot
    if params.flip:
        m = np.array([[-1, 0, w], [0, 1, 0], [0, 0, 1.0]]) @ m
    return m


# --------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------


@dataclass
class AugmentedFrame:
    """One frame after augmentation.

    Attributes:
        image: (h, w, 3) uint8 BGR, the network input size (the crop window's in training
            with ``AugmentConfig.crop``).
        boxes: (M', 4) float32 xyxy in input pixels: the surviving boxes, in input order.
        keep: (M,) bool over the input boxes; ``boxes`` are the transformed ``input[keep]``
            (subset classes and ids with it).
        ignore: (Q', 4) float32 xyxy in input pixels, clipped: the ignore regions with any
            part inside the image.
        ignore_keep: (Q,) bool over the input ignore regions.
        matrix: (2, 3) float64, original pixel coordinates -> input pixel coordinates.
        params: the random draw used.
    """

    image: np.ndarray
    boxes: np.ndarray
    keep: np.ndarray
    ignore: np.ndarray
    ignore_keep: np.ndarray
    matrix: np.ndarray
    params: AugmentParams = field(default_factory=AugmentParams)


@dataclass
class AugmentedPair:
    """Frames t-1 and t after augmentation; unpacks as ``prev, cur = pair``."""

    prev: AugmentedFrame
    cur: AugmentedFrame

    def __iter__(self):
        return iter((self.prev, self.cur))


# --------------------------------------------------------------------------------------------
# Augmentation
# --------------------------------------------------------------------------------------------


def sample_pair_params(
    config: AugmentConfig, input_size: tuple[int, int], rng: np.random.Generator | None
) -> tuple[AugmentParams, AugmentParams]:
    """The draws of frames t-1 and t, as :func:`augment_pair` makes them: one shared draw
    with ``config.pair_consistent``, else one each (t-1 first); identities when disabled."""
    if not config.enabled:
        return AugmentParams(), AugmentParams()
    first = sample_params(config, input_size, rng)
    return first, first if config.pair_consistent else sample_params(config, input_size, rng)


def augment_pair(
    images: tuple[np.ndarray, np.ndarray],
    boxes: tuple[np.ndarray, np.ndarray],
    ignore: tuple[np.ndarray, np.ndarray] | None,
    input_size: tuple[int, int],
    config: AugmentConfig | None = None,
    rng: np.random.Generator | None = None,
) -> AugmentedPair:
    """Letterbox and augment frames t-1 and t to the network input size.

    With ``config.pair_consistent`` one draw (colour factors, affine, flip, crop window) is used for both
    frames, so the object motion between t-1 and t is what the video shows; otherwise each
    frame gets its own draw (official). The shared draw is applied in input pixels after each
    frame's own letterbox, so frames of different sizes are allowed.

    Args:
        images: ``(img_prev, img_cur)``, each (H, W, 3) uint8 BGR.
        boxes: ``(boxes_prev (N, 4), boxes_cur (M, 4))`` xyxy in original image pixels.
        ignore: ``(ign_prev (P, 4), ign_cur (Q, 4))`` xyxy ignore regions in original image
            pixels, or None for none.
        input_size: ``(h, w)`` of the network input in pixels, e.g. ``(608, 1088)``.
        config: the augmentation settings; default :class:`AugmentConfig()`.
        rng: the random generator; required unless ``config.enabled`` is False.

    Returns:
        The two :class:`AugmentedFrame` s.

    Raises:
        ValueError: bad shapes or dtypes, or no ``rng`` for an enabled config.
    """
    config = AugmentConfig() if config is None else config
    if config.enabled and rng is None:
        raise ValueError(
            "augment_pair needs an rng (np.random.Generator) when augmentation is enabled"
        )
    if ignore is None:
        ignore = (None, None)
    first, second = sample_pair_params(config, input_size, rng)
    prev = augment_frame(images[0], boxes[0], ignore[0], input_size, first, config)
    cur = augment_frame(images[1], boxes[1], ignore[1], input_size, second, config)
    return AugmentedPair(prev=prev, cur=cur)


def augment_frame(
    image: np.ndarray,
    boxes: np.ndarray,
    ignore: np.ndarray | None,
    input_size: tuple[int, int],
    params: AugmentParams,
    config: AugmentConfig | None = None,
) -> AugmentedFrame:
    """Letterbox and augment one frame with given parameters (see :func:`augment_pair`).

    Args:
        image: (H, W, 3) uint8 BGR.
        boxes: (N, 4) xyxy in original pixels.
        ignore: (P, 4) xyxy ignore regions in original pixels, or None.
        input_size: ``(h, w)`` of the network input in pixels.
        params: the random draw (:func:`sample_params`); ignored if ``config.enabled`` is
            False.
        config: box filter thresholds and ``antialias``; default :class:`AugmentConfig()`.

    Returns:
        The :class:`AugmentedFrame`.
    """
    config = AugmentConfig() if config is None else config
    check_image(image)
    boxes = _as_boxes(boxes, "boxes")
    ignore = _as_boxes(np.zeros((0, 4)) if ignore is None else ignore, "ignore")
    h, w = (int(v) for v in input_size)
    out_h, out_w = output_size(config, (h, w))
    src_h, src_w = image.shape[:2]
    if not config.enabled:
        params = AugmentParams()
    # Parts of boxes outside the original image carry no pixels: cut them before warping, so
    # centres never land in the padding and the area filter measures what the warp removes.
    boxes = np.clip(boxes, 0, [src_w, src_h, src_w, src_h])
    ignore = np.clip(ignore, 0, [src_w, src_h, src_w, src_h])

    if params.is_identity and (out_h, out_w) == (h, w):
        out, lb = letterbox(image, (h, w))  # exact copy of the official val/test letterbox
        matrix = lb
        filters = config if config.enabled else None
        new_boxes, keep = _warp_boxes(boxes, matrix, (h, w), shrink=1.0, config=filters)
    else:
        lb = letterbox_matrix((src_w, src_h), (w, h))
        matrix = random_matrix(params, (h, w)) @ np.vstack([lb, [0, 0, 1]])
        x0, y0 = params.crop
        matrix = (np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1.0]]) @ matrix)[:2]  # (2, 3)
        # The value jitter also scales the border; pre-compensate so the padding stays grey.
        border = (
            BORDER_VALUE if params.value == 1.0 else min(255, round(BORDER_VALUE / params.value))
        )
        src, src_matrix = image, matrix
        if config.antialias and (lb[0, 0] < 1.0 or lb[1, 1] < 1.0):
            new_w, new_h = letterbox_content_size((src_w, src_h), (w, h))
            src = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_AREA)
            src_matrix = matrix @ np.diag([src_w / new_w, src_h / new_h, 1.0])  # resized -> input
        out = cv2.warpAffine(
            src,
            _pixel_centre_matrix(src_matrix),
            (out_w, out_h),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(border,) * 3,
        )
        if params.saturation != 1.0 or params.value != 1.0:
            out = hsv_jitter(out, params.saturation, params.value)
        # Official: shrink the enclosing box of the rotated corners by sqrt(max(|sin|, |cos|)).
        a = math.radians(params.angle)
        shrink = math.sqrt(max(abs(math.sin(a)), abs(math.cos(a))))
        new_boxes, keep = _warp_boxes(boxes, matrix, (out_h, out_w), shrink=shrink, config=config)

    new_ignore, ignore_keep = _warp_boxes(ignore, matrix, (out_h, out_w), shrink=1.0, config=None)
    return AugmentedFrame(
        image=out,
        boxes=new_boxes,
        keep=keep,
        ignore=new_ignore,
        ignore_keep=ignore_keep,
        matrix=matrix,
        params=params,
    )


def hsv_jitter(image: np.ndarray, saturation: float, value: float) -> np.ndarray:
    """Multiply the HSV saturation and value of a BGR uint8 image; hue untouched (official).

    One conversion to HSV, one table lookup for all three channels, one conversion back.
    Products are clipped to 255 and truncated to integers, as the official code does.

    Args:
        image: (h, w, 3) uint8 BGR.
        saturation: factor for S.
        value: factor for V.

    Returns:
        (h, w, 3) uint8 BGR, a new array.
    """
    ramp = np.arange(256, dtype=np.float64)
    lut = np.stack(
        [ramp, np.clip(ramp * saturation, 0, 255), np.clip(ramp * value, 0, 255)], axis=-1
    ).astype(np.uint8)[None]  # (1, 256, 3): one table per channel (H, S, V)
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    cv2.LUT(hsv, lut, dst=hsv)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def transform_boxes(boxes: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """The axis-aligned box enclosing each warped box.

    Args:
        boxes: (N, 4) xyxy.
        matrix: (2, 3) affine matrix.

    Returns:
        (N, 4) float64 xyxy, not clipped.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    corners = boxes[:, [0, 1, 2, 1, 2, 3, 0, 3]].reshape(-1, 4, 2)  # (N, 4 corners, xy)
    warped = corners @ matrix[:, :2].T + matrix[:, 2]  # (N, 4, 2)
    return np.concatenate([warped.min(axis=1), warped.max(axis=1)], axis=1)  # (N, 4)


# --------------------------------------------------------------------------------------------
# Internals
# --------------------------------------------------------------------------------------------


def _warp_boxes(
    boxes: np.ndarray,
    matrix: np.ndarray,
    input_size: tuple[int, int],
    *,
    shrink: float,
    config: AugmentConfig | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Warp, shrink about the centre, clip and filter boxes.

    ``config=None`` keeps every box with some area inside the image (letterbox only, ignore
    regions); otherwise the ``min_size``/``min_area_ratio``/``max_aspect`` filters apply.

    Returns:
        ``(boxes[keep] as (M', 4) float32, keep as (M,) bool)``.
    """
    h, w = input_size
    warped = transform_boxes(boxes, matrix)  # (N, 4)
    if shrink != 1.0:
        centre = (warped[:, :2] + warped[:, 2:]) / 2  # (N, 2)
        half = (warped[:, 2:] - warped[:, :2]) * (shrink / 2)  # (N, 2)
        warped = np.concatenate([centre - half, centre + half], axis=1)
    full_area = np.prod(warped[:, 2:] - warped[:, :2], axis=1)  # (N,)
    clipped = np.clip(warped, 0, [w, h, w, h])
    bw = clipped[:, 2] - clipped[:, 0]
    bh = clipped[:, 3] - clipped[:, 1]
    if config is None:
        keep = (bw > 0) & (bh > 0)
    else:
        area = bw * bh
        with np.errstate(divide="ignore", invalid="ignore"):
            aspect = np.maximum(bw / bh, bh / bw)
            visible = area / full_area
        keep = (
            (bw > config.min_size)
            & (bh > config.min_size)
            & (visible > config.min_area_ratio)
            & (aspect < config.max_aspect)
        )
    return clipped[keep].astype(np.float32), keep


def _pixel_centre_matrix(matrix: np.ndarray) -> np.ndarray:
    """Convert a matrix on continuous coordinates (pixel edges at integers, as boxes are) to
    OpenCV's pixel-index convention (pixel centres at integers), so image and boxes agree to
    sub-pixel accuracy: ``M_idx = T(-0.5) @ M @ T(+0.5)``."""
    out = matrix.astype(np.float64).copy()
    out[:, 2] = matrix[:, :2] @ np.array([0.5, 0.5]) + matrix[:, 2] - 0.5
    return out


def _as_boxes(boxes, name: str) -> np.ndarray:
    arr = np.asarray(boxes, dtype=np.float64)
    if arr.size == 0:
        return arr.reshape(0, 4)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise ValueError(f"{name} must be (N, 4) xyxy, got shape {arr.shape}")
    return arr


__all__ = [
    "AugmentConfig",
    "AugmentParams",
    "AugmentedFrame",
    "AugmentedPair",
    "augment_frame",
    "augment_pair",
    "hsv_jitter",
    "random_matrix",
    "sample_params",
    "transform_boxes",
]
