"""Batched Kalman filters against filterpy (one track at a time) as the oracle."""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter

from stcmot.trackers.kalman import (
    XYAHKalmanFilter,
    XYSRKalmanFilter,
    xyah_to_xyxy,
    xysr_to_xyxy,
    xyxy_to_xyah,
    xyxy_to_xysr,
)


def _measurements(rng, n_tracks, n_steps):
    base = np.column_stack(
        [
            rng.uniform(50, 900, (n_tracks, 2)),
            rng.uniform(0.3, 3, n_tracks),
            rng.uniform(10, 200, n_tracks),
        ]
    )
    vel = np.column_stack(
        [rng.normal(0, 4, (n_tracks, 2)), np.zeros(n_tracks), rng.normal(0, 0.5, n_tracks)]
    )
    return [base + vel * k + rng.normal(0, 1, base.shape) * [2, 2, 0.01, 1] for k in range(n_steps)]


def test_xyah_filter_matches_filterpy():
    rng = np.random.default_rng(0)
    kf = XYAHKalmanFilter()
    zs = _measurements(rng, 6, 12)
    mean, cov = kf.initiate(zs[0])
    oracles = []
    for i in range(6):
        o = KalmanFilter(dim_x=8, dim_z=4)
        o.F, o.H = kf.F.copy(), kf.H.copy()
        o.x, o.P = mean[i].copy(), cov[i].copy()
        oracles.append(o)
    for k, z in enumerate(zs[1:]):
        q = kf.process_noise(mean)
        mean, cov = kf.predict(mean, cov)
        for i, o in enumerate(oracles):
            o.predict(Q=q[i])
        upd = np.arange(6) if k % 3 else np.array([0, 2, 5])  # some tracks miss a frame
        r = kf.measurement_noise(mean[upd])
        mean[upd], cov[upd] = kf.update(mean[upd], cov[upd], z[upd])
        for j, i in enumerate(upd):
            oracles[i].update(z[i], R=r[j])
        for i, o in enumerate(oracles):
            np.testing.assert_allclose(mean[i], o.x, rtol=1e-9, atol=1e-8)
            np.testing.assert_allclose(cov[i], o.P, rtol=1e-7, atol=1e-8)


def test_xyah_initiate_noise_is_height_scaled():
    kf = XYAHKalmanFilter()
    mean, cov = kf.initiate(np.array([[10.0, 20, 0.5, 40]]))
    std = np.sqrt(np.diag(cov[0]))
    np.testing.assert_allclose(std, [4, 4, 1e-2, 4, 2.5, 2.5, 1e-5, 2.5])  # 2/20 h, 10/160 h
    np.testing.assert_array_equal(mean[0], [10, 20, 0.5, 40, 0, 0, 0, 0])


def test_gating_distance_matches_explicit_mahalanobis():
    rng = np.random.default_rng(1)
    kf = XYAHKalmanFilter()
    mean, cov = kf.initiate(_measurements(rng, 4, 1)[0])
    mean, cov = kf.predict(mean, cov)
    z = _measurements(rng, 7, 1)[0]
    d = kf.gating_distance(mean, cov, z)
    pm, s = kf.project(mean, cov)
    for t in range(4):
        for n in range(7):
            e = z[n] - pm[t]
            assert np.isclose(d[t, n], e @ np.linalg.solve(s[t], e), rtol=1e-8)


def test_xysr_filter_matches_filterpy_sort_setup():
    rng = np.random.default_rng(2)
    kf = XYSRKalmanFilter()
    boxes = rng.uniform(0, 500, (5, 2))
    boxes = np.column_stack([boxes, boxes + rng.uniform(10, 100, (5, 2))])
    mean, cov = kf.initiate(xyxy_to_xysr(boxes))
    oracles = []
    for i in range(5):
        o = KalmanFilter(dim_x=7, dim_z=4)  # abewley/sort's set-up
        o.F, o.H = kf.F.copy(), kf.H.copy()
        o.R[2:, 2:] *= 10.0
        o.P[4:, 4:] *= 1000.0
        o.P *= 10.0
        o.Q[-1, -1] *= 0.01
        o.Q[4:, 4:] *= 0.01
        o.x[:4, 0] = xyxy_to_xysr(boxes[i : i + 1])[0]
        oracles.append(o)
        np.testing.assert_allclose(cov[i], o.P)
    for k in range(10):
        mean, cov = kf.predict(mean, cov)
        boxes = boxes + rng.normal(3, 2, boxes.shape)
        z = xyxy_to_xysr(boxes)
        upd = np.arange(5) if k % 4 else np.array([1, 3])
        mean[upd], cov[upd] = kf.update(mean[upd], cov[upd], z[upd])
        for i, o in enumerate(oracles):
            o.predict()
            if i in upd:
                o.update(z[i])
            np.testing.assert_allclose(mean[i], o.x[:, 0], rtol=1e-9, atol=1e-8)
            np.testing.assert_allclose(cov[i], o.P, rtol=1e-8, atol=1e-8)


def test_box_conversions_round_trip():
    b = np.array([[10.0, 20, 50, 100], [0, 0, 1, 3]])
    np.testing.assert_allclose(xyah_to_xyxy(xyxy_to_xyah(b)), b)
    np.testing.assert_allclose(xysr_to_xyxy(xyxy_to_xysr(b)), b)
    np.testing.assert_allclose(xyxy_to_xyah(b)[0], [30, 60, 0.5, 80])
    np.testing.assert_allclose(xyxy_to_xysr(b)[0], [30, 60, 3200, 0.5])


def test_xyah_update_of_coupled_states_matches_filterpy():
    """A rotated (camera-motion warped) state couples x and y: the general update path."""
    from stcmot.trackers.cmc import warp_states

    rng = np.random.default_rng(3)
    kf = XYAHKalmanFilter()
    zs = _measurements(rng, 5, 4)
    mean, cov = kf.initiate(zs[0])
    mean, cov = kf.predict(mean, cov)
    mean, cov = kf.update(mean, cov, zs[1])
    c, s = np.cos(0.2), np.sin(0.2)
    mean, cov = warp_states(mean, cov, np.array([[c, -s, 5.0], [s, c, -3.0]]), "xyah")
    assert np.abs(cov[:, 0, 1]).min() > 0  # coupled
    for z in zs[2:]:
        q = kf.process_noise(mean)
        oracles = []
        for i in range(5):
            o = KalmanFilter(dim_x=8, dim_z=4)
            o.F, o.H = kf.F.copy(), kf.H.copy()
            o.x, o.P = mean[i].copy(), cov[i].copy()
            o.predict(Q=q[i])
            oracles.append(o)
        mean, cov = kf.predict(mean, cov)
        r = kf.measurement_noise(mean)
        mean, cov = kf.update(mean, cov, z)
        for i, o in enumerate(oracles):
            o.update(z[i], R=r[i])
            np.testing.assert_allclose(mean[i], o.x, rtol=1e-9, atol=1e-8)
            np.testing.assert_allclose(cov[i], o.P, rtol=1e-7, atol=1e-8)


def test_xyah_update_block_form_equals_the_general_solve():
    """The per-block update of uncoupled states gives the general ``K = P H' S^-1`` result."""
    rng = np.random.default_rng(4)
    kf = XYAHKalmanFilter()
    zs = _measurements(rng, 7, 6)
    mean, cov = kf.initiate(zs[0])
    for z in zs[1:]:
        mean, cov = kf.predict(mean, cov)
        pm, s = kf.project(mean, cov)
        gain = np.linalg.solve(s, cov[:, :, :4].transpose(0, 2, 1)).transpose(0, 2, 1)
        want_mean = mean + np.einsum("tij,tj->ti", gain, z - pm)
        want_cov = cov - gain @ s @ gain.transpose(0, 2, 1)
        mean, cov = kf.update(mean, cov, z)
        np.testing.assert_allclose(mean, want_mean, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(cov, want_cov, rtol=1e-12, atol=1e-9)
