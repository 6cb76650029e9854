"""The moving objects of one synthetic sequence: classes, sizes, looks, trajectories, drawing.

Vehicles drive along lanes, pedestrians wander on walkable ground. Sizes are world pixels
(image pixels at zoom 1). Every object has a look of its own (colour, stripes, roof mark) for
ReID, except deliberate look-alike pairs that copy another nearby object of the same class.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stcmot.synth.scene import CAR_COLOR_P, CAR_COLORS, World, fill

# VisDrone categories.
PEDESTRIAN, PEOPLE, BICYCLE, CAR, VAN, TRUCK, TRICYCLE, AWNING_TRICYCLE, BUS, MOTOR = range(1, 11)

# (length along the heading, width) in px at zoom 1; persons are (width, height) upright.
SIZES = {
    PEDESTRIAN: (4.5, 10.0),
    PEOPLE: (7.0, 8.0),
    BICYCLE: (9.0, 3.5),
    CAR: (20.0, 10.0),
    VAN: (24.0, 11.5),
    TRUCK: (34.0, 12.5),
    TRICYCLE: (13.0, 7.5),
    AWNING_TRICYCLE: (14.0, 8.5),
    BUS: (44.0, 12.5),
    MOTOR: (10.0, 4.5),
}
_INNER_MIX = ([CAR, VAN, TRUCK, BUS], [0.66, 0.16, 0.1, 0.08])
_KERB_MIX = (
    [CAR, VAN, TRUCK, BUS, MOTOR, BICYCLE, TRICYCLE, AWNING_TRICYCLE],
    [0.46, 0.1, 0.04, 0.04, 0.2, 0.07, 0.05, 0.04],
)
PERSONS = (PEDESTRIAN, PEOPLE)


@dataclass
class Actors:
    """All objects of one sequence (N objects, T frames).

    Attributes:
        category: (N,) int16 VisDrone category.
        elevated: (N,) bool, on the elevated road (drawn above the cover layer, never occluded).
        half: (N, 2) float64 half extents along the heading and across it, world px.
        heading: (N, 2) float64 unit heading (persons: (1, 0), they stand upright).
        center: (T, N, 2) float64 world position of each object in each frame.
        body, accent, mark_color: (N, 3) float64 BGR colours.
        pattern: (N,) int8, 0 plain, 1 long stripe, 2 cross stripes, 3 two-tone.
        mark: (N,) int8 roof mark position, 0 none, 1 front, 2 middle, 3 rear.
        lookalikes: (P, 2) int64 object index pairs, the second copies the look of the first.
        parked: (N,) bool, stationary vehicles along side streets (no lights at night).
    """

    category: np.ndarray
    elevated: np.ndarray
    half: np.ndarray
    heading: np.ndarray
    center: np.ndarray
    body: np.ndarray
    accent: np.ndarray
    mark_color: np.ndarray
    pattern: np.ndarray
    mark: np.ndarray
    lookalikes: np.ndarray
    parked: np.ndarray

    def __len__(self) -> int:
        return int(self.category.shape[0])


def _lane_profile(rng: np.random.Generator, frames: int, speed: float) -> np.ndarray:
    """(T,) cumulative distance driven by a lane's traffic; some lanes stop and go."""
    t = np.arange(frames, dtype=np.float64)
    v = speed * (
        1 + 0.15 * np.sin(2 * np.pi * t / rng.uniform(60, 200) + rng.uniform(0, 2 * np.pi))
    )
    if rng.random() < 0.3:  # a red light or a jam: the whole lane stops, so gaps are kept
        start, length = rng.uniform(-20, frames), rng.uniform(20, 90)
        ramp = np.clip(np.minimum(t - start, start + length - t) / 8.0, 0, 1)
        v = v * (1 - ramp)
    return np.concatenate([[0.0], np.cumsum(v[:-1])])


def _colors(rng, n, kind: str) -> np.ndarray:
    """(n, 3) float64 BGR: a car palette, or any hue for clothes, buses and marks."""
    if n == 0:
        return np.zeros((0, 3))
    if kind == "car":
        idx = rng.choice(len(CAR_COLORS), size=n, p=CAR_COLOR_P)
        return np.clip(CAR_COLORS[idx] + rng.normal(0, 10, (n, 3)), 0, 255)
    hsv = np.stack(
        [rng.uniform(0, 180, n), rng.uniform(40, 210, n), rng.uniform(55, 235, n)], -1
    ).astype(np.uint8)[:, None, :]
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[:, 0, :].astype(np.float64)


def make_actors(
    rng: np.random.Generator,
    world: World,
    frames: int,
    spacing: float,
    parked_fill: float,
    num_persons: int,
    person_region: np.ndarray,
    lookalike_fraction: float,
) -> Actors:
    """Populate the lanes with vehicle streams and the walkable ground with persons.

    Args:
        rng: the sequence's object stream.
        world: the drawn world (lanes, walkable mask).
        frames: T.
        spacing: mean distance between the centres of successive moving vehicles, px.
        parked_fill: share of parking places along side streets that hold a vehicle.
        num_persons: number of pedestrians and people.
        person_region: (Hw, Ww) bool, where persons may start (walkable ground the camera sees).
        lookalike_fraction: share of objects that copy the look of a nearby object.
    """
    t = np.arange(frames, dtype=np.float64)
    cats, elev, halves, heads, centers, roads, parked = [], [], [], [], [], [], []

    def add(cat, half, lane, pos, lateral):
        parked.append(lane.parked)
        normal = np.array([-lane.direction[1], lane.direction[0]])
        centers.append(lane.origin + pos[:, None] * lane.direction + lateral * normal)  # (T, 2)
        cats.append(cat)
        elev.append(lane.elevated)
        halves.append(half)
        heads.append(lane.direction)
        roads.append(lane.road)

    def size(cat):
        length, width = SIZES[cat]
        return np.array([length * rng.uniform(0.9, 1.1) / 2, width * rng.uniform(0.93, 1.07) / 2])

    for lane in world.lanes:
        if lane.parked:  # stationary vehicles along a side street kerb
            s = rng.uniform(2, 12)
            while True:
                cat = int(rng.choice([CAR, CAR, CAR, VAN, TRICYCLE]))
                half = size(cat)
                if s + 2 * half[0] > lane.length:
                    break
                if rng.random() < parked_fill:
                    add(cat, half, lane, np.full(frames, s + half[0]), rng.normal(0, 0.5))
                s += 2 * half[0] + rng.uniform(2, 8)
            continue
        speed = (
            rng.uniform(2.0, 3.6)
            if lane.elevated
            else (rng.uniform(0.8, 1.8) if lane.kerb else rng.uniform(1.4, 2.8))
        )
        driven = _lane_profile(rng, frames, speed)  # (T,)
        mix = _KERB_MIX if lane.kerb else _INNER_MIX
        s = lane.length + 30.0 - rng.uniform(0, spacing)
        prev_half = 0.0
        end = -driven[-1] - 40.0
        while s > end:
            cat = int(rng.choice(mix[0], p=mix[1]))
            half = size(cat)
            s -= prev_half + half[0]
            prev_half = half[0]
            wobble = rng.uniform(0, 1.5) * np.sin(
                2 * np.pi * t / rng.uniform(40, 120) + rng.uniform(0, 6.3)
            )
            lateral = rng.normal(0, 0.6) if cat not in (MOTOR, BICYCLE) else rng.uniform(-3.5, 3.5)
            add(cat, half, lane, s + driven + wobble, lateral)
            s -= 6.0 + rng.exponential(max(spacing - 2 * half[0] - 6.0, 2.0))
    num_v = len(cats)

    # Persons: most start on sidewalks, heading along them; some anywhere walkable.
    h, w = world.walkable.shape
    region = person_region & world.walkable
    ys, xs = np.nonzero(region & world.sidewalk)
    ya, xa = np.nonzero(region)
    if len(xa) == 0:
        num_persons = 0
    on_side = (rng.random(num_persons) < 0.6) & (len(xs) > 0)
    pick_s = rng.integers(0, max(len(xs), 1), num_persons)
    pick_a = rng.integers(0, max(len(xa), 1), num_persons)
    xs, ys = (xs, ys) if len(xs) else (xa, ya)
    pos = np.where(
        on_side[:, None],
        np.stack([xs[pick_s % len(xs)], ys[pick_s % len(xs)]], -1) if num_persons else 0,
        np.stack([xa[pick_a], ya[pick_a]], -1) if num_persons else 0,
    ).astype(np.float64).reshape(num_persons, 2) + rng.random((num_persons, 2))
    pcat = np.where(rng.random(num_persons) < 0.15, PEOPLE, PEDESTRIAN)
    speed = np.where(
        pcat == PEOPLE, rng.uniform(0, 0.12, num_persons), rng.uniform(0.12, 0.4, num_persons)
    )
    speed[rng.random(num_persons) < 0.2] = 0.0  # standing
    angle = np.where(
        on_side,
        world.main_angle + np.pi * rng.integers(0, 2, num_persons),
        rng.uniform(0, 2 * np.pi, num_persons),
    )
    angle += rng.normal(0, 0.2, num_persons)
    ptrack = np.empty((frames, num_persons, 2))
    for k in range(frames):  # vectorized over persons; bounce off non-walkable ground
        ptrack[k] = pos
        angle += rng.normal(0, 0.12, num_persons)
        step = speed[:, None] * np.stack([np.cos(angle), np.sin(angle)], -1)
        nxt = pos + step
        xi, yi = nxt[:, 0].astype(int), nxt[:, 1].astype(int)
        inside = (nxt[:, 0] >= 0) & (nxt[:, 1] >= 0) & (xi < w) & (yi < h)
        ok = inside & world.walkable[np.clip(yi, 0, h - 1), np.clip(xi, 0, w - 1)]
        pos = np.where(ok[:, None], nxt, pos)
        angle = np.where(ok, angle, angle + np.pi + rng.normal(0, 0.5, num_persons))
    psize = np.array([SIZES[c] for c in pcat]).reshape(-1, 2) * rng.uniform(
        0.88, 1.12, (num_persons, 1)
    )

    n = num_v + num_persons
    category = np.concatenate([np.array(cats, np.int16), pcat.astype(np.int16)])
    center = np.concatenate(
        [np.stack(centers, 1) if num_v else np.zeros((frames, 0, 2)), ptrack], axis=1
    )  # (T, N, 2)
    half = np.concatenate([np.array(halves).reshape(-1, 2), psize / 2])
    heading = np.concatenate(
        [np.array(heads).reshape(-1, 2), np.tile([1.0, 0.0], (num_persons, 1))]
    )
    elevated = np.concatenate([np.array(elev, bool), np.zeros(num_persons, bool)])

    vehicle = np.arange(n) < num_v
    body = np.where(vehicle[:, None], _colors(rng, n, "car"), _colors(rng, n, "person"))
    bus_like = np.isin(category, [BUS, TRUCK, TRICYCLE, AWNING_TRICYCLE])
    body[bus_like] = _colors(rng, int(bus_like.sum()), "person")
    accent = np.where(
        vehicle[:, None],
        _colors(rng, n, "person"),
        np.clip(
            np.array([60, 55, 50])
            + rng.normal(0, 25, (n, 3)) * [1, 1, 1]
            + rng.choice([0, 80], (n, 1)) * [1, 0.3, 0],
            0,
            255,
        ),
    )
    mark_color = _colors(rng, n, "person")
    pattern = rng.choice(4, size=n, p=[0.45, 0.2, 0.15, 0.2]).astype(np.int8)
    mark = rng.choice(4, size=n, p=[0.4, 0.2, 0.2, 0.2]).astype(np.int8)

    # Look-alikes: copy the look (and size) of a nearby object of the same class.
    pairs = []
    want = int(round(lookalike_fraction * n / 2))
    road = np.array(roads + [-2] * num_persons)
    start = center[0]
    free = np.ones(n, bool)  # each object in at most one pair
    for j in rng.permutation(n)[: want * 3]:
        if len(pairs) >= want:
            break
        if not free[j]:
            continue
        same = (category == category[j]) & free & (np.arange(n) != j)
        if vehicle[j]:
            same &= road == road[j]
        near = same & (np.linalg.norm(start - start[j], axis=1) < (300 if vehicle[j] else 80))
        cand = np.flatnonzero(near)
        if len(cand) == 0:
            continue
        i = int(rng.choice(cand))
        for arr in (body, accent, mark_color, pattern, mark):
            arr[j] = arr[i]
        half[j] = half[i]
        free[[i, j]] = False
        pairs.append((i, int(j)))
    return Actors(
        category=category,
        elevated=elevated,
        half=half,
        heading=heading,
        center=center,
        body=body,
        accent=accent,
        mark_color=mark_color,
        pattern=pattern,
        mark=mark,
        lookalikes=np.array(pairs, np.int64).reshape(-1, 2),
        parked=np.concatenate([np.array(parked, bool), np.zeros(num_persons, bool)]),
    )


def _local(c: np.ndarray, u: np.ndarray, half: np.ndarray, pts) -> np.ndarray:
    """Object-frame points (x forward, y left, both in [-1, 1]) to canvas coordinates."""
    p = np.asarray(pts, np.float64)
    v = np.array([-u[1], u[0]])
    return c + (p[:, :1] * half[0]) * u + (p[:, 1:] * half[1]) * v


def _box(x0, x1, y0, y1):
    return [(x1, y0), (x0, y0), (x0, y1), (x1, y1)]


_BODY = [
    (1, -0.75),
    (0.88, -1),
    (-0.92, -1),
    (-1, -0.85),
    (-1, 0.85),
    (-0.92, 1),
    (0.88, 1),
    (1, 0.75),
]
# A van is boxier than a car: nearly square corners.
_VAN_BODY = [
    (1, -0.88),
    (0.95, -1),
    (-0.97, -1),
    (-1, -0.94),
    (-1, 0.94),
    (-0.97, 1),
    (0.95, 1),
    (1, 0.88),
]
_DARK = (38, 40, 44)
_SHADOW = (34, 36, 38)


def draw_actor(img: np.ndarray, a: Actors, k: int, c: np.ndarray, dim: float, night: bool) -> None:
    """Draw object ``k`` centred at canvas point ``c``; colours are scaled by ``dim``."""
    cat = int(a.category[k])
    half = a.half[k]
    body = tuple(a.body[k] * dim)
    accent = tuple(a.accent[k] * dim)
    markc = tuple(a.mark_color[k] * dim)
    if cat in PERSONS:
        hx, hy = half
        fill(
            img,
            [
                (c[0] + 0.6 * hx + 1, c[1] + 0.2 * hy),
                (c[0] + 1.6 * hx, c[1] + hy),
                (c[0] - 0.4 * hx, c[1] + hy),
                (c[0] - hx + 1, c[1] + 0.2 * hy),
            ],
            _SHADOW,
        )
        if cat == PEOPLE:  # seated or crouching: a squat torso, legs folded forward
            side = 1.0 if k % 2 else -1.0  # which way the person faces
            torso = _box(
                c[0] + 0.15 * side * hx, c[0] - 0.75 * side * hx, c[1] - 0.45 * hy, c[1] + 0.4 * hy
            )
            legs = _box(
                c[0] - 0.2 * side * hx, c[0] + side * hx, c[1] + 0.35 * hy, c[1] + 0.85 * hy
            )
            fill(img, torso, body)
            fill(img, legs, accent)
            head = (c[0] - 0.3 * side * hx, c[1] - 0.68 * hy)
        else:  # standing or walking: torso over legs
            fill(img, _box(c[0] + hx, c[0] - hx, c[1] - 0.55 * hy, c[1] + 0.25 * hy), body)
            fill(img, _box(c[0] + 0.8 * hx, c[0] - 0.8 * hx, c[1] + 0.25 * hy, c[1] + hy), accent)
            head = (c[0], c[1] - 0.75 * hy)
        cv2.circle(
            img,
            (int(head[0] * 16), int(head[1] * 16)),
            int(0.45 * hx * 16 + 8),
            markc if a.mark[k] else (30 * dim, 35 * dim, 45 * dim),
            -1,
            cv2.LINE_AA,
            4,
        )
        return
    u = a.heading[k]
    fill(img, _local(c + (1.2, 1.6), u, half, _BODY), _SHADOW)
    if cat in (MOTOR, BICYCLE):
        fill(
            img,
            _local(c, u, half, _box(-1, 1, -0.45, 0.45)),
            (50 * dim, 50 * dim, 55 * dim) if cat == MOTOR else (90 * dim, 90 * dim, 95 * dim),
        )
        fill(img, _local(c, u, half, _box(-0.45, 0.25, -0.95, 0.95)), body)  # rider
        cv2.circle(
            img,
            tuple(int(x * 16) for x in _local(c, u, half, [(-0.05, 0)])[0]),
            16 + 8,
            markc if a.mark[k] else _DARK,
            -1,
            cv2.LINE_AA,
            4,
        )
    else:
        fill(img, _local(c, u, half, _VAN_BODY if cat == VAN else _BODY), body)
        if cat == VAN:  # a light flat roof from the windscreen to the rear doors
            roof = tuple(0.7 * np.asarray(body) + 0.3 * 235 * dim)
            fill(img, _local(c, u, half, _box(-0.94, 0.6, -0.84, 0.84)), roof)
        if cat == TRUCK:
            fill(img, _local(c, u, half, _box(-0.98, 0.55, -0.97, 0.97)), accent)  # cargo box
        elif cat in (TRICYCLE, AWNING_TRICYCLE):
            fill(img, _local(c, u, half, _box(-0.95, 0.2, -0.95, 0.95)), accent)
            if cat == AWNING_TRICYCLE:
                for x in (-0.75, -0.35, 0.05):
                    fill(img, _local(c, u, half, _box(x, x + 0.18, -0.95, 0.95)), markc)
        elif a.pattern[k] == 1:
            fill(img, _local(c, u, half, _box(-1, 1, -0.22, 0.22)), accent)
        elif a.pattern[k] == 2:
            for x in (-0.55, 0.0):
                fill(img, _local(c, u, half, _box(x - 0.1, x + 0.1, -1, 1)), accent)
        elif a.pattern[k] == 3:
            fill(img, _local(c, u, half, _box(-0.98, -0.1, -0.98, 0.98)), accent)
        if cat == CAR:  # a long bonnet, windscreen and rear window
            fill(img, _local(c, u, half, _box(0.4, 0.68, -0.85, 0.85)), _DARK)  # windscreen
            fill(img, _local(c, u, half, _box(-0.8, -0.66, -0.8, 0.8)), _DARK)
        elif cat == VAN:  # a short bonnet, a windscreen near the front, no rear window
            fill(img, _local(c, u, half, _box(0.62, 0.86, -0.88, 0.88)), _DARK)
            for y in (-0.72, 0.72):  # roof rails
                fill(img, _local(c, u, half, _box(-0.9, 0.5, y - 0.06, y + 0.06)), _DARK)
        elif cat == BUS:
            for y in (-0.9, 0.9):
                fill(
                    img, _local(c, u, half, _box(-0.9, 0.85, y - 0.1, y + 0.1)), _DARK
                )  # side windows
            fill(img, _local(c, u, half, _box(0.88, 0.97, -0.85, 0.85)), _DARK)
        elif cat == TRUCK:
            fill(img, _local(c, u, half, _box(0.78, 0.92, -0.85, 0.85)), _DARK)
        if a.mark[k] and cat not in (TRICYCLE, AWNING_TRICYCLE):
            x = {1: 0.15, 2: -0.15, 3: -0.5}[int(a.mark[k])]
            fill(img, _local(c, u, half, _box(x - 0.12, x + 0.12, -0.45, 0.45)), markc)
    if night and not a.parked[k]:  # head and tail lights
        for y in (-0.7, 0.7):
            hl = _local(c, u, half, [(1.02, y), (-1.0, y)])
            cv2.circle(
                img, tuple(int(x * 16) for x in hl[0]), 14, (225, 245, 255), -1, cv2.LINE_AA, 4
            )
            cv2.circle(
                img, tuple(int(x * 16) for x in hl[1]), 10, (40, 40, 210), -1, cv2.LINE_AA, 4
            )


def draw_headlight_cone(img: np.ndarray, a: Actors, k: int, c: np.ndarray) -> None:
    """The lit patch of road ahead of a vehicle at night (drawn before the vehicles)."""
    if int(a.category[k]) in PERSONS or a.parked[k]:
        return
    u = a.heading[k]
    half = a.half[k]
    reach = 1.0 + 18.0 / half[0]
    pts = _local(c, u, half, [(1.0, -0.8), (1.0, 0.8), (reach, 1.8), (reach, -1.8)])
    fill(img, pts, (44, 52, 58))
