"""Constant-velocity Kalman filters of ByteTrack/DeepSORT (x, y, a, h), BoT-SORT (x, y, w, h) and
SORT (x, y, s, r).

Every filter is batched: every method takes the states of T tracks at once, ``mean`` (T, n)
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
    "XYWHKalmanFilter",
    "xyxy_to_xyah",
    "xyah_to_xyxy",
    "xyxy_to_xysr",
    "xysr_to_xyxy",
    "xyxy_to_xywh",
    "xywh_to_xyxy",
]


# -- box conversions -----------------------------------------------------------------------------
def xyxy_to_xyah(boxes: np.ndarray) -> np.ndarray:
    """(N, 4) ``x1, y1, x2, y2`` to (N, 4) ``cx, cy, w / h, h`` (ByteTrack's measurement)."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    wh = b[:, 2:] - b[:, :2]
    return np.concatenate([b[:, :2] + wh / 2, wh[:, :1] / wh[:, 1:], wh[:, 1:]], axis=1)


def xyah_to_xyxy(state: np.ndarray) -> np.ndarray:
    """(N, >=4) ``cx, cy, a, h, ...`` to (N, 4) ``x1, y1, x2, y2``."""
    s = np.asarray(state, dtype=np.float64)
    wh = s[:, 2:4].copy()
    wh[:, 0] *= s[:, 3]  # w = a * h
    tl = s[:, :2] - wh / 2
    return np.concatenate([tl, tl + wh], axis=1)  # official: tlwh, then br = tl + wh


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


# Entries of a flat (64,) 8 x 8 XYAH covariance (i, j) -> 8 i + j, for coordinate j = 0..3:
_POS = np.arange(4) * 9  # (j, j)
_VEL = _POS + 36  # (j + 4, j + 4)
_POS_VEL = _POS + 4  # (j, j + 4)
_VEL_POS = _POS + 32  # (j + 4, j)
_BLOCKS = np.concatenate([_POS, _POS_VEL, _VEL_POS, _VEL])
# P H' = P[:, :4] outside those blocks: all zero unless the coordinates were coupled
_COUPLED = np.array([8 * i + j for j in range(4) for i in range(8) if i not in (j, j + 4)])


def _diag(var: np.ndarray) -> np.ndarray:
    """(T, n) variances to (T, n, n) diagonal covariances."""
    return var[:, :, None] * np.eye(var.shape[1])


class _ConstantVelocity8:
    """What the two 8-state filters share: state ``4 measured values + their velocities``,
    ``F`` adds each velocity once per frame, ``H`` selects the first four, and Q, R and the
    initial P are diagonal. A subclass gives the three noise models as variances (``_init_var``,
    ``_process_var``, ``_measure_var``) and the block-diagonal update's gain and ``K S K'``
    (``_block_gain``), each with its own official operation order."""

    ndim = 4

    def __init__(self, std_weight_position: float, std_weight_velocity: float) -> None:
        self.std_weight_position = std_weight_position
        self.std_weight_velocity = std_weight_velocity
        self.F = np.eye(8)
        self.F[:4, 4:] = np.eye(4)  # x += v * dt, dt = 1 frame
        self.H = np.eye(4, 8)

    def _init_var(self, z: np.ndarray) -> np.ndarray:  # (N, 4) measurements -> (N, 8)
        raise NotImplementedError

    def _process_var(self, mean: np.ndarray) -> np.ndarray:  # (T, 8) states -> (T, 8)
        raise NotImplementedError

    def _measure_var(self, mean: np.ndarray) -> np.ndarray:  # (T, 8) states -> (T, 4)
        raise NotImplementedError

    def _block_gain(self, block: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(T, 4, 4) blocks and (T, 4) diagonal of S -> gain (T, 2, 4) and K S K' (T, 4, 4)."""
        raise NotImplementedError

    def process_noise(self, mean: np.ndarray) -> np.ndarray:
        """(T, 8, 8) Q for states (T, 8), from the state before the step."""
        return _diag(self._process_var(mean))

    def measurement_noise(self, mean: np.ndarray) -> np.ndarray:
        """(T, 4, 4) R for states (T, 8)."""
        return _diag(self._measure_var(mean))

    def initiate(self, measurement: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4) measurements to new states: mean (N, 8) with zero velocity, cov (N, 8, 8)."""
        z = np.asarray(measurement, dtype=np.float64).reshape(-1, 4)
        cov = np.zeros((len(z), 8, 8))
        cov.reshape(len(z), 64)[:, ::9] = self._init_var(z)  # the diagonal
        return np.concatenate([z, np.zeros_like(z)], axis=1), cov

    def predict(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step for T tracks: mean (T, 8), cov (T, 8, 8) -> predicted mean and cov."""
        n = len(cov)
        q = self._process_var(mean)  # (T, 8): Q is diagonal
        fp = cov.copy()
        fp[:, :4] += cov[:, 4:]  # F P: position rows += velocity rows
        new_cov = (fp.reshape(n * 8, 8) @ self.F.T).reshape(n, 8, 8)  # (F P) F', one product
        new_cov.reshape(n, 64)[:, ::9] += q
        return mean @ self.F.T, new_cov

    def project(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """To measurement space: (T, 4) and (T, 4, 4) innovation covariance ``H P H' + R``."""
        return mean[:, :4].copy(), cov[:, :4, :4] + self.measurement_noise(mean)

    def update(
        self, mean: np.ndarray, cov: np.ndarray, measurement: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Correct T tracks with T measurements (T, 4); ``P - K S K'`` as the official codes.

        F, Q, R and the initial P act on each coordinate's (value, velocity) pair alone, so
        unless a state was warped (camera motion compensation couples x and y) P is four 2 x 2
        blocks, S is diagonal and the gain has two entries per coordinate: the update is then
        written out per block, element-wise over tracks (``_block_gain``: the official
        products in the official order). Otherwise the general update is solved.
        """
        z = np.asarray(measurement, dtype=np.float64).reshape(-1, 4)
        n = len(mean)
        flat = cov.reshape(n, 64)  # row-major: entry (i, j) is column 8 i + j
        innovation = z - mean[:, :4]
        r = self._measure_var(mean)  # (T, 4): R is diagonal
        if not flat[:, _COUPLED].any():
            # per coordinate j, rows P[j, j], P[j, j + 4], P[j + 4, j], P[j + 4, j + 4]
            block = flat[:, _BLOCKS].reshape(n, 4, 4)
            gain, kskt = self._block_gain(block, block[:, 0] + r)  # S's diagonal
            new_cov = cov.copy()
            new_cov.reshape(n, 64)[:, _BLOCKS] = (block - kskt).reshape(n, 16)
            return mean + (gain * innovation[:, None]).reshape(n, 8), new_cov
        s = cov[:, :4, :4] + _diag(r)  # (T, 4, 4)
        gain = np.linalg.solve(s, cov[:, :, :4].transpose(0, 2, 1)).transpose(0, 2, 1)  # (T, 8, 4)
        new_mean = mean + np.einsum("tij,tj->ti", gain, innovation)
        new_cov = cov - gain @ s @ gain.transpose(0, 2, 1)
        return new_mean, new_cov


class XYAHKalmanFilter(_ConstantVelocity8):
    """The ByteTrack / DeepSORT / FairMOT filter: state ``cx, cy, a, h, vcx, vcy, va, vh``.

    Process and measurement noise are proportional to the box height ``h`` (pixels): position
    std ``std_weight_position * h``, velocity std ``std_weight_velocity * h``; the aspect ratio
    has fixed noise (1e-2 process, 1e-1 measurement, 1e-5 velocity). Initial covariance: 2x the
    position and 10x the velocity weights. Official values: 1/20 and 1/160.
    """

    def __init__(
        self, std_weight_position: float = 1.0 / 20, std_weight_velocity: float = 1.0 / 160
    ) -> None:
        super().__init__(std_weight_position, std_weight_velocity)
        wp, wv = std_weight_position, std_weight_velocity
        # per-state std as (height factor, constant): std = factor * h, or the constant where
        # the factor is 0 (the aspect ratio and its velocity)
        self._init_std = (
            np.array([2 * wp, 2 * wp, 0, 2 * wp, 10 * wv, 10 * wv, 0, 10 * wv]),
            {2: 1e-2, 6: 1e-5},
        )
        self._process_std = (np.array([wp, wp, 0, wp, wv, wv, 0, wv]), {2: 1e-2, 6: 1e-5})
        self._measure_std = (np.array([wp, wp, 0, wp]), {2: 1e-1})

    @staticmethod
    def _variances(h: np.ndarray, std: tuple[np.ndarray, dict[int, float]]) -> np.ndarray:
        """(T, n) variances ``std**2`` for heights h (T,), from a ``(factor, constants)`` pair."""
        factor, constants = std
        out = h[:, None] * factor
        for j, value in constants.items():
            out[:, j] = value
        return np.square(out, out=out)

    def _init_var(self, z: np.ndarray) -> np.ndarray:
        return self._variances(z[:, 3], self._init_std)

    def _process_var(self, mean: np.ndarray) -> np.ndarray:
        return self._variances(mean[:, 3], self._process_std)

    def _measure_var(self, mean: np.ndarray) -> np.ndarray:
        return self._variances(mean[:, 3], self._measure_std)

    def _block_gain(self, block: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # K[j, j], K[j + 4, j] times 1 / S as LAPACK's solve does (the same bits), then
        # (K S) K' for a, b in {j, j + 4}, in the order of the block rows
        gain = block[:, ::2] * (1.0 / s)[:, None]
        ks = gain * s[:, None]
        return gain, (ks[:, :, None] * gain[:, None, :]).reshape(len(s), 4, 4)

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


# -- BoT-SORT: state cx, cy, w, h ------------------------------------------------------------------
def xyxy_to_xywh(boxes: np.ndarray) -> np.ndarray:
    """(N, 4) ``x1, y1, x2, y2`` to (N, 4) ``cx, cy, w, h`` (BoT-SORT's measurement; the centre
    as ``x1 + w / 2``, the official arithmetic)."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    wh = b[:, 2:] - b[:, :2]
    return np.concatenate([b[:, :2] + wh / 2, wh], axis=1)


def xywh_to_xyxy(state: np.ndarray) -> np.ndarray:
    """(N, >=4) ``cx, cy, w, h, ...`` to (N, 4) ``x1, y1, x2, y2`` (official: top-left
    ``c - wh / 2``, then ``br = tl + wh``)."""
    s = np.asarray(state, dtype=np.float64)
    tl = s[:, :2] - s[:, 2:4] / 2
    return np.concatenate([tl, tl + s[:, 2:4]], axis=1)


class XYWHKalmanFilter(_ConstantVelocity8):
    """The BoT-SORT filter: state ``cx, cy, w, h, vcx, vcy, vw, vh``.

    Every noise std is proportional to the box size: the width for ``cx, w`` and their
    velocities, the height for ``cy, h`` and theirs. Process std ``std_weight_position * size``
    (positions) and ``std_weight_velocity * size`` (velocities), measurement std
    ``std_weight_position * size``, initial std 2x and 10x those (official values 1/20 and
    1/160). The sizes are those of the state before the step (predict) or of the predicted
    state (update). Batched over tracks like :class:`XYAHKalmanFilter`; the arithmetic is the
    official one operation for operation (a Cholesky solve of a diagonal S divides by
    ``sqrt(s)`` twice, as LAPACK does; ``P - K (S K')``), so the states are bit-identical to
    one official filter per track as long as no camera motion couples the coordinates.
    """

    def __init__(
        self, std_weight_position: float = 1.0 / 20, std_weight_velocity: float = 1.0 / 160
    ) -> None:
        super().__init__(std_weight_position, std_weight_velocity)
        wp, wv = std_weight_position, std_weight_velocity
        self._init_factor = np.array([2 * wp] * 4 + [10 * wv] * 4)  # (8,) times w, h, w, h, ...
        self._process_factor = np.array([wp] * 4 + [wv] * 4)
        self._size_col = np.array([2, 3, 2, 3, 2, 3, 2, 3])  # the state entry each std scales by

    def _variances(self, mean: np.ndarray, factor: np.ndarray) -> np.ndarray:
        """(T, len(factor)) ``(factor * size)**2``, sizes from ``mean`` (T, >=4)."""
        out = factor * mean[:, self._size_col[: len(factor)]]
        return np.square(out, out=out)

    def _init_var(self, z: np.ndarray) -> np.ndarray:
        return self._variances(z, self._init_factor)

    def _process_var(self, mean: np.ndarray) -> np.ndarray:
        return self._variances(mean, self._process_factor)

    def _measure_var(self, mean: np.ndarray) -> np.ndarray:
        return self._variances(mean, self._process_factor[:4])

    def _block_gain(self, block: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # K = P H' (1 / sqrt(s)) (1 / sqrt(s)), the official Cholesky solve's operations, then
        # K (S K') per block
        inv_root = 1.0 / np.sqrt(s)  # the Cholesky factor's inverse diagonal
        gain = block[:, ::2] * inv_root[:, None] * inv_root[:, None]  # (T, 2, 4) K[j], K[j+4]
        skt = gain * s[:, None]
        return gain, (gain[:, :, None] * skt[:, None, :]).reshape(len(s), 4, 4)
