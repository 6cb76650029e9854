"""Tests of stcmot.data.transforms: pair-consistent augmentation, HSV, crop windows."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from stcmot.data.letterbox import BORDER_VALUE, letterbox, letterbox_matrix
from stcmot.data.transforms import (
    AugmentConfig,
    AugmentParams,
    augment_frame,
    augment_pair,
    check_crop,
    hsv_jitter,
    output_size,
    transform_boxes,
)

INPUT = (608, 1088)  # (h, w), the official input size
NO_AUG = AugmentConfig(hsv=None, degrees=0, translate=0, scale=(1, 1), shear=0, flip=0)


def apply(matrix, points):
    points = np.asarray(points, dtype=np.float64)
    return points @ matrix[:, :2].T + matrix[:, 2]


def iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def bright_box(image, threshold=200):
    """Enclosing xyxy box (pixel edges) of the pixels brighter than threshold."""
    ys, xs = np.nonzero(image.min(axis=2) > threshold)
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], dtype=np.float64)


def white_rect_image(w=1920, h=1080, box=(600, 300, 1000, 700)):
    img = np.full((h, w, 3), 30, np.uint8)
    x1, y1, x2, y2 = box
    img[y1:y2, x1:x2] = 255
    return img, np.array([box], np.float32)


# ---------------------------------------------------------------------------------------------
# augmentation off: the letterbox only
# ---------------------------------------------------------------------------------------------


def test_disabled_config_is_letterbox_only():
    img = np.zeros((1080, 1920, 3), np.uint8)
    boxes = np.array([[100, 200, 300, 400], [1900, 1000, 1950, 1100]], np.float32)
    ignore = np.array([[-100, -100, -10, -10], [0, 0, 50, 50]], np.float32)
    pair = augment_pair(
        (img, img), (boxes, boxes[:1]), (ignore, ignore), INPUT, AugmentConfig(enabled=False)
    )
    m = letterbox_matrix((1920, 1080), (1088, 608))
    s = 1081 / 1920  # x scale; y scale is 608 / 1080
    for frame in pair:
        np.testing.assert_array_equal(frame.matrix, m)
        np.testing.assert_array_equal(frame.image, letterbox(img, INPUT)[0])
        assert frame.params == AugmentParams()
    prev, cur = pair
    # Hand-mapped: x' = x * 1081/1920 + 3, y' = y * 608/1080; the second box is clipped.
    expected = [
        [100 * s + 3, 200 * 608 / 1080, 300 * s + 3, 400 * 608 / 1080],
        [1900 * s + 3, 1000 * 608 / 1080, 1084, 608],
    ]
    np.testing.assert_allclose(prev.boxes, expected, rtol=1e-6)
    np.testing.assert_array_equal(prev.keep, [True, True])
    np.testing.assert_allclose(cur.boxes, expected[:1], rtol=1e-6)
    np.testing.assert_array_equal(prev.ignore_keep, [False, True])
    np.testing.assert_allclose(prev.ignore, [[3, 0, 50 * s + 3, 50 * 608 / 1080]], rtol=1e-6)


def test_identity_augmentation_maps_boxes_exactly_by_letterbox():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (1080, 1920, 3), dtype=np.uint8)
    boxes = np.array([[100, 200, 300, 400], [10.5, 20.25, 60.75, 90]], np.float32)
    pair = augment_pair((img, img), (boxes, boxes), None, INPUT, NO_AUG, rng)
    m = letterbox_matrix((1920, 1080), (1088, 608))
    np.testing.assert_allclose(pair.cur.boxes, transform_boxes(boxes, m), rtol=1e-6)
    np.testing.assert_array_equal(pair.cur.image, letterbox(img, INPUT)[0])


# ---------------------------------------------------------------------------------------------
# random draws
# ---------------------------------------------------------------------------------------------


def test_pair_consistent_draw_shares_matrix_and_independent_does_not():
    img, boxes = white_rect_image()
    shared = augment_pair(
        (img, img), (boxes, boxes), None, INPUT, AugmentConfig(), np.random.default_rng(1)
    )
    np.testing.assert_array_equal(shared.prev.matrix, shared.cur.matrix)
    assert shared.prev.params == shared.cur.params
    np.testing.assert_array_equal(shared.prev.image, shared.cur.image)

    indep = augment_pair(
        (img, img),
        (boxes, boxes),
        None,
        INPUT,
        AugmentConfig(pair_consistent=False),
        np.random.default_rng(1),
    )
    assert indep.prev.params != indep.cur.params
    assert np.abs(indep.prev.matrix - indep.cur.matrix).max() > 1e-3
    # The first frame's draw is the same in both modes (same stream).
    assert indep.prev.params == shared.prev.params


def test_same_seed_is_deterministic():
    img, boxes = white_rect_image()
    a = augment_pair(
        (img, img),
        (boxes, boxes),
        None,
        INPUT,
        AugmentConfig(pair_consistent=False),
        np.random.default_rng(7),
    )
    b = augment_pair(
        (img, img),
        (boxes, boxes),
        None,
        INPUT,
        AugmentConfig(pair_consistent=False),
        np.random.default_rng(7),
    )
    for fa, fb in zip(a, b, strict=True):
        np.testing.assert_array_equal(fa.image, fb.image)
        np.testing.assert_array_equal(fa.boxes, fb.boxes)
        np.testing.assert_array_equal(fa.matrix, fb.matrix)


def test_enabled_config_needs_rng():
    img, boxes = white_rect_image()
    with pytest.raises(ValueError, match="rng"):
        augment_pair((img, img), (boxes, boxes), None, INPUT, AugmentConfig())


# ---------------------------------------------------------------------------------------------
# geometry: image and boxes agree
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "params",
    [
        AugmentParams(angle=5.0),
        AugmentParams(shear=(2.0, -2.0)),
        AugmentParams(flip=True),
        AugmentParams(angle=-4.0, scale=0.6, translate=(80.0, -40.0), shear=(-2.0, 1.5), flip=True),
    ],
)
def test_warped_bright_region_matches_warped_box(params):
    img, boxes = white_rect_image()
    frame = augment_frame(img, boxes, None, INPUT, params, AugmentConfig())
    assert frame.keep.tolist() == [True]
    assert iou(bright_box(frame.image), frame.boxes[0]) > 0.95


def test_random_draws_keep_image_and_boxes_together():
    img, boxes = white_rect_image()
    for seed in range(5):
        frame = augment_pair(
            (img, img),
            (boxes, boxes),
            None,
            INPUT,
            AugmentConfig(hsv=None),
            np.random.default_rng(seed),
        ).cur
        assert iou(bright_box(frame.image), frame.boxes[0]) > 0.9


def test_sub_pixel_agreement_under_pure_scaling():
    # Half-pixel convention: the white mass of a downscaled rectangle equals the mapped box area.
    img = np.zeros((1080, 1920, 3), np.uint8)
    img[301:777, 433:1101] = 255  # box (433, 301, 1101, 777)
    frame = augment_frame(
        img,
        np.array([[433, 301, 1101, 777]]),
        None,
        INPUT,
        AugmentParams(scale=0.7),
        AugmentConfig(),
    )
    x1, y1, x2, y2 = frame.boxes[0]
    window = np.s_[int(y1) - 5 : int(y2) + 5, int(x1) - 5 : int(x2) + 5]  # black around the box
    wgt = frame.image[..., 0][window].astype(np.float64)
    assert abs(wgt.sum() / 255 / ((x2 - x1) * (y2 - y1)) - 1) < 0.01
    # Its intensity centroid is the box centre to a tenth of a pixel.
    ys, xs = np.mgrid[0:608, 0:1088][(slice(None), *window)] + 0.5
    assert abs((xs * wgt).sum() / wgt.sum() - (x1 + x2) / 2) < 0.1
    assert abs((ys * wgt).sum() / wgt.sum() - (y1 + y2) / 2) < 0.1


def test_boxes_leaving_the_image_are_dropped():
    img = np.zeros((1080, 1920, 3), np.uint8)
    boxes = np.array(
        [
            [100, 100, 300, 300],  # stays
            [1800, 500, 1900, 600],  # pushed out on the right by the shift
            [400, 400, 402, 600],  # 2 px wide: below min_size after the letterbox
            [1740, 500, 1910, 600],  # 5.3 of 95.7 px still inside: visible fraction < 0.1
        ],
        np.float32,
    )
    ignore = np.array([[1000, 0, 1910, 100], [1850, 0, 1900, 50]], np.float32)
    frame = augment_frame(
        img, boxes, ignore, INPUT, AugmentParams(translate=(100.0, 0.0)), AugmentConfig()
    )
    np.testing.assert_array_equal(frame.keep, [True, False, False, False])
    assert frame.boxes.shape == (1, 4) and frame.boxes.dtype == np.float32
    m = frame.matrix
    np.testing.assert_allclose(frame.boxes[0], transform_boxes(boxes[:1], m)[0], rtol=1e-6)
    # Ignore regions survive while any part is inside, clipped to the image.
    np.testing.assert_array_equal(frame.ignore_keep, [True, False])
    np.testing.assert_allclose(frame.ignore[0, 2], 1088)


def test_tall_thin_boxes_dropped_by_aspect():
    img = np.zeros((608, 1088, 3), np.uint8)  # letterbox is the identity
    boxes = np.array([[100, 100, 110, 250], [200, 100, 250, 150]], np.float32)  # aspect 15 and 1
    frame = augment_frame(img, boxes, None, INPUT, AugmentParams(flip=True), AugmentConfig())
    np.testing.assert_array_equal(frame.keep, [False, True])
    np.testing.assert_allclose(frame.boxes, [[1088 - 250, 100, 1088 - 200, 150]])


# ---------------------------------------------------------------------------------------------
# colour
# ---------------------------------------------------------------------------------------------


def test_hsv_jitter_scales_s_and_v_not_hue():
    ys, xs = np.mgrid[0:200, 0:360]
    hsv = np.stack([(xs // 2) % 180, 40 + ys, np.full_like(xs, 150)], axis=-1).astype(np.uint8)
    img = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    before = cv2.cvtColor(img, cv2.COLOR_BGR2HSV).astype(np.float64)
    after = cv2.cvtColor(hsv_jitter(img, 0.7, 1.3), cv2.COLOR_BGR2HSV).astype(np.float64)
    dh = np.abs(after[..., 0] - before[..., 0])
    dh = np.minimum(dh, 180 - dh)  # OpenCV hue is circular in [0, 180)
    assert dh.max() <= 1  # quantisation of the uint8 round trip only
    assert after[..., 1].mean() / before[..., 1].mean() == pytest.approx(0.7, abs=0.01)
    assert after[..., 2].mean() / before[..., 2].mean() == pytest.approx(1.3, abs=0.01)


def test_value_jitter_keeps_padding_grey():
    img = np.full((1080, 1920, 3), 200, np.uint8)
    for value in (0.5, 0.77, 1.5):
        frame = augment_frame(
            img,
            np.zeros((0, 4)),
            None,
            INPUT,
            AugmentParams(value=value, scale=0.5),
            AugmentConfig(),
        )
        assert abs(int(frame.image[0, 0, 0]) - BORDER_VALUE) <= 1
        assert frame.image[304, 544, 0] == min(255, int(200 * value))


# ---------------------------------------------------------------------------------------------
# training windows (crop)
# ---------------------------------------------------------------------------------------------


def test_crop_is_a_window_of_the_full_augmented_input():
    # Same draw with and without the window: the window is the full input shifted by the
    # corner, pixels and boxes alike, at the same scale.
    img, boxes = white_rect_image()
    full_cfg = AugmentConfig(hsv=None)
    crop_cfg = AugmentConfig(hsv=None, crop=(320, 512))
    params = AugmentParams(angle=3.0, scale=0.9, translate=(20.0, -10.0), crop=(300, 100))
    full = augment_frame(img, boxes, None, INPUT, replace(params, crop=(0, 0)), full_cfg)
    win = augment_frame(img, boxes, None, INPUT, params, crop_cfg)
    assert win.image.shape == (320, 512, 3)
    np.testing.assert_array_equal(win.image, full.image[100:420, 300:812])
    np.testing.assert_allclose(win.matrix[:, 2], full.matrix[:, 2] - [300, 100])
    # The white rectangle (about 470..760 x 170..400 in the full input) is cut by the window.
    np.testing.assert_allclose(
        win.boxes, np.clip(full.boxes - [300, 100, 300, 100], 0, [512, 320, 512, 320]), atol=1e-4
    )
    assert iou(bright_box(win.image), win.boxes[0]) > 0.95


def test_crop_corner_is_drawn_inside_the_input_and_shared_by_the_pair():
    img, boxes = white_rect_image()
    cfg = AugmentConfig(crop=(192, 320))
    corners = []
    for seed in range(30):
        pair = augment_pair(
            (img, img), (boxes, boxes), None, INPUT, cfg, np.random.default_rng(seed)
        )
        assert pair.prev.params.crop == pair.cur.params.crop
        x0, y0 = pair.cur.params.crop
        assert 0 <= x0 <= 1088 - 320 and 0 <= y0 <= 608 - 192
        assert pair.cur.image.shape == (192, 320, 3)
        corners.append((x0, y0))
    assert len(set(corners)) > 25  # drawn, not fixed
    # Without a window the draw stream is unchanged (9 uniforms) and the corner stays (0, 0).
    plain = augment_pair(
        (img, img), (boxes, boxes), None, INPUT, AugmentConfig(), np.random.default_rng(0)
    )
    assert plain.cur.params.crop == (0, 0) and plain.cur.image.shape == (608, 1088, 3)


def test_crop_applies_to_training_only_and_is_checked():
    assert output_size(AugmentConfig(crop=(192, 320)), INPUT) == (192, 320)
    assert output_size(AugmentConfig(crop=(192, 320), enabled=False), INPUT) == INPUT
    img, boxes = white_rect_image()
    val = augment_pair(
        (img, img), (boxes, boxes), None, INPUT, AugmentConfig(crop=(192, 320), enabled=False)
    )
    assert val.cur.image.shape == (608, 1088, 3)
    with pytest.raises(ValueError, match="larger than the input"):
        check_crop((640, 320), INPUT)
    with pytest.raises(ValueError, match="positive integers"):
        check_crop((0, 320), INPUT)
