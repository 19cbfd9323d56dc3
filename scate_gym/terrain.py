"""Procedural off-road terrain: a scene spec plus a seed become a height field with obstacles.

:func:`generate` is a pure function of ``(spec, seed)``; it returns a
:class:`~scate_gym.terrain_types.Terrain` (the data types live in :mod:`scate_gym.terrain_types`
and are re-exported here), with the map centred on the origin of the world frame (x east,
y north, z up, metres).

Generation order (later stages override the class of earlier ones): rolling base, trails
(levelled corridors), levelled pads at start and goal, slopes, rough patches, bumps, potholes,
obstacles standing on the final ground. Each stage draws from its own generator,
``Generator(PCG64(SeedSequence(seed, spawn_key=(stage,))))``, so adding a group to one stage
leaves the others unchanged. Every feature is evaluated on a local window only.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter, gaussian_filter1d

from scate_gym.semantics import SemanticClass
from scate_gym.terrain_spec import (
    BumpSpec,
    PotholeSpec,
    Region,
    RoughSpec,
    SceneSpec,
    SlopeSpec,
    check_seed,
    load_scene,
    scene_names,
    scene_path,
)
from scate_gym.terrain_types import Obstacle, ObstacleKind, Pose2D, Terrain, bilinear, flat

__all__ = [
    "Obstacle",
    "ObstacleKind",
    "Pose2D",
    "SceneSpec",
    "Terrain",
    "check_seed",
    "flat",
    "generate",
    "load_scene",
    "scene_names",
    "scene_path",
]

_TRAIL_SPACING_M = 0.5  # centre-line resampling step
_TRAIL_SMOOTH_M = 3.0  # longitudinal smoothing of the trail height profile (gaussian sigma)
_CLASS_EPS_M = 0.02  # a bump / pothole vertex is classed as such where it deviates this much
_SLOPE_ROUNDING_M = 0.3  # gaussian sigma rounding the edges of slopes
_MAX_TRIES = 200  # placement attempts per random item
_SINK_M = 0.1  # trunks and pillars reach this far below the lowest ground under them
_OBSTACLE_GAP_M = 0.3  # free space between randomly placed obstacles
_ARRAY = np.ndarray
_TREE, _BUSH, _PILLAR, _ROCK = (int(SemanticClass[n]) for n in ("TREE", "BUSH", "PILLAR", "ROCK"))


# ------------------------------------------------------------------------------- grid helpers


@dataclass(frozen=True)
class _Grid:
    nx: int
    ny: int
    x0: float
    y0: float
    cell: float

    @classmethod
    def of(cls, spec: SceneSpec) -> _Grid:
        c = spec.cell_size_m
        nx, ny = round(spec.size_m[0] / c) + 1, round(spec.size_m[1] / c) + 1
        return cls(nx, ny, -(nx - 1) * c / 2.0, -(ny - 1) * c / 2.0, c)

    @property
    def x1(self) -> float:
        return self.x0 + (self.nx - 1) * self.cell

    @property
    def y1(self) -> float:
        return self.y0 + (self.ny - 1) * self.cell

    def window(
        self, cx: float, cy: float, reach_x: float, reach_y: float | None = None
    ) -> tuple[tuple[slice, slice], _ARRAY, _ARRAY] | None:
        """Vertices within a box about (cx, cy): (index slices, x (1, w), y (h, 1)) or None."""
        reach_y = reach_x if reach_y is None else reach_y
        j0 = max(0, math.floor((cx - reach_x - self.x0) / self.cell))
        j1 = min(self.nx, math.ceil((cx + reach_x - self.x0) / self.cell) + 1)
        i0 = max(0, math.floor((cy - reach_y - self.y0) / self.cell))
        i1 = min(self.ny, math.ceil((cy + reach_y - self.y0) / self.cell) + 1)
        if j1 - j0 < 2 or i1 - i0 < 2:
            return None
        xs = self.x0 + np.arange(j0, j1) * self.cell
        ys = self.y0 + np.arange(i0, i1) * self.cell
        return (slice(i0, i1), slice(j0, j1)), xs[None, :], ys[:, None]


def _local(x: _ARRAY, y: _ARRAY, cx: float, cy: float, yaw_deg: float) -> tuple[_ARRAY, _ARRAY]:
    """Coordinates along (u) and across (v) the heading ``yaw_deg`` about (cx, cy) [m]."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    dx, dy = x - cx, y - cy
    return c * dx + s * dy, -s * dx + c * dy


def _bspline_rows(ctrl: _ARRAY, n: int, step: float) -> _ARRAY:
    """Cubic B-spline through the rows of ``ctrl`` sampled at n rows, ``step`` apart (in rows)."""
    t = 1.0 + np.arange(n) * step
    i = t.astype(np.intp)
    f = (t - i)[:, None]
    f2, f3 = f * f, f * f * f
    return (
        (1.0 - f) ** 3 / 6.0 * ctrl[i - 1]
        + (3.0 * f3 - 6.0 * f2 + 4.0) / 6.0 * ctrl[i]
        + (-3.0 * f3 + 3.0 * f2 + 3.0 * f + 1.0) / 6.0 * ctrl[i + 1]
        + f3 / 6.0 * ctrl[i + 2]
    )


def _noise(rng: np.random.Generator, shape: tuple[int, int], cell: float, spacing: float) -> _ARRAY:
    """(ny, nx) smooth noise with peak |value| 1: a cubic B-spline surface through standard
    normal control points ``spacing`` [m] apart (features of about twice that size)."""
    ny, nx = shape
    step = cell / spacing
    ctrl = rng.standard_normal((math.ceil((ny - 1) * step) + 4, math.ceil((nx - 1) * step) + 4))
    out = _bspline_rows(_bspline_rows(ctrl, ny, step).T, nx, step).T
    peak = np.abs(out).max()
    return np.ascontiguousarray(out / peak if peak > 0.0 else out)


def _cosine_bell(q: _ARRAY) -> _ARRAY:
    """1 at q <= 0 falling smoothly to 0 at q >= 1."""
    return 0.5 * (1.0 + np.cos(np.pi * np.clip(q, 0.0, 1.0)))


# --------------------------------------------------------------------------------- endpoints


def _endpoints(spec: SceneSpec, grid: _Grid, rng: np.random.Generator) -> tuple[Pose2D, Pose2D]:
    if spec.endpoints is None:
        (sx, sy, yaw), (gx, gy) = spec.start, spec.goal  # type: ignore[misc]
        return Pose2D(sx, sy, math.radians(yaw)), Pose2D(gx, gy, 0.0)
    e = spec.endpoints
    hx, hy = grid.x1 - e.margin_m, grid.y1 - e.margin_m
    for _ in range(_MAX_TRIES):
        theta = rng.uniform(0.0, 2.0 * math.pi)
        half = rng.uniform(*e.distance_m) / 2.0
        ex, ey = half * math.cos(theta), half * math.sin(theta)
        if abs(ex) > hx or abs(ey) > hy:
            continue
        cx = rng.uniform(-hx + abs(ex), hx - abs(ex))
        cy = rng.uniform(-hy + abs(ey), hy - abs(ey))
        yaw = theta + math.radians(rng.uniform(-e.yaw_jitter_deg, e.yaw_jitter_deg))
        return Pose2D(cx - ex, cy - ey, yaw), Pose2D(cx + ex, cy + ey, 0.0)
    raise ValueError(
        f"scene {spec.name!r}: no start and goal {list(e.distance_m)} m apart fit in the map "
        f"with margin_m = {e.margin_m}"
    )


# ------------------------------------------------------------------------------------ trails


@dataclass(frozen=True)
class _Trail:
    points: _ARRAY  # (N, 2) centre line, about _TRAIL_SPACING_M apart [m]
    width_m: float
    shoulder_m: float


def _catmull_rom(ctrl: _ARRAY) -> _ARRAY:
    """Dense (M, 2) uniform Catmull-Rom spline through the (n, 2) control points."""
    p = np.vstack([2.0 * ctrl[0] - ctrl[1], ctrl, 2.0 * ctrl[-1] - ctrl[-2]])
    pieces = []
    for k in range(len(ctrl) - 1):
        p0, p1, p2, p3 = p[k : k + 4]
        m = max(2, math.ceil(float(np.linalg.norm(p2 - p1)) / 0.1))
        t = np.linspace(0.0, 1.0, m, endpoint=False)[:, None]
        pieces.append(
            0.5
            * (
                2.0 * p1
                + (p2 - p0) * t
                + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * t**2
                + (3.0 * p1 - p0 - 3.0 * p2 + p3) * t**3
            )
        )
    pieces.append(ctrl[-1:])
    return np.vstack(pieces)


def _centre_line(ctrl: _ARRAY, curved: bool) -> _ARRAY:
    """(N, 2) centre line through ``ctrl``, resampled to equal steps of ~_TRAIL_SPACING_M."""
    keep = np.r_[True, np.any(np.diff(ctrl, axis=0) != 0.0, axis=1)]
    ctrl = ctrl[keep]
    line = _catmull_rom(ctrl) if curved and len(ctrl) > 2 else ctrl
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(line, axis=0).T))]
    s_new = np.linspace(0.0, s[-1], max(1, math.ceil(s[-1] / _TRAIL_SPACING_M)) + 1)
    return np.column_stack([np.interp(s_new, s, line[:, 0]), np.interp(s_new, s, line[:, 1])])


def _edge_point(rng: np.random.Generator, grid: _Grid, side: int) -> _ARRAY:
    t = rng.uniform(0.1, 0.9)
    if side in (0, 1):  # west, east
        return np.array([grid.x0 if side == 0 else grid.x1, grid.y0 + t * (grid.y1 - grid.y0)])
    return np.array([grid.x0 + t * (grid.x1 - grid.x0), grid.y0 if side == 2 else grid.y1])


def _trails(
    spec: SceneSpec, grid: _Grid, start: Pose2D, goal: Pose2D, rng: np.random.Generator
) -> list[_Trail]:
    trails = [
        _Trail(_centre_line(np.asarray(t.points, float), t.curved), t.width_m, t.shoulder_m)
        for t in spec.trails
    ]
    for g in spec.trail_groups:
        for k in range(g.count):
            if g.connect_endpoints and k == 0:
                a, b = np.array([start.x_m, start.y_m]), np.array([goal.x_m, goal.y_m])
            else:
                side = int(rng.integers(4))
                a = _edge_point(rng, grid, side)
                b = _edge_point(rng, grid, (side + int(rng.integers(1, 4))) % 4)
            d = b - a
            normal = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-9)
            frac = np.arange(1, g.n_points + 1)[:, None] / (g.n_points + 1)
            offset = rng.uniform(-g.wiggle_m, g.wiggle_m, (g.n_points, 1))
            inner = a + frac * d + offset * normal
            inner[:, 0] = np.clip(inner[:, 0], grid.x0, grid.x1)
            inner[:, 1] = np.clip(inner[:, 1], grid.y0, grid.y1)
            line = _centre_line(np.vstack([a, inner, b]), curved=True)
            trails.append(_Trail(line, float(rng.uniform(*g.width_m)), g.shoulder_m))
    return trails


def _flatten_trails(h: _ARRAY, cls: _ARRAY, grid: _Grid, trails: list[_Trail]) -> None:
    """Level the corridors (flat across, smoothed along) and class their vertices TRAIL."""
    edge = np.full(h.shape, np.inf)  # distance outside the nearest corridor edge [m]
    z_trail = np.zeros(h.shape)
    shoulder = np.ones(h.shape)
    for tr in trails:
        pts = tr.points
        z = bilinear(h, grid.x0, grid.y0, grid.cell, pts[:, 0], pts[:, 1])
        z = gaussian_filter1d(z, _TRAIL_SMOOTH_M / _TRAIL_SPACING_M, mode="nearest")
        reach = tr.width_m / 2.0 + tr.shoulder_m
        for k in range(len(pts) - 1):
            (ax, ay), (bx, by) = pts[k], pts[k + 1]
            half_x, half_y = abs(bx - ax) / 2 + reach, abs(by - ay) / 2 + reach
            win = grid.window((ax + bx) / 2, (ay + by) / 2, half_x, half_y)
            if win is None:
                continue
            sl, x, y = win
            abx, aby = bx - ax, by - ay
            t = np.clip(((x - ax) * abx + (y - ay) * aby) / (abx * abx + aby * aby), 0.0, 1.0)
            e = np.hypot(x - ax - t * abx, y - ay - t * aby) - tr.width_m / 2.0
            closer = e < edge[sl]
            np.copyto(edge[sl], e, where=closer)
            np.copyto(z_trail[sl], z[k] + t * (z[k + 1] - z[k]), where=closer)
            np.copyto(shoulder[sl], tr.shoulder_m, where=closer)
    w = _cosine_bell(edge / shoulder)
    h += w * (z_trail - h)
    cls[edge <= 0.0] = SemanticClass.TRAIL


def _level_pad(h: _ARRAY, grid: _Grid, p: Pose2D, radius_m: float) -> None:
    """Blend the ground to a constant within ``radius_m`` of p (flat inside half of it)."""
    win = grid.window(p.x_m, p.y_m, radius_m) if radius_m > 0.0 else None
    if win is None:
        return
    sl, x, y = win
    z0 = bilinear(h, grid.x0, grid.y0, grid.cell, p.x_m, p.y_m)
    w = _cosine_bell((np.hypot(x - p.x_m, y - p.y_m) - radius_m / 2.0) / (radius_m / 2.0))
    h[sl] += w * (z0 - h[sl])


# --------------------------------------------------------------------------------- placement


class _Placer:
    """Rejection sampling of centres clear of start and goal, (optionally) trails, and the
    obstacles placed so far."""

    def __init__(self, spec: SceneSpec, grid: _Grid, trails: list[_Trail], keep_out: list[Pose2D]):
        self.grid, self.clearance_m = grid, spec.clearance_m
        self.keep_out = np.array([[p.x_m, p.y_m] for p in keep_out])
        self.a = np.vstack([t.points[:-1] for t in trails] or [np.zeros((0, 2))])
        self.b = np.vstack([t.points[1:] for t in trails] or [np.zeros((0, 2))])
        reach = [np.full(len(t.points) - 1, t.width_m / 2 + t.shoulder_m) for t in trails]
        self.reach = np.concatenate(reach or [np.zeros(0)])
        self.cum = np.r_[0.0, np.cumsum(np.hypot(*(self.b - self.a).T))]
        self.obstacles = [(*o.center, o.footprint_m) for o in spec.obstacles()]

    def trail_gap(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest trail's shoulder edge [m] (inf: no trails)."""
        if not len(self.a):
            return math.inf
        ab, ap = self.b - self.a, np.array([x, y]) - self.a
        t = np.clip((ap * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
        return float((np.hypot(*(ap - t[:, None] * ab).T) - self.reach).min())

    def place(
        self,
        rng: np.random.Generator,
        region: Region | None,
        placement: str,
        lateral_m: float,
        footprint_m: float,
        obstacle: bool,
    ) -> tuple[float, float, float] | None:
        """Centre (x, y) [m] and trail heading [rad] (0 off trails) for a footprint radius
        ``footprint_m``; None after _MAX_TRIES tries. An obstacle stays inside the map, clear of
        trails and of the other obstacles, and is recorded."""
        grid, inset = self.grid, footprint_m if obstacle else 0.0
        x0, x1, y0, y1 = region or (grid.x0, grid.x1, grid.y0, grid.y1)
        x0, x1 = max(x0, grid.x0 + inset), min(x1, grid.x1 - inset)
        y0, y1 = max(y0, grid.y0 + inset), min(y1, grid.y1 - inset)
        for _ in range(_MAX_TRIES if x0 <= x1 and y0 <= y1 else 0):
            heading = 0.0
            if placement == "on_trail":
                along = rng.uniform(0.0, self.cum[-1])
                k = min(int(np.searchsorted(self.cum, along, side="right")) - 1, len(self.a) - 1)
                d = self.b[k] - self.a[k]
                heading = math.atan2(d[1], d[0])
                frac = (along - self.cum[k]) / max(float(np.hypot(*d)), 1e-12)
                off = rng.uniform(-lateral_m, lateral_m)
                x = self.a[k, 0] + frac * d[0] - off * math.sin(heading)
                y = self.a[k, 1] + frac * d[1] + off * math.cos(heading)
                if not (x0 <= x <= x1 and y0 <= y <= y1):
                    continue
            else:
                x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            if np.hypot(*(self.keep_out - (x, y)).T).min() < self.clearance_m + footprint_m:
                continue
            if (placement == "off_trail" or obstacle) and self.trail_gap(x, y) < footprint_m:
                continue
            if obstacle:
                gap = footprint_m + _OBSTACLE_GAP_M
                if any(math.hypot(x - ox, y - oy) < gap + r for ox, oy, r in self.obstacles):
                    continue
                self.obstacles.append((x, y, footprint_m))
            return float(x), float(y), heading
        return None


def _members(
    explicit: tuple, groups: tuple, rng: np.random.Generator, placer: _Placer, obstacle: bool
) -> list:
    """The explicit specs followed by each group's placed draws (yaw turned to the trail)."""
    out = list(explicit)
    for g in groups:
        for _ in range(g.count):
            s = g.sample(rng)
            spot = placer.place(rng, g.region, g.placement, g.lateral_m, s.footprint_m, obstacle)
            if spot is not None:
                turned = spot[2] and hasattr(s, "yaw_deg")
                turn = {"yaw_deg": s.yaw_deg + math.degrees(spot[2])} if turned else {}
                out.append(dataclasses.replace(s, center=spot[:2], **turn))
    return out


# -------------------------------------------------------------------------- terrain features


def _add_slope(h: _ARRAY, cls: _ARRAY, grid: _Grid, s: SlopeSpec, _: object) -> None:
    (ramp_u, ramp_v), a, b = s.ramps_m, s.top_m[0] / 2.0, s.top_m[1] / 2.0
    win = grid.window(*s.center, s.footprint_m + 4.0 * _SLOPE_ROUNDING_M)
    if win is None:
        return
    sl, x, y = win
    u, v = _local(x, y, *s.center, s.yaw_deg)
    f = s.height_m * np.minimum(
        np.clip(1.0 - (np.abs(u) - a) / ramp_u, 0.0, 1.0),
        np.clip(1.0 - (np.abs(v) - b) / ramp_v, 0.0, 1.0),
    )
    f = gaussian_filter(f, _SLOPE_ROUNDING_M / grid.cell, mode="constant")
    gy, gx = np.gradient(f, grid.cell)
    h[sl] += f
    cls[sl][np.hypot(gx, gy) >= 0.5 * s.height_m / max(ramp_u, ramp_v)] = SemanticClass.SLOPE


def _add_rough(h: _ARRAY, cls: _ARRAY, grid: _Grid, s: RoughSpec, rng: np.random.Generator) -> None:
    (a, b), short = s.radius_m, min(s.radius_m)
    win = grid.window(*s.center, s.footprint_m)
    if win is None:
        return
    sl, x, y = win
    shape = (y.shape[0], x.shape[1])
    lumps = _noise(rng, shape, grid.cell, s.feature_m / 2.0)
    outline = _noise(rng, shape, grid.cell, short / 2.0)
    u, v = _local(x, y, *s.center, s.yaw_deg)
    taper = min(0.5, 0.5 * short)
    m = np.clip((1.0 - np.hypot(u / a, v / b) / (1.0 + 0.3 * outline)) * short / taper, 0.0, 1.0)
    m = m * m * (3.0 - 2.0 * m)
    h[sl] += s.amplitude_m * m * lumps
    cls[sl][m > 0.5] = SemanticClass.ROUGH


def _add_bump(h: _ARRAY, cls: _ARRAY, grid: _Grid, s: BumpSpec, _: object) -> None:
    win = grid.window(*s.center, s.footprint_m)
    if win is None:
        return
    sl, x, y = win
    u, v = _local(x, y, *s.center, s.yaw_deg)
    q = np.hypot(np.maximum(np.abs(u) - s.length_m / 2.0, 0.0), v) / s.radius_m
    if s.shape == "cosine":
        p = _cosine_bell(q)
    elif s.shape == "mound":
        p = _cosine_bell(2.0 * q - 1.0)
    else:  # gaussian, sigma = radius / 3, lowered to reach 0 at the radius
        tail = math.exp(-4.5)
        p = np.clip((np.exp(-4.5 * q * q) - tail) / (1.0 - tail), 0.0, 1.0)
    h[sl] += s.height_m * p
    cls[sl][s.height_m * p > _CLASS_EPS_M] = SemanticClass.BUMP


def _add_pothole(h: _ARRAY, cls: _ARRAY, grid: _Grid, s: PotholeSpec, _: object) -> None:
    win = grid.window(*s.center, s.radius_m)
    if win is None:
        return
    sl, x, y = win
    f = s.depth_m * _cosine_bell(np.hypot(x - s.center[0], y - s.center[1]) / s.radius_m)
    h[sl] -= f
    cls[sl][f > _CLASS_EPS_M] = SemanticClass.POTHOLE


# -------------------------------------------------------------------------------- obstacles


def _obstacle(
    kind: ObstacleKind,
    cls: int,
    xy: tuple[float, float],
    z: float,
    size: tuple,
    yaw_deg: float = 0.0,
) -> Obstacle:
    sx, sy, sz = (float(v) for v in size)
    xyz = (float(xy[0]), float(xy[1]), float(z))
    return Obstacle(kind, cls, xyz, (sx, sy, sz), math.radians(yaw_deg))


def _build_obstacles(
    ground: Callable[[tuple[float, float], float], float],
    trees: list,
    bushes: list,
    pillars: list,
    rocks: list,
) -> tuple[Obstacle, ...]:
    """Primitives resting on the lowest ground under their footprint (``ground(xy, r)`` [m])."""
    out = []
    for t in trees:
        z, r, c = ground(t.center, t.trunk_radius_m), t.trunk_radius_m, t.crown_radius_m
        trunk = (r, r, t.height_m + _SINK_M)
        out.append(_obstacle("cylinder", _TREE, t.center, z + (t.height_m - _SINK_M) / 2, trunk))
        out.append(_obstacle("sphere", _TREE, t.center, z + t.height_m, (c, c, c)))
    for b in bushes:
        z = ground(b.center, b.footprint_m) + 0.7 * b.size_m[2]
        out.append(_obstacle("ellipsoid", _BUSH, b.center, z, b.size_m, b.yaw_deg))
    for p in pillars:
        z = ground(p.center, p.footprint_m) - _SINK_M + p.half_extents_m[2]
        out.append(_obstacle("box", _PILLAR, p.center, z, p.half_extents_m, p.yaw_deg))
    for k in rocks:
        z, r = ground(k.center, k.radius_m) + k.lift * k.radius_m, k.radius_m
        out.append(_obstacle("sphere", _ROCK, k.center, z, (r, r, r)))
    return tuple(out)


# --------------------------------------------------------------------------------- generate


def _stream(seed: int, stage: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(stage,))))


def generate(spec: SceneSpec, seed: int) -> Terrain:
    """Build the terrain of ``spec`` from ``seed``; a pure function (same inputs, same bits).

    Args:
        spec: the scene (see :mod:`scate_gym.terrain_spec`).
        seed: non-negative integer; a fixed-layout scene is meant to get ``spec.layout_seed``.

    Returns:
        A :class:`Terrain` with read-only arrays.

    Raises:
        ValueError: a negative or non-integer seed, or endpoints that do not fit the map.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    seed, grid = int(seed), _Grid.of(spec)
    start, goal = _endpoints(spec, grid, _stream(seed, 0))
    trails = _trails(spec, grid, start, goal, _stream(seed, 1))

    rng, longest = _stream(seed, 2), max(spec.base.wavelengths_m, default=1.0)
    heights = np.zeros((grid.ny, grid.nx))
    for wavelength in spec.base.wavelengths_m:
        heights += wavelength / longest * _noise(rng, heights.shape, grid.cell, wavelength / 2)
    peak = np.abs(heights).max()
    heights *= spec.base.amplitude_m / peak if peak > 0.0 else 0.0
    classes = np.zeros(heights.shape, np.int8)

    _flatten_trails(heights, classes, grid, trails)
    for p in (start, goal):
        _level_pad(heights, grid, p, spec.clearance_m)
    placer = _Placer(spec, grid, trails, [start, goal])
    stages = (
        (spec.slopes, spec.slope_groups, _add_slope),
        (spec.rough, spec.rough_groups, _add_rough),
        (spec.bumps, spec.bump_groups, _add_bump),
        (spec.potholes, spec.pothole_groups, _add_pothole),
    )
    for stage, (explicit, groups, add) in enumerate(stages, start=3):
        rng = _stream(seed, stage)
        for s in _members(explicit, groups, rng, placer, obstacle=False):
            add(heights, classes, grid, s, rng)

    angles = np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False)
    ring_x, ring_y = np.r_[0.0, np.cos(angles)], np.r_[0.0, np.sin(angles)]

    def ground(xy: tuple[float, float], radius: float) -> float:
        x, y = xy[0] + radius * ring_x, xy[1] + radius * ring_y
        return float(bilinear(heights, grid.x0, grid.y0, grid.cell, x, y).min())

    rng = _stream(seed, 7)
    kinds = [(spec.trees, spec.tree_groups), (spec.bushes, spec.bush_groups)]
    kinds += [(spec.pillars, spec.pillar_groups), (spec.rocks, spec.rock_groups)]
    obstacles = _build_obstacles(ground, *(_members(*k, rng, placer, obstacle=True) for k in kinds))
    heights.setflags(write=False)
    classes.setflags(write=False)
    return Terrain(
        name=spec.name,
        seed=seed,
        heights_m=heights,
        classes=classes,
        cell_size_m=grid.cell,
        x_min_m=grid.x0,
        y_min_m=grid.y0,
        obstacles=obstacles,
        start=start,
        goal=goal,
        goal_radius_m=spec.goal_radius_m,
        friction=spec.friction,
    )
