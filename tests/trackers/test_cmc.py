"""Camera motion compensation: affine estimation on synthetic images, state warping, and a
tracker that survives camera jumps only with CMC."""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from stcmot.trackers import build  # noqa: E402
from stcmot.trackers.cmc import CameraMotion, warp_states  # noqa: E402
from stcmot.trackers.kalman import XYAHKalmanFilter, xyah_to_xyxy, xyxy_to_xyah  # noqa: E402


def _texture(h=480, w=640, seed=0):
    rng = np.random.default_rng(seed)
    img = rng.uniform(0, 255, (h // 8, w // 8)).astype(np.float32)
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC)
    img += rng.normal(0, 20, (h, w)).astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), 1.5)
    return cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def _affine(angle_deg, tx, ty, centre=(320, 240)):
    a = cv2.getRotationMatrix2D(centre, angle_deg, 1.0)
    a[:, 2] += (tx, ty)
    return a


@pytest.mark.parametrize("method", ["sparse", "ecc"])
def test_estimates_known_affine(method):
    img = _texture()
    a = _affine(2.0, 12.3, -7.5)
    moved = cv2.warpAffine(img, a, (640, 480), borderMode=cv2.BORDER_REFLECT)
    cmc = CameraMotion(method)
    np.testing.assert_allclose(cmc.estimate(img), np.eye(2, 3))  # first frame: identity
    est = cmc.estimate(moved)
    assert cmc.last_ok
    np.testing.assert_allclose(est[:, :2], a[:, :2], atol=0.01)
    # compare where the estimate sends a few points, in pixels
    pts = np.array([[100.0, 100, 1], [500, 400, 1], [320, 240, 1]])
    np.testing.assert_allclose(pts @ est.T, pts @ a.T, atol=1.0)


def test_warp_states_moves_boxes_and_velocity():
    kf = XYAHKalmanFilter()
    box = np.array([[100.0, 100, 140, 180]])
    mean, cov = kf.initiate(xyxy_to_xyah(box))
    mean[0, 4:6] = [3.0, 0.0]
    a = np.array([[0.0, -2, 10], [2, 0, 20]])  # rotate 90 deg, scale 2, shift
    m2, c2 = warp_states(mean, cov, a, "xyah")
    np.testing.assert_allclose(m2[0, :2], a[:, :2] @ mean[0, :2] + a[:, 2])
    np.testing.assert_allclose(m2[0, 4:6], [0, 6])
    assert m2[0, 3] == pytest.approx(160) and m2[0, 2] == pytest.approx(0.5)
    assert c2[0, 0, 0] == pytest.approx(4 * cov[0, 1, 1]) and np.allclose(c2, c2.transpose(0, 2, 1))
    shift = np.array([[1.0, 0, 5], [0, 1, -3]])
    m3, c3 = warp_states(mean, cov, shift, "xyah")
    np.testing.assert_allclose(xyah_to_xyxy(m3), box + [5, -3, 5, -3])
    np.testing.assert_allclose(c3, cov)


def _shaky_video(n=30, seed=0):
    """Static objects seen by a camera that jumps by up to 40 px between frames."""
    rng = np.random.default_rng(seed)
    world = _texture(900, 1200, seed)
    objects = np.array(
        [
            [300.0, 300, 330, 330],
            [500, 420, 530, 450],
            [700, 350, 730, 380],
            [420, 600, 450, 630],
            [800, 550, 830, 580],
        ]
    )
    offset = np.array([200.0, 150.0])
    frames, dets = [], []
    for f in range(n):
        if f > 3:
            offset = offset + rng.choice([-1, 1], 2) * rng.uniform(25, 40, 2)
        ox, oy = np.round(offset).astype(int)
        frames.append(world[oy : oy + 480, ox : ox + 640].copy())
        b = objects - [ox, oy, ox, oy]
        dets.append(np.column_stack([b, np.full(len(b), 0.9), np.zeros(len(b))]))
    return frames, dets


@pytest.mark.parametrize("name,kwargs", [("bytetrack", {"mode": "iou"}), ("sort", {"max_age": 3})])
def test_camera_jumps_break_tracking_without_cmc_only(name, kwargs):
    frames, dets = _shaky_video()
    reported, created = {}, {}
    for cmc in ("none", "sparse"):
        t = build(name, cmc=cmc, **kwargs)
        reported[cmc] = [t.update(d, img).ids.tolist() for img, d in zip(frames, dets, strict=True)]
        created[cmc] = t._next_id - 1
    assert all(ids == [1, 2, 3, 4, 5] for ids in reported["sparse"])  # every object, every frame
    assert created["sparse"] == 5
    # IoU-only tracking loses the objects at each jump and keeps starting new tracks
    assert sum(map(len, reported["none"])) < 0.5 * sum(map(len, reported["sparse"]))
    assert created["none"] > 15


def test_cmc_needs_frame():
    from stcmot.errors import StcmotError

    t = build("bytetrack", mode="iou", cmc="sparse")
    with pytest.raises(StcmotError, match="frame"):
        t.update(np.array([[0, 0, 10, 10, 0.9, 0]]))
    with pytest.raises(StcmotError, match="cmc"):
        build("sort", cmc="orb")
