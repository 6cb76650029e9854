"""Constant-velocity Kalman filters of ByteTrack/DeepSORT (x, y, a, h) and SORT (x, y, s, r).

Both filters are batched: every method takes the states of T tracks at once, ``mean`` (T, n)
and ``cov`` (T, n, n), and returns new arrays (no per-track Python loop). The equations are
filterpy's (predict ``x = F x``, ``P = F P F' + Q``; update with gain ``K = P H' S^-1``); the
noise models are those of the two reference trackers. All arrays are float64; one frame is one
time step (dt = 1).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "XYAHKalmanFilter",
    "XYSRKalmanFilter",
    "xyxy_to_xyah",
    "xyah_to_xyxy",
    "xyxy_to_xysr",
    "xysr_to_xyxy",
]


# -- box conversions -----------------------------------------------------------------------------
def xyxy_to_xyah(boxes: np.ndarray) -> np.ndarray:
    """(N, 4) ``x1, y1, x2, y2`` to (N, 4) ``cx, cy, w / h, h`` (ByteTrack's measurement)."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
    return np.stack([b[:, 0] + w / 2, b[:, 1] + h / 2, w / h, h], axis=1)


def xyah_to_xyxy(state: np.ndarray) -> np.ndarray:
    """(N, >=4) ``cx, cy, a, h, ...`` to (N, 4) ``x1, y1, x2, y2``."""
    s = np.asarray(state, dtype=np.float64)
    w, h = s[:, 2] * s[:, 3], s[:, 3]
    x1, y1 = s[:, 0] - w / 2, s[:, 1] - h / 2
    return np.stack([x1, y1, x1 + w, y1 + h], axis=1)  # official: tlwh, then br = tl + wh


def xyxy_to_xysr(boxes: np.ndarray) -> np.ndarray:
    """(N, 4) ``x1, y1, x2, y2`` to (N, 4) ``cx, cy, area, w / h`` (SORT's measurement)."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
    return np.stack([b[:, 0] + w / 2, b[:, 1] + h / 2, w * h, w / h], axis=1)


def xysr_to_xyxy(state: np.ndarray) -> np.ndarray:
    """(N, >=4) ``cx, cy, s, r, ...`` to (N, 4) ``x1, y1, x2, y2`` (NaN where ``s * r < 0``)."""
    s = np.asarray(state, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        w = np.sqrt(s[:, 2] * s[:, 3])
        h = s[:, 2] / w
    return np.stack([s[:, 0] - w / 2, s[:, 1] - h / 2, s[:, 0] + w / 2, s[:, 1] + h / 2], axis=1)


def _diag(std: np.ndarray) -> np.ndarray:
    """(T, n) standard deviations to (T, n, n) diagonal covariances."""
    return (std**2)[:, :, None] * np.eye(std.shape[1])


class XYAHKalmanFilter:
    """The ByteTrack / DeepSORT / FairMOT filter: state ``cx, cy, a, h, vcx, vcy, va, vh``.

    Process and measurement noise are proportional to the box height ``h`` (pixels): position
    std ``std_weight_position * h``, velocity std ``std_weight_velocity * h``; the aspect ratio
    has fixed noise (1e-2 process, 1e-1 measurement, 1e-5 velocity). Initial covariance: 2x the
    position and 10x the velocity weights. Official values: 1/20 and 1/160.
    """

    ndim = 4

    def __init__(
        self, std_weight_position: float = 1.0 / 20, std_weight_velocity: float = 1.0 / 160
    ) -> None:
        self.std_weight_position = std_weight_position
        self.std_weight_velocity = std_weight_velocity
        self.F = np.eye(8)
        self.F[:4, 4:] = np.eye(4)  # x += v * dt, dt = 1 frame
        self.H = np.eye(4, 8)

    def initiate(self, measurement: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4) ``cx, cy, a, h`` to a new state: mean (N, 8) with zero velocity, cov (N, 8, 8)."""
        z = np.asarray(measurement, dtype=np.float64).reshape(-1, 4)
        h, one = z[:, 3], np.ones(len(z))
        wp, wv = self.std_weight_position, self.std_weight_velocity
        std = np.stack(
            [2 * wp * h, 2 * wp * h, 1e-2 * one, 2 * wp * h]
            + [10 * wv * h, 10 * wv * h, 1e-5 * one, 10 * wv * h],
            axis=1,
        )  # (N, 8)
        return np.concatenate([z, np.zeros_like(z)], axis=1), _diag(std)

    def process_noise(self, mean: np.ndarray) -> np.ndarray:
        """(T, 8, 8) Q for states (T, 8): height-scaled, from the height before the step."""
        h, one = mean[:, 3], np.ones(len(mean))
        wp, wv = self.std_weight_position, self.std_weight_velocity
        std = np.stack(
            [wp * h, wp * h, 1e-2 * one, wp * h, wv * h, wv * h, 1e-5 * one, wv * h], axis=1
        )
        return _diag(std)

    def measurement_noise(self, mean: np.ndarray) -> np.ndarray:
        """(T, 4, 4) R for states (T, 8)."""
        h, one = mean[:, 3], np.ones(len(mean))
        wp = self.std_weight_position
        return _diag(np.stack([wp * h, wp * h, 1e-1 * one, wp * h], axis=1))

    def predict(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step for T tracks: mean (T, 8), cov (T, 8, 8) -> predicted mean and cov."""
        q = self.process_noise(mean)
        return mean @ self.F.T, self.F @ cov @ self.F.T + q

    def project(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """To measurement space: (T, 4) and (T, 4, 4) innovation covariance ``H P H' + R``."""
        return mean[:, :4].copy(), cov[:, :4, :4] + self.measurement_noise(mean)

    def update(
        self, mean: np.ndarray, cov: np.ndarray, measurement: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Correct T tracks with T measurements (T, 4) ``cx, cy, a, h``; ``P - K S K'`` as official."""
        z = np.asarray(measurement, dtype=np.float64).reshape(-1, 4)
        proj_mean, s = self.project(mean, cov)  # (T, 4), (T, 4, 4)
        pht = cov[:, :, :4]  # (T, 8, 4) = P H'
        gain = np.linalg.solve(s, pht.transpose(0, 2, 1)).transpose(0, 2, 1)  # (T, 8, 4)
        new_mean = mean + np.einsum("tij,tj->ti", gain, z - proj_mean)
        new_cov = cov - gain @ s @ gain.transpose(0, 2, 1)
        return new_mean, new_cov

    def gating_distance(
        self, mean: np.ndarray, cov: np.ndarray, measurements: np.ndarray
    ) -> np.ndarray:
        """(T, N) squared Mahalanobis distances of N measurements (N, 4) to T projected states.

        Compare with the chi-square 95 % quantile for 4 degrees of freedom, 9.4877.
        """
        z = np.asarray(measurements, dtype=np.float64).reshape(-1, 4)
        proj_mean, s = self.project(mean, cov)
        linv = np.linalg.inv(np.linalg.cholesky(s))  # (T, 4, 4), lower triangular
        # w = linv @ (z - mean) one (T, N) component at a time: the triangle only, no (T, N, 4)
        # temporaries (several times faster than einsum for 10,000 x 10,000 pairs)
        d = [np.subtract(z[None, :, j], proj_mean[:, j, None]) for j in range(4)]  # 4 x (T, N)
        out = np.zeros((len(proj_mean), len(z)))
        w, tmp = np.empty_like(out), np.empty_like(out)
        for i in range(4):
            np.multiply(linv[:, i, 0, None], d[0], out=w)
            for j in range(1, i + 1):
                w += np.multiply(linv[:, i, j, None], d[j], out=tmp)
            out += np.multiply(w, w, out=tmp)
        return out


class XYSRKalmanFilter:
    """The SORT filter (abewley/sort): state ``cx, cy, s, r, vcx, vcy, vs`` (s area, r = w/h).

    Constant noise: R = diag(1, 1, 10, 10), initial P = diag(10, 10, 10, 10, 1e4, 1e4, 1e4),
    Q = diag(1, 1, 1, 1, 1e-2, 1e-2, 1e-4); the aspect ratio has no velocity. Update uses the
    Joseph form, as filterpy does.
    """

    ndim = 4

    def __init__(self) -> None:
        self.F = np.eye(7)
        self.F[0, 4] = self.F[1, 5] = self.F[2, 6] = 1.0
        self.H = np.eye(4, 7)
        self.R = np.diag([1.0, 1.0, 10.0, 10.0])
        self.P0 = np.diag([10.0, 10.0, 10.0, 10.0, 1e4, 1e4, 1e4])
        self.Q = np.diag([1.0, 1.0, 1.0, 1.0, 1e-2, 1e-2, 1e-4])

    def initiate(self, measurement: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4) ``cx, cy, s, r`` to mean (N, 7), cov (N, 7, 7)."""
        z = np.asarray(measurement, dtype=np.float64).reshape(-1, 4)
        mean = np.concatenate([z, np.zeros((len(z), 3))], axis=1)
        return mean, np.repeat(self.P0[None], len(z), axis=0)

    def predict(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step for T tracks: (T, 7), (T, 7, 7)."""
        return mean @ self.F.T, self.F @ cov @ self.F.T + self.Q

    def update(
        self, mean: np.ndarray, cov: np.ndarray, measurement: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Correct T tracks with (T, 4) measurements ``cx, cy, s, r``."""
        z = np.asarray(measurement, dtype=np.float64).reshape(-1, 4)
        pht = cov[:, :, :4]  # (T, 7, 4)
        s = cov[:, :4, :4] + self.R  # (T, 4, 4)
        gain = pht @ np.linalg.inv(s)  # (T, 7, 4), filterpy: K = P H' inv(S)
        new_mean = mean + np.einsum("tij,tj->ti", gain, z - mean[:, :4])
        i_kh = np.eye(7) - gain @ self.H  # (T, 7, 7)
        new_cov = i_kh @ cov @ i_kh.transpose(0, 2, 1) + gain @ self.R @ gain.transpose(0, 2, 1)
        return new_mean, new_cov
