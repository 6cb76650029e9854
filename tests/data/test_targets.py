"""Tests of stcmot.data.targets: CenterNet heatmaps, slots, ignore map, max-objects guard."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from stcmot.data.targets import (
    TooManyObjectsWarning,
    build_targets,
    gaussian_radius,
    gaussian_window,
    ignore_map,
)

INPUT = (608, 1088)  # (h, w) -> output map 152 x 272


def targets(boxes, classes=None, ids=None, ignore=None, **kw):
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    n = len(boxes)
    classes = np.zeros(n, np.int64) if classes is None else classes
    ids = np.arange(n) if ids is None else ids
    kw.setdefault("num_classes", 3)
    return build_targets(boxes, classes, ids, ignore, input_size=INPUT, **kw)


def test_gaussian_radius_matches_hand_computed_values():
    # o = 0.7, case k solves a r^2 + b r + c with r = (-b + sqrt(b^2 - 4ac)) / 2 (CenterNet).
    # h = w = 10: r1 = (20 + sqrt(400 - 4 * 17.647)) / 2 = 19.075; r2 = (40 + sqrt(1120)) / 2
    # = 36.733; r3 = (-28 + sqrt(784 + 336)) / 2 = 2.7332 -> min 2.7332.
    # h = 4, w = 20: r1 = (24 + sqrt(576 - 56.47)) / 2 = 23.397; r2 = (48 + sqrt(1920)) / 2
    # = 45.909; r3 = (-33.6 + sqrt(1128.96 + 268.8)) / 2 = 1.8933 -> min 1.8933.
    np.testing.assert_allclose(gaussian_radius([10, 4], [10, 20], 0.7), [2.7332, 1.8933], atol=1e-4)
    assert gaussian_radius(4, 20) == pytest.approx(gaussian_radius(20, 4))


def test_gaussian_window_sigma_and_peak():
    g = gaussian_window(2)  # diameter 5, sigma 5/6
    assert g.shape == (5, 5) and g[2, 2] == 1.0
    assert g[2, 3] == pytest.approx(math.exp(-1 / (2 * (5 / 6) ** 2)))
    assert g[0, 0] == pytest.approx(math.exp(-8 / (2 * (5 / 6) ** 2)))
    np.testing.assert_array_equal(gaussian_window(0), [[1.0]])


def test_peak_size_offset_index_of_a_known_box():
    # Input box (41, 82, 83, 121) -> map (10.25, 20.5, 20.75, 30.25): centre (15.5, 25.375),
    # size 10.5 x 9.75; radius = int(gaussian_radius(ceil 10, ceil 11)) = 2.
    t = targets([[41, 82, 83, 121]], classes=np.array([2]), ids=np.array([7]))
    assert t.hm.shape == (3, 152, 272) and t.hm.dtype == np.float32
    assert t.hm[2, 25, 15] == 1.0 and t.hm.max() == 1.0
    assert not t.hm[:2].any()
    assert np.count_nonzero(t.hm[2]) == 25  # the full 5 x 5 window
    assert t.hm[2, 25, 16] == pytest.approx(math.exp(-1 / (2 * (5 / 6) ** 2)), rel=1e-6)
    assert int(gaussian_radius(10, 11)) == 2
    np.testing.assert_allclose(t.wh[0], [10.5, 9.75])
    np.testing.assert_allclose(t.reg[0], [0.5, 0.375])
    assert t.ind[0] == 25 * 272 + 15
    assert t.mask.tolist()[:2] == [1, 0] and t.mask.dtype == np.uint8
    assert t.ids[0] == 7 and t.ids[1] == -1
    assert t.cls[0] == 2 and t.cls[1] == -1
    assert t.index[0] == 0
    assert t.wh.shape == (200, 2) and t.ind.dtype == np.int64
    assert t.num_objects == 1 and not t.truncated


def test_centre_clipped_and_gaussian_cut_at_the_border():
    t = targets([[1060, 580, 1080, 600]])  # centre (1070, 590) -> map (267.5, 147.5)
    assert t.hm[0, 147, 267] == 1.0 and t.ind[0] == 147 * 272 + 267
    np.testing.assert_allclose(t.reg[0], [0.5, 0.5])
    # Official: the centre is clipped to W - 1 and H - 1, so a centre inside the last pixel
    # loses its offset: (271.25, 151.25) -> (271, 151), reg 0.
    t = targets([[1070, 590, 1100, 620]])
    assert t.hm[0, 151, 271] == 1.0
    assert t.ind[0] == 151 * 272 + 271
    np.testing.assert_allclose(t.reg[0], [0.0, 0.0])
    # 7.5 x 7.5 map box: radius int(2.19) = 2; only the 3 x 3 quarter of the 5 x 5 window fits.
    assert np.count_nonzero(t.hm[0]) == 9
    t = targets([[1090, 100, 1200, 140]])  # centre outside: clipped to x = 271 exactly
    assert t.ind[0] == 30 * 272 + 271 and t.reg[0, 0] == 0.0


def test_overlapping_gaussians_merge_by_max_and_same_pixel_keeps_both_slots():
    t = targets([[40, 80, 80, 120], [41, 81, 79, 119], [60, 80, 100, 120]], ids=np.array([3, 4, 5]))
    assert t.ind[0] == t.ind[1]  # same centre pixel: both keep a slot
    assert t.mask.sum() == 3 and t.ids[:3].tolist() == [3, 4, 5]
    single = targets([[40, 80, 80, 120]]).hm
    other = targets([[60, 80, 100, 120]]).hm
    np.testing.assert_array_equal(t.hm, np.maximum(single, other))


def test_degenerate_boxes_skipped():
    t = targets([[10, 10, 10, 50], [10, 10, 50, 5], [100, 100, 140, 140]], ids=np.array([1, 2, 3]))
    assert t.num_objects == 1 and t.mask.sum() == 1
    assert t.ids[0] == 3 and t.index[0] == 2
    assert np.count_nonzero(t.hm == 1.0) == 1


def test_too_many_objects_warns_once_and_keeps_largest():
    sizes = [8, 40, 12, 32, 20]  # squares at distinct places; the three largest: 40, 32, 20
    boxes = [[100 * i, 100, 100 * i + s, 100 + s] for i, s in enumerate(sizes)]
    with pytest.warns(TooManyObjectsWarning, match="data.max_objects") as record:
        t = targets(boxes, ids=np.array([10, 11, 12, 13, 14]), max_objects=3)
    assert len(record) == 1
    assert "5 objects" in str(record[0].message)
    assert t.truncated and t.num_objects == 5
    assert t.mask.tolist() == [1, 1, 1]
    assert t.index.tolist() == [1, 3, 4]  # input order among the kept
    assert t.ids.tolist() == [11, 13, 14]
    np.testing.assert_allclose(t.wh[:, 0], [10, 8, 5])
    assert np.count_nonzero(t.hm == 1.0) == 5  # every object keeps its heatmap peak


def test_ignore_map_covers_scaled_box():
    # (40, 80, 81, 120) / 4 = (10, 20, 20.25, 30): columns 10..20, rows 20..29.
    t = targets(np.zeros((0, 4)), ignore=np.array([[40, 80, 81, 120]]))
    expected = np.zeros((152, 272), np.float32)
    expected[20:30, 10:21] = 1
    np.testing.assert_array_equal(t.ignore, expected)
    # Overlapping, partly outside and empty regions.
    m = ignore_map(
        np.array([[0, 0, 8, 8], [4, 4, 12, 12], [-40, 590, 20, 700], [50, 50, 50, 60]]),
        (152, 272),
        4,
    )
    want = np.zeros((152, 272), np.float32)
    want[0:2, 0:2] = 1
    want[1:3, 1:3] = 1
    want[147:152, 0:5] = 1
    np.testing.assert_array_equal(m, want)


def test_empty_frame_gives_zero_maps_without_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t = build_targets(np.zeros((0, 4)), [], [], None, num_classes=10, input_size=INPUT)
    assert t.hm.shape == (10, 152, 272) and not t.hm.any()
    assert not t.ignore.any() and t.ignore.shape == (152, 272)
    assert not t.mask.any() and (t.ids == -1).all()
    assert t.num_objects == 0 and not t.truncated


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="class"):
        targets([[0, 0, 10, 10]], classes=np.array([3]))
    with pytest.raises(ValueError, match="same length"):
        targets([[0, 0, 10, 10]], ids=np.array([1, 2]))


def test_vectorized_drawing_equals_per_object_paste():
    rng = np.random.default_rng(0)
    xy = rng.random((60, 2)) * [1088, 608]
    boxes = np.concatenate([xy, xy + rng.random((60, 2)) * 300 + 1], axis=1)  # some cross edges
    classes = rng.integers(0, 3, 60)
    t = targets(boxes, classes=classes)
    ref = np.zeros((3, 152, 272), np.float32)
    for (x1, y1, x2, y2), c in zip(boxes / 4, classes, strict=True):
        cx, cy = int(min((x1 + x2) / 2, 271)), int(min((y1 + y2) / 2, 151))
        r = int(gaussian_radius(math.ceil(y2 - y1), math.ceil(x2 - x1)))
        g = gaussian_window(r)
        top, left = min(cy, r), min(cx, r)
        bottom, right = min(152 - cy, r + 1), min(272 - cx, r + 1)
        window = ref[c, cy - top : cy + bottom, cx - left : cx + right]
        np.maximum(window, g[r - top : r + bottom, r - left : r + right], out=window)
    np.testing.assert_array_equal(t.hm, ref)


def test_min_radius_widens_the_peak_of_tiny_objects_only():
    # a 1 x 2.5-cell pedestrian (4 x 10 input pixels): CenterNet radius int(0.66) = 0
    tiny = [[400, 200, 404, 210]]
    assert int(gaussian_radius(3, 1)) == 0  # ceil(2.5) x ceil(1) cells
    assert np.count_nonzero(targets(tiny).hm) == 1
    t = targets(tiny, min_radius=1)
    assert np.count_nonzero(t.hm[0]) == 9  # a 3 x 3 window around the centre cell
    assert t.hm[0, 51, 100] == 1.0
    assert t.hm[0, 51, 101] == pytest.approx(math.exp(-1 / (2 * 0.5**2)), rel=1e-6)  # sigma 3/6
    # a box whose own radius (2) is larger keeps it
    big = [[41, 82, 83, 121]]
    np.testing.assert_array_equal(targets(big, min_radius=1).hm, targets(big).hm)


def test_lower_min_overlap_widens_the_peaks_of_every_size():
    # o = 0.5 against 0.7 for a 10 x 10-cell box: case 3 r = (-20 + sqrt(400 + 400)) / 2 = 4.14
    # against 2.73, so the radius goes from 2 to 4 (a 9 x 9 window instead of 5 x 5)
    assert gaussian_radius(10, 10, 0.5) == pytest.approx((-20 + math.sqrt(800)) / 2)
    box = [[400, 200, 440, 240]]  # 10 x 10 output cells
    assert np.count_nonzero(targets(box).hm) == 5 * 5
    assert np.count_nonzero(targets(box, min_overlap=0.5).hm) == 9 * 9
