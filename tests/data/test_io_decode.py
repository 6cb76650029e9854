"""Reduced-size decoding (``stcmot.data.io.read_image(path, reduce=r)``): the decoded frame,
the lossless-reduction rule, and that boxes and training targets come out unchanged when the
boxes are divided by r."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stcmot.data.io import decode_reduction, read_image
from stcmot.data.targets import build_targets
from stcmot.data.transforms import AugmentConfig, AugmentParams, augment_frame, sample_params
from stcmot.errors import DataError


def scene(width: int, height: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A smooth BGR frame with bright rectangles and their (N, 4) xyxy boxes."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width, 3), np.uint8)
    img[:] = np.linspace(40, 160, width, dtype=np.uint8)[None, :, None]
    boxes = []
    for _ in range(25):
        w, h = rng.integers(12, 60, 2)
        x, y = rng.integers(0, width - w), rng.integers(0, height - h)
        cv2.rectangle(
            img, (int(x), int(y)), (int(x + w), int(y + h)), rng.integers(0, 256, 3).tolist(), -1
        )
        boxes.append([x, y, x + w, y + h])
    return cv2.GaussianBlur(img, (3, 3), 0), np.asarray(boxes, np.float64)


@pytest.fixture
def jpeg(tmp_path):
    img, boxes = scene(640, 384)
    path = tmp_path / "0000001.jpg"
    assert cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    return path, img, boxes


def test_full_decode_is_opencv_imread(jpeg):
    path, _, _ = jpeg
    np.testing.assert_array_equal(read_image(path), cv2.imread(str(path)))


@pytest.mark.parametrize("r", [2, 4, 8])
def test_reduced_jpeg_is_the_block_average(jpeg, r):
    path, _, _ = jpeg
    full = read_image(path)
    small = read_image(path, reduce=r)
    assert small.shape == (384 // r, 640 // r, 3) and small.dtype == np.uint8
    area = cv2.resize(full, (640 // r, 384 // r), interpolation=cv2.INTER_AREA)
    # libjpeg's scaled IDCT against an r x r box average of the full decode: same picture
    assert np.abs(small.astype(int) - area).mean() < 1.0


def test_reduced_png_and_grey_jpeg(tmp_path):
    img, _ = scene(320, 192)
    png = tmp_path / "f.png"
    grey = tmp_path / "g.jpg"
    cv2.imwrite(str(png), img)
    cv2.imwrite(str(grey), img[:, :, 0])
    assert read_image(png, reduce=2).shape == (96, 160, 3)
    assert read_image(grey, reduce=4).shape == (48, 80, 3)  # grey becomes BGR


def test_read_errors(tmp_path):
    with pytest.raises(DataError, match="missing"):
        read_image(tmp_path / "nope.jpg")
    (tmp_path / "empty.jpg").write_bytes(b"")
    with pytest.raises(DataError, match="empty"):
        read_image(tmp_path / "empty.jpg")
    (tmp_path / "bad.jpg").write_bytes(b"not a jpeg at all")
    with pytest.raises(DataError, match="cannot decode"):
        read_image(tmp_path / "bad.jpg", reduce=2)
    with pytest.raises(ValueError, match="reduce"):
        read_image(tmp_path / "bad.jpg", reduce=3)


@pytest.mark.parametrize(
    ("size", "magnification", "expected"),
    [
        ((2000, 1500), 0.405, 2),  # 2000x1500 letterboxed to 608x1088
        ((1920, 1080), 0.563, 1),  # 1920x1080 to 608x1088: a half-size decode would upsample
        ((1920, 1080), 0.25, 4),
        ((1920, 1080), 0.1, 8),
        ((1000, 750), 0.2, 2),  # 750 is not a multiple of 4: boxes would not map exactly
        ((1365, 768), 0.3, 1),  # odd width
        ((640, 384), 1.2, 1),  # magnified: never reduce
        ((640, 384), 0.5, 2),  # exactly one output pixel per decoded pixel is allowed
    ],
)
def test_decode_reduction(size, magnification, expected):
    assert decode_reduction(size, magnification) == expected


def targets_of(frame, n_classes=2):
    k = int(frame.keep.sum())
    return build_targets(
        frame.boxes,
        np.arange(k) % n_classes,
        np.arange(k),
        frame.ignore,
        num_classes=n_classes,
        input_size=frame.image.shape[:2],
        max_objects=64,
    )


def assert_same_frame(a, b):
    np.testing.assert_array_equal(a.keep, b.keep)
    np.testing.assert_allclose(a.boxes, b.boxes, atol=1e-3)
    np.testing.assert_allclose(a.ignore, b.ignore, atol=1e-3)
    ta, tb = targets_of(a), targets_of(b)
    for key in ("ind", "mask", "ids", "cls", "index"):
        np.testing.assert_array_equal(getattr(ta, key), getattr(tb, key), err_msg=key)
    for key in ("hm", "wh", "reg", "ignore"):
        np.testing.assert_allclose(getattr(ta, key), getattr(tb, key), atol=1e-3, err_msg=key)


@pytest.mark.parametrize("r", [2, 4])
def test_letterbox_boxes_and_targets_unchanged(jpeg, r):
    """Validation / inference path (letterbox only): 640x384 to 96x160 is a 1/4 shrink."""
    path, _, boxes = jpeg
    ignore = boxes[:2] + [5, 5, -5, -5]
    cfg = AugmentConfig(enabled=False)
    full = augment_frame(read_image(path), boxes, ignore, (96, 160), AugmentParams(), cfg)
    small = augment_frame(
        read_image(path, reduce=r), boxes / r, ignore / r, (96, 160), AugmentParams(), cfg
    )
    assert decode_reduction((640, 384), full.matrix[0, 0]) == 4
    np.testing.assert_allclose(small.matrix[:, :2], full.matrix[:, :2] * r)
    assert_same_frame(full, small)
    # the pictures agree too (the reduced decode averages blocks, as the area resize does)
    assert np.abs(full.image.astype(int) - small.image).mean() < 2.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_augmented_boxes_and_targets_unchanged(jpeg, seed):
    """Training path: the drawn zoom and affine, then the largest lossless reduction."""
    path, _, boxes = jpeg
    cfg = AugmentConfig()
    input_size = (128, 224)
    params = sample_params(cfg, input_size, np.random.default_rng(seed))
    full = augment_frame(read_image(path), boxes, None, input_size, params, cfg)
    # how wide one original pixel becomes: the largest singular value of the composed warp
    magnification = float(np.linalg.svd(full.matrix[:, :2], compute_uv=False)[0])
    r = decode_reduction((640, 384), magnification)
    assert r >= 2  # 640x384 -> 128x224 shrinks by about 0.35 before the zoom
    small = augment_frame(read_image(path, reduce=r), boxes / r, None, input_size, params, cfg)
    assert_same_frame(full, small)
    assert np.abs(full.image.astype(int) - small.image).mean() < 2.0
