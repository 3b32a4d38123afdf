"""A seeded procedural 2-D world: corridors, rooms and open ground, with named, distinctly coloured
landmarks.

Everything solid is a vertical wall segment with a colour and a height, so the renderer only has to
intersect rays with segments. The world is built *around* a route (see ``routes.py``): wall pieces
that come within ``clearance_m`` of the route are dropped, which leaves doorways where the route
crosses a wall, and landmarks are placed next to the route's stops so that a stop "near the red
stall" really has the red stall in view.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lcvn_bench import portable_math as pm

#: Landmark kinds and their RGB colours. Hues are far apart and saturated (or, for the gray door
#: and white cabinet, far from every background colour) so a simple colour-threshold pass finds
#: them in frames. The background colours below are kept clearly distinct from all of these.
LANDMARK_PALETTE: dict[str, tuple[int, int, int]] = {
    "red stall": (200, 30, 30),
    "gray door": (128, 128, 128),
    "white cabinet": (248, 248, 248),
    "green tree": (30, 150, 40),
    "glass office": (90, 200, 225),
    "yellow sign": (240, 210, 20),
    "blue bench": (30, 60, 200),
    "brown crate": (150, 85, 35),
}

#: Heights (m) of each landmark kind; walls are ``WALL_HEIGHT_M``.
LANDMARK_HEIGHT_M: dict[str, float] = {
    "red stall": 2.2,
    "gray door": 2.1,
    "white cabinet": 1.8,
    "green tree": 4.5,
    "glass office": 2.8,
    "yellow sign": 1.6,
    "blue bench": 0.7,
    "brown crate": 0.9,
}

#: Footprint (width along x, depth along y) of each kind, metres (axis-aligned boxes).
LANDMARK_SIZE_M: dict[str, tuple[float, float]] = {
    "red stall": (1.6, 1.2),
    "gray door": (1.0, 0.25),
    "white cabinet": (0.8, 0.6),
    "green tree": (0.9, 0.9),
    "glass office": (3.0, 2.4),
    "yellow sign": (0.6, 0.3),
    "blue bench": (1.6, 0.6),
    "brown crate": (0.9, 0.9),
}

#: Background colours: low saturation, and values away from the gray door and white cabinet.
WALL_RGB: tuple[int, int, int] = (200, 172, 130)  # warm beige (saturation 0.35: never gray)
FLOOR_RGB: tuple[int, int, int] = (66, 58, 50)  # dark warm charcoal; lit tiles x1.25, still far below gray
SKY_TOP_RGB: tuple[int, int, int] = (120, 155, 220)  # mid blue, greener colours are landmarks
SKY_HORIZON_RGB: tuple[int, int, int] = (180, 200, 235)  # too blue to pass for the white cabinet
WALL_HEIGHT_M = 3.0


@dataclass(frozen=True)
class Landmark:
    """One named landmark: an axis-aligned box with a colour."""

    id: str  # unique in its world, e.g. "green_tree_2"
    kind: str  # a LANDMARK_PALETTE key, e.g. "green tree"
    center_xy_m: tuple[float, float]
    size_xy_m: tuple[float, float]
    height_m: float
    rgb: tuple[int, int, int]

    @property
    def name(self) -> str:
        return self.kind

    def segments(self) -> NDArray[np.float64]:
        """The box's four edges as (4, 4) rows of x0, y0, x1, y1."""
        cx, cy = self.center_xy_m
        hw, hd = self.size_xy_m[0] / 2, self.size_xy_m[1] / 2
        c = [(cx - hw, cy - hd), (cx + hw, cy - hd), (cx + hw, cy + hd), (cx - hw, cy + hd)]
        return np.array([(*c[i], *c[(i + 1) % 4]) for i in range(4)], dtype=np.float64)

    def to_json(self) -> dict[str, object]:
        return {
            "id": self.id,
            "name": self.kind,
            "rgb": list(self.rgb),
            "center_xy_m": [round(v, 4) for v in self.center_xy_m],
            "size_xy_m": list(self.size_xy_m),
            "height_m": self.height_m,
        }


@dataclass
class World:
    """Segments (x0, y0, x1, y1), with one colour, height and texture flag each, plus the landmarks."""

    segments: NDArray[np.float64]  # (S, 4)
    rgb: NDArray[np.uint8]  # (S, 3)
    height_m: NDArray[np.float64]  # (S,)
    is_wall: NDArray[np.bool_]  # (S,) walls get a panel texture, landmarks are plain
    landmarks: list[Landmark] = field(default_factory=list)
    bounds_m: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # xmin, ymin, xmax, ymax

    def landmark(self, landmark_id: str) -> Landmark:
        for lm in self.landmarks:
            if lm.id == landmark_id:
                return lm
        raise KeyError(landmark_id)


def _point_segment_distance(points: NDArray[np.float64], seg: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance of each point (P, 2) to each segment (S, 4): (P, S)."""
    a, b = seg[None, :, :2], seg[None, :, 2:]
    p = points[:, None, :]
    ab = b - a
    denom = np.maximum((ab**2).sum(-1), 1e-12)
    u = np.clip(((p - a) * ab).sum(-1) / denom, 0.0, 1.0)
    q = a + u[..., None] * ab
    return np.sqrt(((p - q) ** 2).sum(-1))


def _box_clear(
    center: NDArray[np.float64], size: tuple[float, float], route_xy: NDArray[np.float64], clearance: float
) -> bool:
    """True if an axis-aligned box keeps ``clearance`` from every route point."""
    d = np.abs(route_xy - center) - np.asarray(size) / 2
    outside = np.sqrt((np.maximum(d, 0.0) ** 2).sum(-1))
    return bool(outside.min() > clearance)


def _cut_wall(
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    keep_out: list[tuple[NDArray[np.float64], float]],
    piece_m: float = 0.5,
) -> list[tuple[float, float, float, float]]:
    """Split a wall into ``piece_m`` pieces, drop those within the clearance of any keep-out point
    set (points (P, 2), clearance m), and merge the surviving runs back together."""
    length = float(pm.hypot(x1 - x0, y1 - y0))
    n = max(1, round(length / piece_m))
    ts = np.linspace(0.0, 1.0, n + 1)
    pts = np.stack([x0 + (x1 - x0) * ts, y0 + (y1 - y0) * ts], axis=1)
    pieces = np.concatenate([pts[:-1], pts[1:]], axis=1)
    keep = np.ones(n, bool)
    for points, clearance in keep_out:
        if len(points):
            keep &= _point_segment_distance(points, pieces).min(axis=0) > clearance
    out: list[tuple[float, float, float, float]] = []
    start = None
    for i in range(n + 1):
        if i < n and keep[i]:
            if start is None:
                start = i
        elif start is not None:
            out.append((float(pts[start, 0]), float(pts[start, 1]), float(pts[i, 0]), float(pts[i, 1])))
            start = None
    return out


def build_world(
    route_xy: NDArray[np.float64],
    stops_xyyaw: NDArray[np.float64],
    seed: int,
    *,
    clearance_m: float = 0.9,
    open_ground: bool = False,
) -> tuple[World, list[str]]:
    """Build a world around a route; returns the world and, per stop, the id of the landmark placed
    in view of it.

    ``route_xy`` (P, 2): dense samples of the route. ``stops_xyyaw`` (K, 3): robot pose at each stop.
    The bounding box of the route plus a margin is split into three zones along x: corridors
    (parallel walls), rooms (a grid of walls) and open ground (trees, crates); ``open_ground=True``
    (off-road recordings) makes it all open ground.
    """
    rng = np.random.default_rng(seed)
    margin = 6.0
    xmin, ymin = route_xy.min(axis=0) - margin
    xmax, ymax = route_xy.max(axis=0) + margin
    span_x = xmax - xmin
    walls: list[tuple[float, float, float, float]] = []
    # Outer boundary: always kept whole (the route never comes near it thanks to the margin).
    walls += [
        (xmin, ymin, xmax, ymin),
        (xmax, ymin, xmax, ymax),
        (xmax, ymax, xmin, ymax),
        (xmin, ymax, xmin, ymin),
    ]
    inner: list[tuple[float, float, float, float]] = []
    if not open_ground:
        x_a, x_b = xmin + span_x / 3, xmin + 2 * span_x / 3
        # Corridors: walls parallel to x every ~4 m, with random door gaps.
        y = ymin + 4.0
        while y < ymax - 2.0:
            x = xmin
            while x < x_a:
                run = float(rng.uniform(4.0, 9.0))
                inner.append((x, y, min(x + run, x_a), y))
                x += run + float(rng.uniform(1.2, 2.0))
            y += float(rng.uniform(3.5, 5.0))
        # Rooms: a grid of ~6 m cells between x_a and x_b, each wall with one door gap.
        cell = float(rng.uniform(5.5, 7.5))
        gx = np.arange(x_a, x_b + 1e-6, cell)
        gy = np.arange(ymin, ymax + 1e-6, cell)
        for x in gx:
            for y0, y1 in itertools.pairwise(gy):
                gap = float(rng.uniform(y0 + 1.0, y1 - 2.0))
                inner += [(x, y0, x, gap), (x, gap + 1.2, x, y1)]
        for y in gy[1:-1]:
            for x0, x1 in itertools.pairwise(gx):
                gap = float(rng.uniform(x0 + 1.0, x1 - 2.0))
                inner += [(x0, y, gap, y), (gap + 1.2, y, x1, y)]
    landmarks: list[Landmark] = []
    counts: dict[str, int] = {}

    def add(kind: str, center: NDArray[np.float64]) -> Landmark:
        counts[kind] = counts.get(kind, 0) + 1
        lm = Landmark(
            id=f"{kind.replace(' ', '_')}_{counts[kind]}",
            kind=kind,
            center_xy_m=(float(center[0]), float(center[1])),
            size_xy_m=LANDMARK_SIZE_M[kind],
            height_m=LANDMARK_HEIGHT_M[kind],
            rgb=LANDMARK_PALETTE[kind],
        )
        landmarks.append(lm)
        return lm

    def overlaps(center: NDArray[np.float64], size: tuple[float, float]) -> bool:
        for lm in landmarks:
            if np.all(
                np.abs(center - np.asarray(lm.center_xy_m)) < (np.asarray(size) + lm.size_xy_m) / 2 + 0.3
            ):
                return True
        return False

    def near_sight(center: NDArray[np.float64], size: tuple[float, float]) -> bool:
        """In the line of sight of an earlier stop (back-to-back stops share a pose)."""
        if not sight:
            return False
        pts = np.concatenate(sight)
        return float(pm.hypot(*(pts - center).T).min()) < float(pm.hypot(*size)) / 2 + 0.4

    kinds = list(LANDMARK_PALETTE)
    order = [kinds[i] for i in rng.permutation(len(kinds))]
    stop_landmarks: list[str] = []
    sight: list[NDArray[np.float64]] = []
    for k, (sx, sy, syaw) in enumerate(stops_xyyaw):
        # a stop where an earlier one was (the routes' hub) sees that stop's landmark again
        same = [
            j
            for j in range(k)
            if stop_landmarks[j]
            and float(pm.hypot(sx - stops_xyyaw[j][0], sy - stops_xyyaw[j][1])) < 0.5
            and abs((syaw - stops_xyyaw[j][2] + np.pi) % (2 * np.pi) - np.pi) < 0.3  # exact: no libm
        ]
        if same:
            stop_landmarks.append(stop_landmarks[same[0]])
            continue
        kind = order[len(stop_landmarks) % len(order)]
        size = LANDMARK_SIZE_M[kind]
        placed = None
        sin_yaw, cos_yaw = (float(v) for v in pm.sin_cos(syaw))
        # In view: a few metres ahead, a little to one side; try both sides and a few distances.
        for ahead in (2.6, 3.2, 3.8, 4.6, 2.2):
            for side in (1.4, -1.4, 1.9, -1.9, 2.5, -2.5):
                c = (
                    np.array([sx, sy])
                    + ahead * np.array([cos_yaw, sin_yaw])
                    + side * np.array([-sin_yaw, cos_yaw])
                )
                if _box_clear(c, size, route_xy, 0.45) and not overlaps(c, size) and not near_sight(c, size):
                    placed = add(kind, c)
                    break
            if placed is not None:
                break
        stop_landmarks.append(placed.id if placed is not None else "")
        if placed is not None:  # keep the line of sight from the stop to its landmark free
            c = np.asarray(placed.center_xy_m)
            sight.append(np.linspace([sx, sy], c, 12))
    # Walls are cut where they come near the route, a stop's line of sight, or a landmark.
    sight_xy = np.concatenate(sight) if sight else np.zeros((0, 2))
    boxes_xy = np.concatenate([lm.segments()[:, :2] for lm in landmarks] + [np.zeros((0, 2))])
    keep_out = [(route_xy, clearance_m), (sight_xy, 0.4), (boxes_xy, 0.5)]
    kept: list[tuple[float, float, float, float]] = list(walls)
    for w in inner:
        kept += _cut_wall(*w, keep_out)
    kept_arr = np.asarray(kept, dtype=np.float64).reshape(-1, 4)

    def blocked(center: NDArray[np.float64], size: tuple[float, float]) -> bool:
        """Too close to a wall, or in a stop's line of sight."""
        radius = float(pm.hypot(*size)) / 2
        if _point_segment_distance(center[None], kept_arr).min() < radius + 0.2:
            return True
        return bool(len(sight_xy)) and float(pm.hypot(*(sight_xy - center).T).min()) < radius + 0.4

    # Scatter more: every kind at least once, trees and crates on the open ground.
    extra = [*kinds, "green tree", "green tree", "green tree", "brown crate", "yellow sign"]
    n_extra = len(extra) + int(span_x * (ymax - ymin) / 150.0)
    for i in range(n_extra):
        kind = extra[i] if i < len(extra) else ("green tree" if rng.random() < 0.6 else "brown crate")
        size = LANDMARK_SIZE_M[kind]
        for _ in range(30):
            lo = (
                xmin + 1.5
                if kind not in ("green tree", "brown crate") or open_ground
                else xmin + 2 * span_x / 3
            )
            c = np.array([rng.uniform(lo, xmax - 1.5), rng.uniform(ymin + 1.5, ymax - 1.5)])
            if _box_clear(c, size, route_xy, clearance_m) and not overlaps(c, size) and not blocked(c, size):
                add(kind, c)
                break

    seg: list[NDArray[np.float64]] = [kept_arr]
    rgb = [np.tile(np.asarray(WALL_RGB, np.uint8), (len(kept), 1))]
    hgt = [np.full(len(kept), WALL_HEIGHT_M)]
    wall = [np.ones(len(kept), bool)]
    for lm in landmarks:
        seg.append(lm.segments())
        rgb.append(np.tile(np.asarray(lm.rgb, np.uint8), (4, 1)))
        hgt.append(np.full(4, lm.height_m))
        wall.append(np.zeros(4, bool))
    world = World(
        segments=np.concatenate(seg),
        rgb=np.concatenate(rgb),
        height_m=np.concatenate(hgt),
        is_wall=np.concatenate(wall),
        landmarks=landmarks,
        bounds_m=(float(xmin), float(ymin), float(xmax), float(ymax)),
    )
    return world, stop_landmarks
