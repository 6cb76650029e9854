"""Tests of stcmot.data.letterbox: the letterbox matrix and image, the input layout."""

from __future__ import annotations

import numpy as np
import pytest

from stcmot.data.letterbox import BORDER_VALUE, letterbox, letterbox_matrix, to_tensor_layout

INPUT = (608, 1088)  # (h, w), the official input size


def apply(matrix, points):
    points = np.asarray(points, dtype=np.float64)
    return points @ matrix[:, :2].T + matrix[:, 2]


def test_letterbox_matrix_wide_image():
    # 1920x1080 into 1088x608: ratio = min(1088/1920, 608/1080) = 0.56296 -> 1081 x 608,
    # 7 px of padding split 3 left / 4 right.
    m = letterbox_matrix((1920, 1080), (1088, 608))
    assert m.shape == (2, 3) and m.dtype == np.float64
    np.testing.assert_allclose(
        apply(m, [[0, 0], [1920, 1080], [1920, 0]]), [[3, 0], [1084, 608], [1084, 0]]
    )


def test_letterbox_matrix_tall_image():
    # 1080x1920 into 1088x608: ratio = 608/1920 -> 342 x 608, 746 px padding split 373 / 373.
    m = letterbox_matrix((1080, 1920), (1088, 608))
    np.testing.assert_allclose(apply(m, [[0, 0], [1080, 1920]]), [[373, 0], [715, 608]])
    with pytest.raises(ValueError):
        letterbox_matrix((0, 10), (1088, 608))


def test_letterbox_image_pads_grey_and_keeps_content():
    img = np.full((1920, 1080, 3), 255, np.uint8)  # tall, all white
    out, m = letterbox(img, INPUT)
    assert out.shape == (608, 1088, 3) and out.dtype == np.uint8
    assert (out[:, :373] == BORDER_VALUE).all() and (out[:, 715:] == BORDER_VALUE).all()
    assert (out[:, 373:715] == 255).all()
    np.testing.assert_array_equal(m, letterbox_matrix((1080, 1920), (1088, 608)))


def test_to_tensor_layout_rgb_unit_range():
    img = np.zeros((4, 6, 3), np.uint8)
    img[..., 0] = 255  # blue in BGR
    img[..., 2] = 51  # red
    t = to_tensor_layout(img)
    assert t.shape == (3, 4, 6) and t.dtype == np.float32 and t.flags.c_contiguous
    np.testing.assert_allclose(t[0], 0.2)  # R
    np.testing.assert_allclose(t[1], 0.0)
    np.testing.assert_allclose(t[2], 1.0)  # B
