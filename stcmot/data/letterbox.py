"""The letterbox (a frame fitted into the network input, aspect ratio kept) and the input layout.

Shared by inference (``STCMOTNet.step``, so ``stcmot track`` and the exported graph's input)
and training (:mod:`stcmot.data.transforms` composes :func:`letterbox_matrix` with its random
affine). numpy + OpenCV; see ``docs/augmentation.md``.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
    "BORDER_VALUE",
    "check_image",
    "letterbox",
    "letterbox_content_size",
    "letterbox_matrix",
    "to_tensor_layout",
]

# Padding grey. Official: 127.5, which OpenCV rounds to 128 in uint8 images.
BORDER_VALUE = 128


def letterbox_matrix(src_size: tuple[int, int], dst_size: tuple[int, int]) -> np.ndarray:
    """The matrix that fits an image into ``dst_size`` keeping its aspect ratio.

    The image is scaled by ``ratio = min(dst_w / src_w, dst_h / src_h)`` to
    ``round(src * ratio)`` pixels and centred; the padding is split as evenly as whole pixels
    allow (left/top get the smaller half when the total is odd), so the image content covers
    whole pixel columns and rows. The two axes are scaled by ``new_w / src_w`` and
    ``new_h / src_h``, which differ from ``ratio`` by less than half a pixel over the image.

    Args:
        src_size: ``(width, height)`` of the original image in pixels.
        dst_size: ``(width, height)`` of the network input in pixels.

    Returns:
        (2, 3) float64 matrix mapping original pixel coordinates (box corners, pixel edges at
        integers) to input pixel coordinates: ``[x', y'] = A @ [x, y, 1]``.

    Raises:
        ValueError: a size is not positive.
    """
    sw, sh = (int(v) for v in src_size)
    dw, dh = (int(v) for v in dst_size)
    if min(sw, sh, dw, dh) <= 0:
        raise ValueError(f"sizes must be positive, got src {src_size} and dst {dst_size}")
    new_w, new_h = letterbox_content_size((sw, sh), (dw, dh))
    left = (dw - new_w) // 2
    top = (dh - new_h) // 2
    return np.array([[new_w / sw, 0.0, left], [0.0, new_h / sh, top]], dtype=np.float64)


def letterbox_content_size(src_size: tuple[int, int], dst_size: tuple[int, int]) -> tuple[int, int]:
    """``(new_w, new_h)``: the size of the resized image inside the letterbox."""
    sw, sh = src_size
    dw, dh = dst_size
    ratio = min(dw / sw, dh / sh)
    return min(dw, max(1, round(sw * ratio))), min(dh, max(1, round(sh * ratio)))


def letterbox(image: np.ndarray, input_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Letterbox an image the way the official loaders do: area resize, then grey padding.

    Args:
        image: (H, W, 3) uint8 BGR.
        input_size: ``(h, w)`` of the network input in pixels.

    Returns:
        ``(letterboxed, matrix)``: (h, w, 3) uint8 BGR and the (2, 3) float64 matrix of
        :func:`letterbox_matrix` (original pixels -> input pixels).
    """
    check_image(image)
    h, w = (int(v) for v in input_size)
    src_h, src_w = image.shape[:2]
    matrix = letterbox_matrix((src_w, src_h), (w, h))
    new_w, new_h = letterbox_content_size((src_w, src_h), (w, h))
    if (new_w, new_h) != (src_w, src_h):
        image = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_AREA)
    left, top = int(matrix[0, 2]), int(matrix[1, 2])
    out = cv2.copyMakeBorder(
        image,
        top,
        h - new_h - top,
        left,
        w - new_w - left,
        cv2.BORDER_CONSTANT,
        value=(BORDER_VALUE,) * 3,
    )
    return out, matrix


def to_tensor_layout(image: np.ndarray) -> np.ndarray:
    """BGR uint8 (h, w, 3) -> RGB float32 (3, h, w) in [0, 1] (official: /255, no mean/std)."""
    check_image(image)
    chw = np.ascontiguousarray(image[:, :, ::-1].transpose(2, 0, 1), dtype=np.float32)  # (3, h, w)
    return np.divide(chw, 255.0, out=chw)


def check_image(image: np.ndarray) -> None:
    """Raise ``ValueError`` unless ``image`` is an (H, W, 3) uint8 BGR array."""
    if (
        not isinstance(image, np.ndarray)
        or image.dtype != np.uint8
        or image.ndim != 3
        or image.shape[2] != 3
    ):
        desc = (
            f"{image.dtype} {image.shape}"
            if isinstance(image, np.ndarray)
            else type(image).__name__
        )
        raise ValueError(f"expected an (H, W, 3) uint8 BGR image, got {desc}")
