"""Camera motion compensation: a global affine between consecutive frames, applied to track states.

A UAV camera pans, rotates and climbs; a constant-velocity Kalman filter in image pixels then
predicts boxes where the objects are not. :class:`CameraMotion` estimates the 2x3 affine that
maps the previous frame's pixels to the current frame's, and :func:`warp_states` moves Kalman
means and covariances (positions and velocities) through it before association. OpenCV is
imported only when a :class:`CameraMotion` is created.
"""

from __future__ import annotations

import numpy as np

from stcmot.errors import StcmotError

__all__ = ["CameraMotion", "warp_states", "warp_xywh_states", "make_cmc", "CMC_METHODS"]

CMC_METHODS = ("none", "sparse", "ecc")


def warp_states(
    mean: np.ndarray, cov: np.ndarray, affine: np.ndarray, layout: str
) -> tuple[np.ndarray, np.ndarray]:
    """Move T Kalman states through an affine ``p' = A[:, :2] p + A[:, 2]``.

    The centre gets the full affine, the velocity the linear part; the box size scales by
    ``sqrt(|det A[:, :2]|)`` (the height for ``xyah``, the area by its square for ``xysr``);
    aspect ratios are unchanged. Covariances transform as ``M P M'``.

    Args:
        mean: (T, n) states, ``cx, cy, a, h, vx, vy, va, vh`` (``xyah``, n = 8) or
            ``cx, cy, s, r, vx, vy, vs`` (``xysr``, n = 7).
        cov: (T, n, n).
        affine: (2, 3) previous-frame pixels to current-frame pixels.
        layout: ``"xyah"`` or ``"xysr"``.
    """
    a = np.asarray(affine, dtype=np.float64)
    lin, t = a[:, :2], a[:, 2]
    scale = float(np.sqrt(abs(np.linalg.det(lin))))
    n = mean.shape[1]
    m = np.eye(n)
    m[0:2, 0:2] = lin
    m[4:6, 4:6] = lin
    if layout == "xyah":
        m[3, 3] = m[7, 7] = scale
    elif layout == "xysr":
        m[2, 2] = m[6, 6] = scale**2
    else:
        raise ValueError(f"unknown state layout {layout!r}")
    new_mean = mean @ m.T
    new_mean[:, :2] += t
    return new_mean, m @ cov @ m.T


def warp_xywh_states(
    mean: np.ndarray, cov: np.ndarray, affine: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`warp_states` for the ``cx, cy, w, h, vx, vy, vw, vh`` states of BoT-SORT.

    The centre gets the full affine and its velocity the linear part; the width, height and
    their velocities scale by ``sqrt(|det A[:, :2]|)``, as the box sizes of the other layouts
    (the BoT-SORT paper and code apply the linear part to the ``(w, h)`` pair as if it were a
    vector, which turns a box's width into height under a rotation). Covariances ``M P M'``.

    Args:
        mean: (T, 8) states.
        cov: (T, 8, 8).
        affine: (2, 3) previous-frame pixels to current-frame pixels.
    """
    a = np.asarray(affine, dtype=np.float64)
    lin, t = a[:, :2], a[:, 2]
    scale = float(np.sqrt(abs(np.linalg.det(lin))))
    m = np.eye(8)
    m[0:2, 0:2] = lin
    m[4:6, 4:6] = lin
    m[[2, 3, 6, 7], [2, 3, 6, 7]] = scale
    new_mean = mean @ m.T
    new_mean[:, :2] += t
    return new_mean, m @ cov @ m.T


class CameraMotion:
    """Global camera motion between consecutive frames.

    Args:
        method: ``"sparse"``: Shi-Tomasi corners (``goodFeaturesToTrack``) tracked with
            pyramidal Lucas-Kanade, then a RANSAC similarity (``estimateAffinePartial2D``);
            ``"ecc"``: ``findTransformECC`` with a Euclidean model, coarse to fine.
        downscale: the grey frame is shrunk by this factor before estimation (speed).
        max_corners: corners tracked by ``sparse``.
        mask_boxes: exclude the previous frame's detection boxes (moving objects) from the
            corners of ``sparse``.
        ecc_iterations, ecc_eps: ECC stopping criteria.

    :meth:`estimate` returns the identity on the first frame, after a change of frame size, and
    when estimation fails (``last_ok`` is then False).
    """

    def __init__(
        self,
        method: str = "sparse",
        downscale: float = 2.0,
        max_corners: int = 1000,
        mask_boxes: bool = True,
        ecc_iterations: int = 100,
        ecc_eps: float = 1e-5,
    ) -> None:
        if method not in ("sparse", "ecc"):
            raise StcmotError(f"cmc method must be 'sparse' or 'ecc', got {method!r}")
        try:
            import cv2
        except ImportError as exc:  # pragma: no cover - opencv is a dependency
            raise StcmotError("camera motion compensation needs opencv-python") from exc
        self._cv2 = cv2
        self.method = method
        self.downscale = float(max(1.0, downscale))
        self.max_corners = int(max_corners)
        self.mask_boxes = mask_boxes
        self.ecc_iterations = int(ecc_iterations)
        self.ecc_eps = float(ecc_eps)
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame."""
        self._prev: np.ndarray | None = None
        self._prev_boxes: np.ndarray | None = None
        self.last_ok = False

    def _grey(self, frame: np.ndarray) -> np.ndarray:
        cv2 = self._cv2
        img = np.asarray(frame)
        if img.ndim == 3:
            img = cv2.cvtColor(
                img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
            )
        if img.dtype != np.uint8:
            img = cv2.normalize(img.astype(np.float32), None, 0, 255, cv2.NORM_MINMAX).astype(
                np.uint8
            )
        if self.downscale > 1:
            h, w = img.shape[:2]
            size = (max(1, int(round(w / self.downscale))), max(1, int(round(h / self.downscale))))
            img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        return img

    def estimate(self, frame: np.ndarray, boxes: np.ndarray | None = None) -> np.ndarray:
        """(2, 3) float64 affine from the previous frame's pixels to this frame's.

        Args:
            frame: (H, W, 3) BGR or (H, W) grey image.
            boxes: (N, 4) ``x1, y1, x2, y2`` detections of this frame (masked at the next call).
        """
        grey = self._grey(frame)
        prev, prev_boxes = self._prev, self._prev_boxes
        self._prev = grey
        self._prev_boxes = None if boxes is None else np.asarray(boxes, np.float64).reshape(-1, 4)
        affine = np.eye(2, 3)
        self.last_ok = False
        if prev is None or prev.shape != grey.shape:
            return affine
        est = (
            self._sparse(prev, grey, prev_boxes)
            if self.method == "sparse"
            else self._ecc(prev, grey)
        )
        if est is None or not np.isfinite(est).all():
            return affine
        est = np.asarray(est, dtype=np.float64).copy()
        est[:, 2] *= self.downscale  # translation back to full-resolution pixels
        self.last_ok = True
        return est

    def _sparse(self, prev, cur, prev_boxes) -> np.ndarray | None:
        cv2 = self._cv2
        mask = None
        if self.mask_boxes and prev_boxes is not None and len(prev_boxes):
            mask = np.full(prev.shape, 255, np.uint8)
            b = np.round(prev_boxes / self.downscale).astype(np.int64)
            h, w = prev.shape
            b[:, [0, 2]] = np.clip(b[:, [0, 2]], 0, w)
            b[:, [1, 3]] = np.clip(b[:, [1, 3]], 0, h)
            for x1, y1, x2, y2 in b:  # one slice per box; no pair loop
                mask[y1:y2, x1:x2] = 0
        pts = cv2.goodFeaturesToTrack(
            prev,
            maxCorners=self.max_corners,
            qualityLevel=0.01,
            minDistance=1,
            blockSize=3,
            mask=mask,
        )
        if pts is None or len(pts) < 4:
            return None
        nxt, status, _ = cv2.calcOpticalFlowPyrLK(prev, cur, pts, None)
        if nxt is None:
            return None
        good = status.reshape(-1) == 1
        if good.sum() < 4:
            return None
        est, _ = cv2.estimateAffinePartial2D(
            pts[good].reshape(-1, 2), nxt[good].reshape(-1, 2), method=cv2.RANSAC
        )
        return est

    def _ecc(self, prev, cur) -> np.ndarray | None:
        """Coarse-to-fine ECC: solved on an image pyramid from the identity at the top level,
        each level's result (translation doubled) starting the next; a single level converges
        only for shifts of a few pixels."""
        cv2 = self._cv2
        pyramid = [(prev, cur)]
        while min(pyramid[-1][0].shape) >= 120 and len(pyramid) < 4:
            pyramid.append((cv2.pyrDown(pyramid[-1][0]), cv2.pyrDown(pyramid[-1][1])))
        warp = np.eye(2, 3, dtype=np.float32)
        criteria = (
            cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT,
            self.ecc_iterations,
            self.ecc_eps,
        )
        for level, (p, c) in enumerate(reversed(pyramid)):
            if level:
                warp[:, 2] *= 2.0
            try:
                # warp maps template (previous) coordinates to input (current) coordinates
                _, warp = cv2.findTransformECC(p, c, warp, cv2.MOTION_EUCLIDEAN, criteria, None, 5)
            except cv2.error:
                return None
        return warp


def make_cmc(cmc) -> CameraMotion | None:
    """``"none"``/None -> None; ``"sparse"``/``"ecc"`` -> :class:`CameraMotion`; an object with
    ``estimate(frame, boxes)`` and ``reset()`` passes through."""
    if cmc is None or (isinstance(cmc, str) and cmc == "none"):
        return None
    if isinstance(cmc, str):
        if cmc not in CMC_METHODS:
            raise StcmotError(
                f"cmc must be one of {', '.join(CMC_METHODS)}, got {cmc!r}", field="cmc"
            )
        return CameraMotion(cmc)
    if isinstance(cmc, dict):
        import inspect

        from stcmot.errors import did_you_mean

        accepted = [k for k in inspect.signature(CameraMotion).parameters]
        for key in cmc:
            if key not in accepted:
                raise StcmotError(
                    f"CameraMotion has no parameter {key!r}"
                    f"{did_you_mean(str(key), accepted, cutoff=0.5)} "
                    f"(parameters: {', '.join(accepted)})",
                    field=f"cmc.{key}",
                )
        if cmc.get("method", "sparse") not in CMC_METHODS:
            raise StcmotError(
                f"cmc.method must be one of {', '.join(CMC_METHODS)}, got {cmc['method']!r}",
                field="cmc.method",
            )
        return CameraMotion(**cmc)
    if hasattr(cmc, "estimate") and hasattr(cmc, "reset"):
        return cmc
    raise StcmotError(
        f"cmc must be 'none', 'sparse', 'ecc' or a CameraMotion, got {cmc!r}", field="cmc"
    )
