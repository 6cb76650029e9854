"""The static world of one synthetic sequence and the drone camera flying over it.

Everything here is in *world* pixels: the world is a large canvas drawn once per sequence, and
each frame is one affine view of it (``camera.affine[t]`` maps world to image pixels). At
zoom 1 one world pixel is one image pixel, so the sizes below are image sizes at zoom 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

LANE_WIDTH = 13.0  # px at zoom 1; a car is about 20 x 10
_SHIFT = 4  # fixed-point bits for sub-pixel cv2 drawing
_ONE = 1 << _SHIFT


def fixed(points: np.ndarray) -> np.ndarray:
    """Float ``(..., 2)`` pixel coordinates as cv2 fixed-point int32 (``shift=_SHIFT``)."""
    return np.round(np.asarray(points, np.float64) * _ONE).astype(np.int32)


def fill(img: np.ndarray, points: np.ndarray, color, aa: bool = True) -> None:
    """Fill one convex polygon given as float ``(K, 2)`` pixel coordinates."""
    cv2.fillConvexPoly(
        img, fixed(points), color, lineType=cv2.LINE_AA if aa else cv2.LINE_8, shift=_SHIFT
    )


def oriented_rect(center, u, half_u: float, half_v: float) -> np.ndarray:
    """(4, 2) corners of a rectangle with half extents along unit ``u`` and its normal."""
    c = np.asarray(center, np.float64)
    u = np.asarray(u, np.float64)
    v = np.array([-u[1], u[0]])
    return np.stack(
        [
            c + half_u * u + half_v * v,
            c - half_u * u + half_v * v,
            c - half_u * u - half_v * v,
            c + half_u * u - half_v * v,
        ]
    )


# ----------------------------------------------------------------------------- camera


@dataclass(frozen=True)
class Camera:
    """The drone camera of one sequence.

    Attributes:
        affine: (T, 2, 3) float64, world -> image pixels for each frame (``x_img = A @ x + b``).
        zoom: (T,) float64, image pixels per world pixel.
        world_size: ``(width, height)`` of the world canvas the views stay inside.
    """

    affine: np.ndarray
    zoom: np.ndarray
    world_size: tuple[int, int]

    def footprint(self, t: int, size: tuple[int, int]) -> np.ndarray:
        """(4, 2) world coordinates of the image corners of frame index ``t``."""
        w, h = size
        a = self.affine[t, :, :2]
        b = self.affine[t, :, 2]
        img = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float64)
        return (img - b) @ np.linalg.inv(a).T


def camera_path(
    rng: np.random.Generator,
    size: tuple[int, int],
    frames: int,
    difficulty: float,
    speed: float | None,
) -> Camera:
    """A smooth pan with slow zoom, slight rotation and small shake.

    The pan is a long sinusoid (a straight-looking sweep over short sequences, a slow
    back-and-forth over long ones) so the world stays bounded for any length. ``speed`` is the
    peak pan speed in image pixels per frame (None: from ``difficulty``).
    """
    w, h = size
    t = np.arange(frames, dtype=np.float64)
    zoom0 = rng.uniform(0.9, 1.15)
    zoom_amp = 0.04 + 0.12 * difficulty
    zoom = zoom0 * np.exp(
        zoom_amp * np.sin(2 * np.pi * t / rng.uniform(120, 300) + rng.uniform(0, 2 * np.pi))
    )
    angle0 = np.deg2rad(rng.uniform(-4, 4))
    angle_amp = np.deg2rad(1.0 + 4.0 * difficulty)
    angle = angle0 + angle_amp * np.sin(
        2 * np.pi * t / rng.uniform(150, 400) + rng.uniform(0, 2 * np.pi)
    )

    speed_img = (0.6 + 4.0 * difficulty) if speed is None else float(speed)
    amp = 0.45 * max(w, h) / zoom0  # world px
    omega = speed_img / zoom0 / amp  # rad per frame so that the peak speed is speed_img
    beta = rng.uniform(0, 2 * np.pi)
    e = np.array([np.cos(beta), np.sin(beta)])
    e_perp = np.array([-e[1], e[0]])
    phase = rng.uniform(-0.8, 0.8)
    center = (
        np.sin(omega * t + phase)[:, None] * amp * e
        + (0.1 * amp * np.sin(2.3 * omega * t + rng.uniform(0, 2 * np.pi)))[:, None] * e_perp
    )  # (T, 2)
    center += rng.normal(0.0, 0.15 + 0.6 * difficulty, (frames, 2)) / zoom0  # hand-held shake

    cos, sin = np.cos(angle), np.sin(angle)
    a = (
        np.stack([np.stack([cos, -sin], -1), np.stack([sin, cos], -1)], -2) * zoom[:, None, None]
    )  # (T, 2, 2)
    img_corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float64) - [w / 2, h / 2]
    inv = np.linalg.inv(a)  # (T, 2, 2)
    foot = center[:, None, :] + np.einsum("tij,kj->tki", inv, img_corners)  # (T, 4, 2)
    margin = 24.0 + 0.15 * max(w, h) / zoom0  # context around the flown area
    lo = foot.reshape(-1, 2).min(0) - margin
    hi = foot.reshape(-1, 2).max(0) + margin
    center -= lo
    world = np.ceil(hi - lo).astype(int)
    b = np.array([w / 2, h / 2]) - np.einsum("tij,tj->ti", a, center)  # (T, 2)
    affine = np.concatenate([a, b[:, :, None]], axis=2)  # (T, 2, 3)
    return Camera(affine=affine, zoom=zoom, world_size=(int(world[0]), int(world[1])))


# ----------------------------------------------------------------------------- world


@dataclass(frozen=True)
class Lane:
    """One traffic lane: vehicles sit at ``origin + s * direction`` for s in ``[0, length]``."""

    origin: np.ndarray  # (2,) world px
    direction: np.ndarray  # (2,) unit vector
    length: float  # px
    kerb: bool  # outermost lane (slow traffic, two-wheelers)
    elevated: bool  # on the elevated road, drawn above the cover layer
    road: int  # index of the road it belongs to
    parked: bool = False  # a kerb of a side street: stationary vehicles


@dataclass
class World:
    """The drawn world of one sequence.

    Attributes:
        ground: (Hw, Ww, 3) uint8 BGR, everything below the objects.
        cover: (Hw, Ww, 3) uint8 BGR, the scene elements drawn *over* ground objects (tree
            canopies, the elevated road, foot bridges); valid where ``cover_mask``.
        cover_mask: (Hw, Ww) uint8, 255 where ``cover`` hides what is below.
        walkable: (Hw, Ww) bool, where pedestrians may stand (no road, building, ignored area).
        sidewalk: (Hw, Ww) bool, sidewalks (where most pedestrians start).
        lanes: the traffic lanes.
        ignore_quads: (K, 4, 2) float64, world corners of the ignored (crowded) regions.
        lamps: (L, 2) float64, street lamp positions (light pools at night).
    """

    ground: np.ndarray
    cover: np.ndarray
    cover_mask: np.ndarray
    walkable: np.ndarray
    sidewalk: np.ndarray
    lanes: list[Lane] = field(default_factory=list)
    ignore_quads: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 2)))
    lamps: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    main_angle: float = 0.0


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cell: int) -> np.ndarray:
    """(H, W) float32 smooth noise in about [0, 1] with features of ``cell`` pixels."""
    h, w = shape
    gh, gw = h // cell + 3, w // cell + 3
    grid = rng.random((gh, gw), dtype=np.float32)
    big = cv2.resize(grid, (gw * cell, gh * cell), interpolation=cv2.INTER_CUBIC)
    return big[cell : cell + h, cell : cell + w]


def _segment_in_box(
    p: np.ndarray, d: np.ndarray, size: tuple[int, int], pad: float
) -> tuple[float, float]:
    """Parameter range ``[s0, s1]`` of the line ``p + s d`` inside the padded world box."""
    lo = np.array([-pad, -pad])
    hi = np.array([size[0] + pad, size[1] + pad])
    s0, s1 = -np.inf, np.inf
    for k in range(2):
        if abs(d[k]) < 1e-9:
            continue
        a, b = (lo[k] - p[k]) / d[k], (hi[k] - p[k]) / d[k]
        s0, s1 = max(s0, min(a, b)), min(s1, max(a, b))
    return float(s0), float(s1)


_GRASS = np.array([62, 112, 80], np.float32)  # BGR
_DIRT = np.array([95, 120, 138], np.float32)
_CONCRETE = np.array([132, 136, 138], np.float32)
_PAVING = np.array([158, 162, 166], np.float32)
_ASPHALT = (70, 72, 74)
_SIDEWALK = (150, 154, 158)
_WHITE = (225, 228, 230)
_YELLOW = (60, 190, 225)


def _ground_texture(rng: np.random.Generator, size: tuple[int, int]) -> np.ndarray:
    """(Hw, Ww, 3) uint8 land-use texture: concrete, paving, grass and dirt patches."""
    w, h = size
    land = 0.65 * _value_noise(rng, (h, w), 160) + 0.35 * _value_noise(rng, (h, w), 48)
    soil = _value_noise(rng, (h, w), 64)
    grass = np.clip((land - 0.55) * 6.0, 0, 1)[..., None]  # (H, W, 1)
    paving = np.clip((0.42 - land) * 6.0, 0, 1)[..., None]
    dirt = np.clip((soil - 0.6) * 4.0, 0, 1)[..., None]
    base = _CONCRETE * (1 - paving) + _PAVING * paving
    base = base * (1 - grass) + (_GRASS * (1 - dirt) + _DIRT * dirt) * grass
    detail = (_value_noise(rng, (h, w), 6) - 0.5) * 34 + (_value_noise(rng, (h, w), 20) - 0.5) * 22
    return np.clip(base + detail[..., None], 0, 255).astype(np.uint8)


def build_world(
    rng: np.random.Generator, size: tuple[int, int], difficulty: float, ignored_regions: int | None
) -> World:
    """Draw the ground, roads, buildings, trees, bridges and ignored regions of one world."""
    w, h = size
    ground = _ground_texture(rng, size)
    cover = np.zeros_like(ground)
    cover_mask = np.zeros((h, w), np.uint8)
    road_mask = np.zeros((h, w), np.uint8)
    side_mask = np.zeros((h, w), np.uint8)
    block_mask = np.zeros((h, w), np.uint8)  # buildings and ignored regions
    lanes: list[Lane] = []
    lamps: list[np.ndarray] = []
    center = np.array([w / 2, h / 2])

    # Parallel ground roads (they never cross, so vehicles never drive through each other).
    alpha = rng.uniform(0, np.pi)
    d = np.array([np.cos(alpha), np.sin(alpha)])
    n = np.array([-d[1], d[0]])
    extent = abs(n[0]) * w + abs(n[1]) * h  # world extent across the roads
    num_roads = int(np.clip(rng.integers(1, 3) + extent // 700, 1, 4))
    roads = []  # (offset, lanes, half width, sidewalk width)
    for _ in range(num_roads * 6):
        if len(roads) == num_roads:
            break
        n_lanes = int(rng.choice([2, 4, 4, 6], p=[0.3, 0.4, 0.2, 0.1]))
        half = n_lanes * LANE_WIDTH / 2 + 2
        walk = rng.uniform(9, 15)
        off = (
            rng.uniform(-extent / 2 + half + 20, extent / 2 - half - 20)
            if extent > 2 * half + 40
            else 0.0
        )
        if all(abs(off - o) > half + hw + walk + ws + 60 for o, _, hw, ws in roads):
            roads.append((off, n_lanes, half, walk))
    roads.sort()

    # Side streets across the main roads, without traffic but with parked vehicles.
    along = abs(d[0]) * w + abs(d[1]) * h
    for _ in range(int(rng.integers(0, 2) + along // 500)):
        q = center + rng.uniform(-0.45, 0.45) * along * d
        s0, s1 = _segment_in_box(q, n, size, 40)
        mid, hl = q + (s0 + s1) / 2 * n, (s1 - s0) / 2
        fill(side_mask, oriented_rect(mid, n, hl, LANE_WIDTH + 8), 255, aa=False)
        fill(road_mask, oriented_rect(mid, n, hl, LANE_WIDTH), 255, aa=False)
        fill(ground, oriented_rect(mid, n, hl, LANE_WIDTH + 8), _SIDEWALK)
        fill(ground, oriented_rect(mid, n, hl, LANE_WIDTH), (78, 80, 82))
        cuts = sorted(
            [s0]
            + [x for off, _, half, _ in roads for x in (off - half - 22, off + half + 22)]
            + [s1]
        )
        # pieces between the main roads (cuts alternate free / road), both kerbs
        for a_, b_ in zip(cuts[0::2], cuts[1::2], strict=False):
            if b_ - a_ < 30:
                continue
            for side in (-1, 1):
                origin = q + a_ * n + side * (LANE_WIDTH - 5.5) * d
                lanes.append(Lane(origin, n * side, float(b_ - a_), True, False, -1, parked=True))
    road_lines = []
    for r, (off, n_lanes, half, walk) in enumerate(roads):
        p = center + off * n
        s0, s1 = _segment_in_box(p, d, size, 60)
        a, b = p + s0 * d, p + s1 * d
        mid = (a + b) / 2
        hl = (s1 - s0) / 2
        fill(side_mask, oriented_rect(mid, d, hl, half + walk), 255, aa=False)
        fill(road_mask, oriented_rect(mid, d, hl, half), 255, aa=False)
        fill(ground, oriented_rect(mid, d, hl, half + walk), _SIDEWALK)
        fill(ground, oriented_rect(mid, d, hl, half + 1.5), (120, 122, 124))  # kerb stones
        fill(ground, oriented_rect(mid, d, hl, half), _ASPHALT)
        _lane_markings(ground, a, b, d, n, n_lanes, half, rng)
        _crosswalks(ground, rng, p, d, n, s0, s1, half)
        for j in range(n_lanes):
            lateral = (j - (n_lanes - 1) / 2) * LANE_WIDTH  # right-hand traffic: +n side drives +d
            forward = lateral > 0
            direction = d if forward else -d
            origin = (a if forward else b) + lateral * n
            kerb = j in (0, n_lanes - 1)
            lanes.append(Lane(origin, direction, float(s1 - s0), kerb, False, r))
        for side in (-1, 1):
            s = s0 + rng.uniform(0, 60)
            while s < s1:
                lamps.append(p + s * d + side * (half + walk * 0.5) * n)
                s += rng.uniform(60, 95)
        road_lines.append((p, half, walk))
    ground_roads = len(roads)

    # Buildings: aligned with the roads, off road and sidewalk.
    num_buildings = int(w * h / 45000 * rng.uniform(0.6, 1.2))
    blocked = road_mask | side_mask
    for _ in range(num_buildings):
        for _try in range(8):
            c = rng.uniform([0, 0], [w, h])
            hu, hv = rng.uniform(14, 48), rng.uniform(14, 40)
            u = np.array([np.cos(alpha + rng.normal(0, 0.03)), np.sin(alpha + rng.normal(0, 0.03))])
            quad = oriented_rect(c, u, hu + 6, hv + 6)
            if not _free(quad, blocked):
                continue
            _draw_building(ground, rng, c, u, hu, hv)
            fill(block_mask, oriented_rect(c, u, hu + 2, hv + 2), 255, aa=False)
            fill(blocked, quad, 255, aa=False)
            break

    # Ignored regions: static crowded areas (parking lots, markets) the annotators skip.
    if ignored_regions is None:
        ignored_regions = int(rng.integers(0, 2) + (rng.random() < difficulty))
    quads = []
    for _ in range(ignored_regions):
        for _try in range(40):
            c = rng.uniform([0.15 * w, 0.15 * h], [0.85 * w, 0.85 * h])
            hu, hv = rng.uniform(35, 70), rng.uniform(22, 45)
            quad = oriented_rect(c, d, hu, hv)
            if not _free(oriented_rect(c, d, hu + 4, hv + 4), road_mask | block_mask):
                continue
            _draw_crowd(ground, rng, c, d, hu, hv)
            fill(block_mask, quad, 255, aa=False)
            quads.append(quad)
            break

    # Trees along the sidewalks (their canopies overhang the kerb lanes) and in parks.
    trees = []
    gap = 40.0 / (0.25 + difficulty)
    for p, half, walk in road_lines:
        s0, s1 = _segment_in_box(p, d, size, 20)
        for side in (-1, 1):
            s = s0 + rng.uniform(0, gap)
            while s < s1:
                r = rng.uniform(7, 13)
                off = half + walk * rng.uniform(0.2, 1.2)
                trees.append((*(p + s * d + side * off * n), r))
                s += rng.uniform(0.5, 1.5) * gap
    for _ in range(int(w * h / 250000 * (1 + 3 * difficulty))):
        c = rng.uniform([0, 0], [w, h])
        for _k in range(int(rng.integers(3, 9))):
            q = c + rng.normal(0, 18, 2)
            if 0 <= q[0] < w and 0 <= q[1] < h and not road_mask[int(q[1]), int(q[0])]:
                trees.append((q[0], q[1], rng.uniform(8, 15)))
    for x, y, r in trees:
        cv2.ellipse(
            ground,
            fixed((x + 0.3 * r, y + 0.35 * r)),
            fixed((r, 0.8 * r)),
            0,
            0,
            360,
            (40, 46, 44),
            -1,
            cv2.LINE_AA,
            _SHIFT,
        )
    for x, y, r in trees:
        _draw_tree(cover, cover_mask, rng, np.array([x, y]), r)

    # An elevated road across the ground roads: the strongest occluder, with its own traffic.
    if rng.random() < 0.3 + 0.6 * difficulty:
        beta = alpha + rng.uniform(np.deg2rad(55), np.deg2rad(125))
        e = np.array([np.cos(beta), np.sin(beta)])
        m = np.array([-e[1], e[0]])
        p = center + rng.uniform(-0.25, 0.25) * np.array([w, h]) * np.abs(m)
        n_lanes = int(rng.choice([2, 4]))
        half = n_lanes * LANE_WIDTH / 2 + 3
        s0, s1 = _segment_in_box(p, e, size, 60)
        mid = p + (s0 + s1) / 2 * e
        hl = (s1 - s0) / 2
        shadow = np.zeros((h, w), np.uint8)
        fill(shadow, oriented_rect(mid + [7, 9], e, hl, half), 255, aa=False)
        ground[shadow > 0] = (ground[shadow > 0] * 0.55).astype(np.uint8)
        fill(cover, oriented_rect(mid, e, hl, half), (128, 131, 133))
        fill(cover, oriented_rect(mid, e, hl, half - 2), (96, 98, 100))
        fill(cover_mask, oriented_rect(mid, e, hl, half), 255, aa=False)
        _lane_markings(cover, p + s0 * e, p + s1 * e, e, m, n_lanes, half - 2, rng)
        for j in range(n_lanes):
            lateral = (j - (n_lanes - 1) / 2) * LANE_WIDTH
            forward = lateral > 0
            origin = p + (s0 if forward else s1) * e + lateral * m
            lanes.append(
                Lane(origin, e if forward else -e, float(s1 - s0), False, True, ground_roads)
            )

    # Foot bridges over ground roads: narrow occluders vehicles pass under.
    for p, half, walk in road_lines:
        s0, s1 = _segment_in_box(p, d, size, -40)
        if rng.random() < difficulty and s1 > s0:
            c = p + rng.uniform(s0, s1) * d
            quad = oriented_rect(c, n, half + walk + 4, rng.uniform(3.5, 5))
            fill(cover, quad, (176, 178, 172))
            fill(cover_mask, quad, 255, aa=False)
            cv2.polylines(cover, [fixed(quad)], True, (120, 122, 120), 1, cv2.LINE_AA, _SHIFT)

    grain = rng.integers(-6, 7, (h, w), dtype=np.int16)[..., None]
    ground = np.clip(ground.astype(np.int16) + grain, 0, 255).astype(np.uint8)
    walkable = (road_mask == 0) & (block_mask == 0)
    return World(
        ground=ground,
        cover=cover,
        cover_mask=cover_mask,
        walkable=walkable,
        sidewalk=(side_mask > 0) & (road_mask == 0),
        lanes=lanes,
        ignore_quads=np.array(quads, np.float64).reshape(-1, 4, 2),
        lamps=np.array(lamps, np.float64).reshape(-1, 2),
        main_angle=float(alpha),
    )


def _free(quad: np.ndarray, mask: np.ndarray) -> bool:
    """Whether the polygon ``quad`` lies inside the world and touches no pixel of ``mask``."""
    h, w = mask.shape
    lo, hi = np.floor(quad.min(0)).astype(int), np.ceil(quad.max(0)).astype(int) + 1
    if (lo < 0).any() or hi[0] > w or hi[1] > h:
        return False
    roi = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), np.uint8)
    fill(roi, quad - lo, 1, aa=False)
    return not (roi & mask[lo[1] : hi[1], lo[0] : hi[0]]).any()


def _dashes(a: np.ndarray, b: np.ndarray, on: float, off: float, phase: float) -> list[np.ndarray]:
    length = float(np.linalg.norm(b - a))
    d = (b - a) / length
    starts = np.arange(phase, length, on + off)
    return [fixed(np.stack([a + s * d, a + min(s + on, length) * d])) for s in starts]


def _lane_markings(img, a, b, d, n, n_lanes: int, half: float, rng) -> None:
    """Edge lines, a double yellow centre line and dashed lane dividers."""
    aa = cv2.LINE_AA
    for side in (-1, 1):
        off = side * (half - 1.5) * n
        cv2.line(img, *map(tuple, fixed([a + off, b + off])), _WHITE, 1, aa, _SHIFT)
    if n_lanes >= 2:
        for side in (-1, 1):
            off = side * 1.0 * n
            cv2.line(img, *map(tuple, fixed([a + off, b + off])), _YELLOW, 1, aa, _SHIFT)
    dashes = []
    for j in range(1, n_lanes):
        lateral = (j - n_lanes / 2) * LANE_WIDTH
        if abs(lateral) < 1e-6:
            continue
        dashes += _dashes(a + lateral * n, b + lateral * n, 9, 11, rng.uniform(0, 20))
    if dashes:
        cv2.polylines(img, dashes, False, _WHITE, 1, aa, _SHIFT)


def _crosswalks(img, rng, p, d, n, s0, s1, half) -> None:
    for _ in range(int(rng.integers(0, 3))):
        c = p + rng.uniform(s0 + 80, max(s0 + 81, s1 - 80)) * d
        stripes = [fixed(oriented_rect(c + k * 4.0 * d, n, half - 1, 1.0)) for k in range(-3, 4)]
        for s in stripes:
            cv2.fillConvexPoly(img, s, _WHITE, cv2.LINE_AA, _SHIFT)


_ROOFS = np.array(
    [
        [150, 150, 150],
        [120, 124, 128],
        [70, 80, 150],
        [140, 110, 80],
        [180, 182, 184],
        [90, 100, 110],
        [60, 70, 120],
    ],
    np.float64,
)


def _draw_building(img, rng, c, u, hu, hv) -> None:
    roof = np.clip(_ROOFS[rng.integers(len(_ROOFS))] + rng.normal(0, 8, 3), 0, 255)
    fill(img, oriented_rect(c + [6, 7], u, hu, hv), (44, 48, 52))  # shadow
    fill(img, oriented_rect(c, u, hu, hv), tuple(roof * 0.75))
    fill(img, oriented_rect(c, u, hu - 2, hv - 2), tuple(roof))
    v = np.array([-u[1], u[0]])
    for _ in range(int(rng.integers(0, 4))):  # roof units
        q = c + rng.uniform(-0.7, 0.7) * hu * u + rng.uniform(-0.7, 0.7) * hv * v
        fill(
            img,
            oriented_rect(q, u, rng.uniform(2, 5), rng.uniform(2, 4)),
            tuple(np.clip(roof + 45, 0, 255)),
        )
    if rng.random() < 0.4:  # ridge line
        cv2.line(
            img,
            *map(tuple, fixed([c - (hu - 2) * u, c + (hu - 2) * u])),
            tuple(roof * 0.85),
            1,
            cv2.LINE_AA,
            _SHIFT,
        )


def _draw_crowd(img, rng, c, u, hu, hv) -> None:
    """A parking lot packed with cars, or a market square packed with people."""
    v = np.array([-u[1], u[0]])
    if rng.random() < 0.55:
        fill(img, oriented_rect(c, u, hu, hv), (88, 90, 92))
        for row in (-1, 1):  # two rows of bays, hatched by their stripes
            for k in np.arange(-hu + 6, hu - 6, 12.0):
                q = c + k * u + row * hv * 0.5 * v
                cv2.line(
                    img,
                    *map(tuple, fixed([q - 6 * u - hv * 0.45 * v, q - 6 * u + hv * 0.45 * v])),
                    _WHITE,
                    1,
                    cv2.LINE_AA,
                    _SHIFT,
                )
                if rng.random() < 0.85:
                    color = tuple(float(x) for x in _random_car_color(rng))
                    fill(img, oriented_rect(q, v, min(9.5, hv * 0.42), 4.6), (40, 42, 44))
                    fill(img, oriented_rect(q - [0.8, 0.8], v, min(9.0, hv * 0.4), 4.3), color)
    else:
        fill(img, oriented_rect(c, u, hu, hv), (170, 172, 176))
        count = int(4 * hu * hv / 40)
        pts = c + rng.uniform(-1, 1, (count, 1)) * hu * u + rng.uniform(-1, 1, (count, 1)) * hv * v
        grey = rng.integers(40, 200, (count, 1))
        cols = np.clip(grey + rng.normal(0, 28, (count, 3)), 0, 255)
        for q, col in zip(pts, cols, strict=True):
            fill(img, oriented_rect(q, (1, 0), 1.6, 3.2), tuple(float(x) for x in col))
            fill(img, oriented_rect(q - [0, 2.6], (1, 0), 1.0, 1.0), (30, 30, 35))
        for _ in range(int(hu * hv / 400)):  # stall awnings
            q = c + rng.uniform(-0.8, 0.8) * hu * u + rng.uniform(-0.8, 0.8) * hv * v
            fill(
                img,
                oriented_rect(q, u, rng.uniform(4, 8), rng.uniform(3, 6)),
                tuple(float(x) for x in rng.integers(40, 240, 3)),
            )


CAR_COLORS = np.array(
    [
        [235, 235, 235],
        [190, 192, 195],
        [35, 35, 38],
        [120, 122, 125],
        [40, 40, 190],
        [150, 80, 40],
        [100, 50, 30],
        [40, 200, 230],
        [60, 130, 60],
        [50, 80, 120],
        [30, 120, 230],
    ],
    np.float64,
)  # BGR: white, silver, black, grey, red, blue, dark blue, yellow, green, brown, orange
CAR_COLOR_P = np.array([0.22, 0.16, 0.16, 0.1, 0.08, 0.07, 0.05, 0.04, 0.04, 0.04, 0.04])


def _random_car_color(rng: np.random.Generator) -> np.ndarray:
    base = CAR_COLORS[rng.choice(len(CAR_COLORS), p=CAR_COLOR_P)]
    return np.clip(base + rng.normal(0, 10, 3), 0, 255)


def _draw_tree(cover, mask, rng, c, r) -> None:
    base = np.array([40, 92, 52]) + rng.normal(0, 10, 3)
    cv2.circle(mask, fixed(c), int(r * _ONE), 255, -1, cv2.LINE_8, _SHIFT)
    cv2.circle(
        cover, fixed(c), int(r * _ONE), tuple(np.clip(base * 0.7, 0, 255)), -1, cv2.LINE_AA, _SHIFT
    )
    for _ in range(5):
        q = c + rng.uniform(-0.45, 0.45, 2) * r
        rr = r * rng.uniform(0.3, 0.55)
        col = np.clip(base * rng.uniform(0.85, 1.3), 0, 255)
        cv2.circle(cover, fixed(q), int(rr * _ONE), tuple(col), -1, cv2.LINE_AA, _SHIFT)


def to_night(img: np.ndarray, light: np.ndarray | None) -> np.ndarray:
    """Darken and flatten a BGR image; ``light`` (H, W) float32 in [0, 1] adds warm lamp pools."""
    f = img.astype(np.float32)
    gain = np.full(img.shape[:2], 0.2, np.float32)[..., None] * np.array(
        [1.15, 1.0, 0.9], np.float32
    )
    if light is not None:
        gain = gain + light[..., None] * np.array([0.25, 0.5, 0.7], np.float32)
    return np.clip(f * gain + np.array([9, 6, 5], np.float32), 0, 255).astype(np.uint8)


def lamp_light(size: tuple[int, int], lamps: np.ndarray) -> np.ndarray:
    """(Hw, Ww) float32 in [0, 1]: soft light pools around the street lamps."""
    w, h = size
    f = 4  # draw at quarter resolution, then blur and upscale
    small = np.zeros((h // f + 1, w // f + 1), np.float32)
    for x, y in lamps:
        cv2.circle(small, (int(x / f), int(y / f)), 3, 1.0, -1)
    small = cv2.GaussianBlur(small, (0, 0), 4.0)
    small /= max(float(small.max()), 1e-6)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
