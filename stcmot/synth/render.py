"""One synthetic sequence: its annotations (pure geometry) and its frames (drawn on demand)."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from stcmot.data.sequence import Annotations
from stcmot.synth.actors import Actors, draw_actor, draw_headlight_cone, make_actors
from stcmot.synth.scene import Camera, World, build_world, camera_path, lamp_light, to_night

MIN_SIZE = 2  # px: rounded boxes narrower or lower than this are dropped
_SIGNS = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], np.float64)  # (4, 2) rectangle corners
_NIGHT_DIM = 0.3  # object colour gain at night


@dataclass
class SynthSequence:
    """A generated sequence before it is written.

    Attributes:
        name: ``synth_0000``, ...
        size: ``(width, height)`` of the frames.
        num_frames: T; frames are numbered 1..T.
        night: whether it is a night sequence.
        annotations: the rows of ``annotations/<name>.txt``: objects and ignored regions
            (category 0, id 0, score 0), sorted by frame then id.
        unclipped: (N, 4) float64 ``x1, y1, x2, y2`` of each annotation row in image pixels
            before clipping to the image and rounding (``truncation`` is 1 exactly where this
            box leaves the image).
        visible_fraction: (N,) float64 share of each row's box not covered by scene elements
            (1 for ignored regions); ``occlusion`` is 0 above 0.99, 1 from 0.5, else 2.
        blurred: (T,) bool, frames rendered with motion blur.
        transient: (T,) int8, the transient degradation of each frame: -1 none, 0 a blur
            burst, 1 an exposure dip, 2 a passing haze band (:data:`TRANSIENT_KINDS`); a
            degraded frame's previous frame is never degraded or blurred.
        lookalikes: (P, 2) int64 track-id pairs with copied looks (both ids appear in
            ``annotations``).
        camera: the camera path (``camera.affine[t]`` maps world to image for frame t + 1).
    """

    name: str
    size: tuple[int, int]
    num_frames: int
    night: bool
    annotations: Annotations
    unclipped: np.ndarray
    visible_fraction: np.ndarray
    blurred: np.ndarray
    transient: np.ndarray
    lookalikes: np.ndarray
    camera: Camera
    _world: World = field(repr=False)
    _actors: Actors = field(repr=False)
    _drawn: list[np.ndarray] = field(repr=False)
    _blur_kernels: dict[int, np.ndarray] = field(repr=False)
    _transient: dict[int, tuple] = field(repr=False)
    _noise_seed: int = field(repr=False)
    _noise_sigma: float = field(repr=False)

    def render(self, frame: int, *, objects: bool = True) -> np.ndarray:
        """(H, W, 3) uint8 BGR image of a 1-based frame (independent of render order).

        ``objects=False`` renders the same frame without any object (the background plate).
        """
        if not 1 <= frame <= self.num_frames:
            raise IndexError(f"{self.name}: frame {frame} outside 1..{self.num_frames}")
        t = frame - 1
        w, h = self.size
        world, actors = self._world, self._actors
        ww, wh = self.camera.world_size
        foot = self.camera.footprint(t, self.size)
        x0, y0 = np.clip(np.floor(foot.min(0)).astype(int) - 3, 0, None)
        x1, y1 = np.minimum(np.ceil(foot.max(0)).astype(int) + 3, [ww, wh])
        crop = world.ground[y0:y1, x0:x1].copy()
        off = np.array([x0, y0], np.float64)
        drawn = self._drawn[t] if objects else self._drawn[t][:0]
        centers = actors.center[t, drawn] - off  # (D, 2) crop coordinates
        dim = _NIGHT_DIM if self.night else 1.0
        low = ~actors.elevated[drawn]
        for layer in (low, ~low):  # ground objects, the cover layer, then the elevated road
            if layer is not low:
                cv2.copyTo(world.cover[y0:y1, x0:x1], world.cover_mask[y0:y1, x0:x1], crop)
            if self.night:
                for k, c in zip(drawn[layer], centers[layer], strict=True):
                    draw_headlight_cone(crop, actors, k, c)
            for k, c in zip(drawn[layer], centers[layer], strict=True):
                draw_actor(crop, actors, k, c, dim, self.night)
        m = self.camera.affine[t].copy()
        m[:, 2] += m[:, :2] @ off  # crop -> image
        img = cv2.warpAffine(
            crop, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT101
        )
        kernel = self._blur_kernels.get(t)
        if kernel is not None:
            img = cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT101)
        if t in self._transient:
            img = _degrade(img, *self._transient[t])
        if self.night:
            rng = np.random.default_rng([self._noise_seed, frame])
            noise = rng.standard_normal((h, w), dtype=np.float32) * self._noise_sigma
            img = np.clip(img.astype(np.float32) + noise[..., None], 0, 255).astype(np.uint8)
        return img


TRANSIENT_KINDS = ("blur burst", "exposure dip", "haze band")


def _transient_frames(
    rng: np.random.Generator, frames: int, fraction: float, blurred: np.ndarray, size
) -> dict[int, tuple]:
    """Which frames are degraded, and how: ``{t: (kind, params)}`` (0-based t).

    A frame is a candidate with probability ``fraction`` (not the first: it has no previous
    frame); a candidate is kept when its previous frame is neither a candidate nor blurred, so
    every degraded frame follows a clean one.
    """
    draws = rng.random((frames, 6))  # one row per frame: the same frames for any fraction
    cand = draws[:, 0] < fraction
    cand[0] = False
    keep = cand.copy()
    keep[1:] &= ~cand[:-1] & ~blurred[:-1]
    w, h = size
    out = {}
    for t in np.flatnonzero(keep):
        u = draws[t, 1:]
        kind = int(u[0] * 3)
        if kind == 0:  # a long blur burst (a gust, a vibrating gimbal): 2.5 to 4 % of the width
            angle = u[1] * np.pi
            params = (np.cos(angle), np.sin(angle), (0.025 + 0.015 * u[2]) * w)
        elif kind == 1:  # an exposure dip: 20 to 40 % of the light, sensor noise on top
            params = (0.2 + 0.2 * u[1], 6.0 + 6.0 * u[2], int(u[3] * 2**31))
        else:  # a haze band over 30 to 50 % of the view, 60 to 80 % opaque, soft edges
            params = (bool(u[1] < 0.5), 0.3 + 0.2 * u[2], u[3], 0.6 + 0.2 * u[4])
        out[int(t)] = (kind, params)
    return out


def _degrade(img: np.ndarray, kind: int, params: tuple) -> np.ndarray:
    """One frame's transient degradation (see :func:`_transient_frames`)."""
    h, w = img.shape[:2]
    if kind == 0:
        dx, dy, length = params
        kernel = _line_kernel(np.array([dx, dy]), length)
        return cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT101)
    if kind == 1:
        gain, sigma, seed = params
        noise = np.random.default_rng(seed).standard_normal((h, w), dtype=np.float32) * sigma
        dark = img.astype(np.float32) * gain + noise[..., None]
        return np.clip(dark, 0, 255).astype(np.uint8)
    vertical, width, position, opacity = params
    n = w if vertical else h
    axis = np.arange(n, dtype=np.float32) / n  # 0..1 across the view
    half = width / 2
    centre = half + position * (1 - width)
    edge = 0.05  # soft edges over 5 % of the view
    alpha = np.clip((half - np.abs(axis - centre)) / edge + 0.5, 0, 1) * opacity  # (n,)
    alpha = alpha[None, :, None] if vertical else alpha[:, None, None]
    haze = np.float32(205.0)  # a light grey-white
    return (img.astype(np.float32) * (1 - alpha) + haze * alpha).round().astype(np.uint8)


def _blur_kernel(motion: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A normalised line kernel along the image motion (random direction when hovering)."""
    speed = float(np.hypot(*motion))
    direction = (
        motion / speed if speed > 0.3 else np.array([np.cos(a := rng.uniform(0, np.pi)), np.sin(a)])
    )
    length = float(np.clip(speed * rng.uniform(1.5, 3.0) + rng.uniform(2, 5), 3, 15))
    return _line_kernel(direction, length)


def _line_kernel(direction: np.ndarray, length: float) -> np.ndarray:
    """A normalised anti-aliased line of ``length`` px along the unit ``direction``, (k, k)."""
    size = int(np.ceil(length)) | 1
    k = np.zeros((size, size), np.float32)
    c = (size - 1) / 2
    p0 = np.round((c - direction * length / 2) * 16).astype(int)
    p1 = np.round((c + direction * length / 2) * 16).astype(int)
    cv2.line(k, tuple(int(v) for v in p0), tuple(int(v) for v in p1), 1.0, 1, cv2.LINE_AA, 4)
    return k / k.sum()


def build_sequence(
    name: str,
    seed_seq: np.random.SeedSequence,
    *,
    size: tuple[int, int],
    frames: int,
    density: float,
    difficulty: float,
    night: bool,
    blur_probability: float,
    camera_speed: float | None,
    lookalike_fraction: float,
    ignored_regions: int | None,
    transient_fraction: float = 0.0,
) -> SynthSequence:
    """Generate the world, camera, objects and annotations of one sequence.

    The random streams are split by purpose (camera, world, objects, photometry), so turning
    night or blur on or off changes the pixels but not the geometry or the annotations. The
    transient degradations draw from a fifth stream (the first four are those of earlier
    versions), so ``transient_fraction`` changes only the frames it degrades.
    """
    cam_ss, world_ss, obj_ss, photo_ss, transient_ss = seed_seq.spawn(5)
    w, h = size
    camera = camera_path(np.random.default_rng(cam_ss), size, frames, difficulty, camera_speed)
    world = build_world(
        np.random.default_rng(world_ss), camera.world_size, difficulty, ignored_regions
    )

    # About 30 objects per 640x384 view at density 1: calibrate against what the camera sees.
    per_view = 30.0 * density * (w * h) / (640 * 384)
    probe = np.unique(np.linspace(0, frames - 1, min(frames, 12)).round().astype(int))
    lane_len = _visible_lane_length(world, camera, size, probe, parked=False)  # px per view
    kerb_len = _visible_lane_length(world, camera, size, probe, parked=True)
    seen = np.zeros(world.walkable.shape, np.uint8)  # union of the probed views
    for t in probe:
        cv2.fillConvexPoly(seen, np.round(camera.footprint(int(t), size)).astype(np.int32), 1)
    walk_per_view = float(world.walkable[seen > 0].mean()) * w * h / float(camera.zoom.mean()) ** 2
    seen = cv2.dilate(seen, np.ones((41, 41), np.uint8)) > 0
    moving = 0.45 * per_view  # the rest: parked vehicles and persons
    spacing = max(lane_len / max(moving, 1e-3), 30.0)  # 30 px: dense but moving traffic
    parked_fill = min(0.6, 0.12 * per_view * 27.0 / max(kerb_len, 1.0))  # a parked car takes ~27 px
    parked = kerb_len * parked_fill / 27.0
    persons_per_view = max(per_view - lane_len / spacing - parked, 0.3 * per_view)
    num_persons = int(
        round(persons_per_view * (seen & world.walkable).sum() / max(walk_per_view, 1.0))
    )
    actors = make_actors(
        np.random.default_rng(obj_ss),
        world,
        frames,
        spacing=spacing,
        parked_fill=parked_fill,
        num_persons=num_persons,
        person_region=seen,
        lookalike_fraction=lookalike_fraction,
    )
    if night:
        light = lamp_light(camera.world_size, world.lamps)
        world.ground = to_night(world.ground, light)
        world.cover = to_night(world.cover, light)

    rows, drawn = _geometry(actors, world, camera, size)
    ann, unclipped, visible, obj_index = rows

    # Track ids 1..K in order of first appearance.
    is_obj = obj_index >= 0
    uniq, first = np.unique(obj_index[is_obj], return_index=True)
    order = np.argsort(first, kind="stable")
    ids = np.zeros(len(actors), np.int64)
    ids[uniq[order]] = np.arange(1, len(uniq) + 1)
    track = np.zeros(len(obj_index), np.int64)
    track[is_obj] = ids[obj_index[is_obj]]
    sort = np.lexsort((track, ann["frame"]))
    annotations = Annotations.from_arrays(
        frame=ann["frame"][sort],
        track_id=track[sort],
        boxes=ann["boxes"][sort],
        category=ann["category"][sort],
        score=ann["score"][sort],
        truncation=ann["truncation"][sort],
        occlusion=ann["occlusion"][sort],
    )
    pairs = actors.lookalikes
    keep = (ids[pairs[:, 0]] > 0) & (ids[pairs[:, 1]] > 0) if len(pairs) else np.zeros(0, bool)
    lookalikes = np.stack([ids[pairs[keep, 0]], ids[pairs[keep, 1]]], -1).reshape(-1, 2)

    photo = np.random.default_rng(photo_ss)
    blurred = photo.random(frames) < blur_probability
    kernels = {}
    centre = np.array([w / 2, h / 2])
    for t in np.flatnonzero(blurred):
        a, b = camera.affine[t, :, :2], camera.affine[t, :, 2]
        p = (
            camera.affine[max(t - 1, 0), :, :2] @ np.linalg.solve(a, centre - b)
            + camera.affine[max(t - 1, 0), :, 2]
        )
        kernels[int(t)] = _blur_kernel(centre - p, photo)
    transient = _transient_frames(
        np.random.default_rng(transient_ss), frames, transient_fraction, blurred, size
    )
    kinds = np.full(frames, -1, np.int8)
    for t, (kind, _) in transient.items():
        kinds[t] = kind
    return SynthSequence(
        name=name,
        size=size,
        num_frames=frames,
        night=night,
        annotations=annotations,
        unclipped=unclipped[sort],
        visible_fraction=visible[sort],
        blurred=blurred,
        transient=kinds,
        lookalikes=lookalikes,
        camera=camera,
        _world=world,
        _actors=actors,
        _drawn=drawn,
        _blur_kernels=kernels,
        _transient=transient,
        _noise_seed=int(photo.integers(0, 2**62)),
        _noise_sigma=float(photo.uniform(3.0, 6.0)),
    )


def _geometry(actors: Actors, world: World, camera: Camera, size: tuple[int, int]):
    """Per-frame projection, clipping, occlusion and ignore filtering, vectorized over objects.

    Returns ``(columns, unclipped, visible_fraction, object_index)`` for all rows (object
    index -1 for ignored-region rows) and, per frame, the indices of objects to draw.
    """
    w, h = size
    frames = camera.affine.shape[0]
    u = actors.heading  # (N, 2)
    v = np.stack([-u[:, 1], u[:, 0]], -1)
    offsets = _SIGNS[None, :, :1] * (actors.half[:, None, :1] * u[:, None, :]) + _SIGNS[
        None, :, 1:
    ] * (
        actors.half[:, None, 1:] * v[:, None, :]
    )  # (N, 4, 2) corner offsets from the centre, world px
    quads = world.ignore_quads  # (K, 4, 2)
    lim = np.array([w, h, w, h], np.float64)
    out = {k: [] for k in ("frame", "boxes", "category", "score", "truncation", "occlusion")}
    unclipped_all, visible_all, index_all, drawn = [], [], [], []
    for t in range(frames):
        a, b = camera.affine[t, :, :2], camera.affine[t, :, 2]
        corners = (actors.center[t][:, None, :] + offsets) @ a.T + b  # (N, 4, 2) image px
        box = np.concatenate([corners.min(1), corners.max(1)], -1)  # (N, 4) xyxy, unclipped
        near = (box[:, 2] > -16) & (box[:, 0] < w + 16) & (box[:, 3] > -16) & (box[:, 1] < h + 16)
        drawn.append(np.flatnonzero(near))

        # Ignored regions first: objects mostly inside them are not labelled.
        iq = quads @ a.T + b  # (K, 4, 2)
        ibox = np.concatenate([iq.min(1), iq.max(1)], -1).reshape(-1, 4)
        iclip = np.round(np.clip(ibox, 0, lim))
        ikeep = ((iclip[:, 2] - iclip[:, 0]) >= MIN_SIZE) & (
            (iclip[:, 3] - iclip[:, 1]) >= MIN_SIZE
        )
        iclip, ibox = iclip[ikeep], ibox[ikeep]
        ignore = np.zeros((h, w), np.uint8)
        for x1, y1, x2, y2 in iclip.astype(int):
            ignore[y1:y2, x1:x2] = 1

        clip = np.round(np.clip(box, 0, lim))  # (N, 4) integer-valued
        bw, bh = clip[:, 2] - clip[:, 0], clip[:, 3] - clip[:, 1]
        keep = (bw >= MIN_SIZE) & (bh >= MIN_SIZE)
        idx = np.flatnonzero(keep)
        cb = clip[idx].astype(np.int64)
        area = (bw[idx] * bh[idx]).astype(np.float64)
        in_ignore = _box_sums(cv2.integral(ignore), cb) / area
        cover = cv2.warpAffine(
            world.cover_mask, camera.affine[t], (w, h), flags=cv2.INTER_NEAREST, borderValue=0
        )
        covered = _box_sums(cv2.integral((cover > 0).astype(np.uint8)), cb) / area
        covered[actors.elevated[idx]] = 0.0  # nothing is above the elevated road
        labelled = in_ignore < 0.5  # the toolkit's rule for ignored regions (docs/evaluation.md)
        idx, cb, covered = idx[labelled], clip[idx[labelled]], covered[labelled]
        visible = 1.0 - covered
        occlusion = np.where(visible > 0.99, 0, np.where(visible >= 0.5, 1, 2))
        truncated = (box[idx, 0] < 0) | (box[idx, 1] < 0) | (box[idx, 2] > w) | (box[idx, 3] > h)

        n_obj, n_ign = len(idx), len(iclip)
        both = np.concatenate([iclip, cb])
        out["frame"].append(np.full(n_ign + n_obj, t + 1))
        out["boxes"].append(np.concatenate([both[:, :2], both[:, 2:] - both[:, :2]], 1))
        out["category"].append(np.concatenate([np.zeros(n_ign), actors.category[idx]]))
        out["score"].append(np.concatenate([np.zeros(n_ign), np.ones(n_obj)]))
        out["truncation"].append(np.concatenate([np.zeros(n_ign), truncated.astype(float)]))
        out["occlusion"].append(np.concatenate([np.zeros(n_ign), occlusion]))
        unclipped_all.append(np.concatenate([ibox, box[idx]]))
        visible_all.append(np.concatenate([np.ones(n_ign), visible]))
        index_all.append(np.concatenate([np.full(n_ign, -1), idx]))
    cols = {k: np.concatenate(vs) for k, vs in out.items()}
    return (
        (
            cols,
            np.concatenate(unclipped_all).reshape(-1, 4),
            np.concatenate(visible_all),
            np.concatenate(index_all).astype(np.int64),
        ),
        drawn,
    )


def _visible_lane_length(
    world: World, camera: Camera, size: tuple[int, int], probe: np.ndarray, parked: bool
) -> float:
    """Mean length of (parked or moving) lanes inside the image over the ``probe`` frames, px."""
    pts = [
        lane.origin + np.arange(0, lane.length, 4.0)[:, None] * lane.direction
        for lane in world.lanes
        if lane.parked == parked
    ]
    if not pts:
        return 0.0
    p = np.concatenate(pts)  # (P, 2) world px, one point per 4 px of lane
    w, h = size
    count = 0
    for t in probe:
        q = p @ camera.affine[t, :, :2].T + camera.affine[t, :, 2]
        count += int(((q[:, 0] >= 0) & (q[:, 0] < w) & (q[:, 1] >= 0) & (q[:, 1] < h)).sum())
    return 4.0 * count / len(probe)


def _box_sums(integral: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Sums of a (H+1, W+1) integral image over integer ``x1, y1, x2, y2`` boxes."""
    x1, y1, x2, y2 = boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3]
    return (integral[y2, x2] - integral[y1, x2] - integral[y2, x1] + integral[y1, x1]).astype(
        np.float64
    )
