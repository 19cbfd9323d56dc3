"""Vehicle-aware ground truth: which terrain cells a given vehicle can drive on.

ScaTE's claim is that each vehicle learns its *own* traversability, so each vehicle is graded
on its own answer. :func:`ground_truth` labels every vertex of a terrain's grid for one
vehicle from the terrain geometry and the vehicle's spec (numpy and scipy only, no simulation);
:mod:`scate_gym.ground_truth_check` validates the label by driving.

**A cell is traversable** when a wheel of the vehicle can roll over it in a straight pass: for
one of 8 headings (every 45 deg) and one wheel track (the cell within half a tyre width of it),
every *pose* of the pass that has the cell under the vehicle, from its front bumper to its rear
bumper, passes the geometric checks 1-4 below, the pose with the wheel on the cell is clear of
obstacles (check 5: the vehicle may steer round obstacles before and after), and no obstacle
stands on the cell. Poses put the vehicle centre on every
``pose_step_m`` (0.2 m). A pose is feasible when it passes five checks, in this order (the
``reason`` of a cell is the first check that the worst pose of its best pass fails):

1. ``TILT`` -- the plane through the wheels tilts at most ``max_tilt_deg``.
2. ``SLOPE`` -- and at most ``max_climb_deg`` (the steepest grade, whichever way the vehicle
   faces: ground it cannot climb it can only leave downhill).
3. ``STEP`` -- under every wheel the wheel-centre surface is at most ``max_wheel_grade_deg``
   steep (a wheel pushed by the others up a bump's flank or out of a pothole).
4. ``CHASSIS`` -- no terrain under a chassis collision box reaches within ``strike_margin_m``
   of the box's bottom, with the body in its *driven* pose: the static plane below plus the
   deviation of a linear ride model (:mod:`scate_gym.ride`) driven along the pass at
   ``speed_mps``, which heaves the body down after ridges, into potholes and at ramp feet.
5. ``OBSTACLE`` -- the chassis footprint overlaps no obstacle (cells inside an obstacle's
   footprint are ``OBSTACLE`` too).

The formulas, with ``h`` the vertex heights [m] and ``r`` the wheel radius [m]:

- wheel contact height: a sphere tyre resting on the ground, ``w(p) = max_{|d| <= r} h(p + d)
  - (r - sqrt(r^2 - |d|^2))`` (a grey dilation with a spherical cap; it bridges holes narrower
  than the tyre and rides up a bump before its centre is over it).
- the wheels' plane ``z = a0 + a1 u + a2 v`` in the pose's frame (u forward, v left): the least
  squares fit through the wheels' body offsets and contact heights ``w`` -- the rest position of
  equal springs. A wheel more than the compression travel above the plane lifts the chassis by
  the excess: ``lift = max(0, max_w(w_w - plane_w) - travel_compression)``.
- the driven plane: ``(a0, a1, a2)`` plus :func:`scate_gym.ride.ride_deviation` of the wheel
  heights along the pass, in the direction the body faces; ``lift`` and the chassis check use
  it, the tilt checks the static plane.
- tilt ``= atan(hypot(a1, a2))`` of the static plane; checks 1 and 2 compare it with the limits.
- wheel grade ``= atan(|grad w|)`` at each wheel; check 3.
- chassis: each collision box of :attr:`~scate_gym.vehicle.VehicleSpec.chassis_collision_boxes_m`
  has its bottom ``c_box`` above the plane at rest (ground clearance for the underbody, higher
  for the bumpers). The box footprint is tiled into blocks of at most ``_BLOCK_M``; ``H_b`` is
  the highest vertex in block ``b`` (a maximum filter), ``(u_b, v_b)`` its centre, ``(s_u, s_v)``
  its half size. Strike when ``max_b(H_b - a1 u_b - a2 v_b - c_box) + |a1| s_u + |a2| s_v >
  a0 + lift - strike_margin_m`` (an upper bound of the highest terrain over the plane).
- obstacle: a vertex lies in an obstacle's footprint when within its
  :attr:`~scate_gym.terrain_types.Obstacle.footprint_radius_m` (plus half a tyre width) and
  the obstacle reaches below the vehicle's roof (tree crowns above a low car do not count); a
  pose fails when its chassis rectangle covers such a vertex.

Poses are evaluated on the grid turned to each of 4 headings (0, 45, 90, 135 deg, by bilinear
resampling) with the vehicle facing forward and backward in it; all checks are shifts and
maximum filters of whole arrays.

Frames: world x east, y north, z up [m]; arrays ``(ny, nx)`` on the terrain's vertex grid
(``heights_m[i, j]`` at ``x = x_min_m + j * cell_size_m``, ``y = y_min_m + i * cell_size_m``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from scipy.ndimage import grey_dilation, map_coordinates, maximum_filter, minimum_filter1d

from scate_gym.limits import climb_limit_deg
from scate_gym.ride import ride_deviation, ride_kernel
from scate_gym.semantics import OBSTACLE_CLASSES
from scate_gym.terrain_types import Terrain, bilinear
from scate_gym.vehicle import VehicleSpec

__all__ = [
    "HEADINGS",
    "GroundTruth",
    "Reason",
    "VehicleLimits",
    "ground_truth",
    "obstacle_mask",
    "point_labels",
    "pose_reasons",
    "vehicle_limits",
]

HEADINGS = 8
"""Headings tried per pose (every 45 deg)."""
_BLOCK_M = 0.3
"""Largest side of a chassis block whose highest vertex stands for it [m]."""
_TILT_MARGIN_DEG = 10.0
"""``max_tilt_deg`` is the static tipping angle less this (bumps and turns add lateral load)."""
STRIKE_MARGIN_M = 0.035
"""What the ride model leaves out, kept between terrain and chassis on every vehicle [m]:
tyre deflection under the load it transfers, wheel hop, the travel stops' impact. Set on the
``tune`` and ``confirm`` grids of :mod:`scate_gym.ground_truth_check`; its ``holdout`` grid
was driven after."""
CROSSING_SPEED_MPS = 2.5
"""The speed the label assumes for a pass [m/s]: the ride model's input rate."""


class Reason(IntEnum):
    """Why a cell is not traversable (``GroundTruth.reason``, int8)."""

    OK = 0
    OBSTACLE = 1
    """In an obstacle's footprint, or every pose with a wheel there overlaps an obstacle."""
    TILT = 2
    """Every pose tilts beyond ``max_tilt_deg``."""
    SLOPE = 3
    """Every pose is steeper than ``max_climb_deg``."""
    STEP = 4
    """Every pose has a wheel on ground steeper than ``max_wheel_grade_deg``."""
    CHASSIS = 5
    """Every pose has terrain under the chassis within ``strike_margin_m`` of its bottom."""


# Pose stages in check order; a pose's level is how many it passes.
_STAGES = (Reason.TILT, Reason.SLOPE, Reason.STEP, Reason.CHASSIS, Reason.OBSTACLE)


@dataclass(frozen=True)
class VehicleLimits:
    """Everything :func:`ground_truth` uses about a vehicle, SI units.

    Attributes:
        max_climb_deg: steepest sustained grade the vehicle climbs from rest, measured in the
            simulator (:func:`scate_gym.limits.climb_limit_deg`) [deg].
        max_tilt_deg: roll or pitch it must never exceed: its static tipping angle less 10 deg
            [deg].
        max_wheel_grade_deg: steepest ground one wheel can be pushed up by the others:
            ``atan(n_axles * tan(max_climb_deg))`` (an axle carries 1/n of the weight that the
            whole drive lifts on the climb limit) [deg].
        strike_margin_m: terrain must stay this far below a chassis box's bottom in the driven
            pose, besides what the ride model gives (:data:`STRIKE_MARGIN_M`) [m].
        compression_travel_m: suspension travel above the static position [m].
        wheel_radius_m: tyre radius [m].
        tyre_width_m: tyre width [m]; a wheel covers the cells within half of it.
        roof_m: top of the chassis above flat ground at rest [m]; obstacles wholly above it
            are passed under.
        speed_mps: crossing speed of a pass (:mod:`scate_gym.ride`) [m/s].
    """

    max_climb_deg: float
    max_tilt_deg: float
    max_wheel_grade_deg: float
    strike_margin_m: float
    compression_travel_m: float
    wheel_radius_m: float
    tyre_width_m: float
    roof_m: float
    speed_mps: float = CROSSING_SPEED_MPS

    def __post_init__(self) -> None:
        for name in ("max_climb_deg", "max_tilt_deg", "max_wheel_grade_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value < 90.0):
                raise ValueError(f"{name} must lie in (0, 90) [deg], got {value!r}")
        for name in ("strike_margin_m", "compression_travel_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0 [m], got {value!r}")
        for name in ("wheel_radius_m", "tyre_width_m", "roof_m", "speed_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0 [m], got {value!r}")


def vehicle_limits(spec: VehicleSpec, *, measure: bool = True) -> VehicleLimits:
    """The :class:`VehicleLimits` of ``spec``.

    The climb limit is measured in the simulator the first time a vehicle is seen and cached
    by the digest of its physical fields (:func:`scate_gym.limits.climb_limit_deg`; shipped
    vehicles use committed values), so the second call costs microseconds. The rest derives
    from the spec.

    Raises:
        LookupError: the climb limit is unknown and ``measure`` is False.
    """
    climb = climb_limit_deg(spec, measure=measure)
    n_axles = len(spec.axles_x_m)
    grade = math.degrees(math.atan(n_axles * math.tan(math.radians(climb))))
    return VehicleLimits(
        max_climb_deg=climb,
        max_tilt_deg=max(1.0, spec.static_tipping_angle_deg - _TILT_MARGIN_DEG),
        max_wheel_grade_deg=min(grade, 89.0),
        strike_margin_m=STRIKE_MARGIN_M,
        compression_travel_m=spec.suspension_travel_m[0],
        wheel_radius_m=spec.wheel_radius_m,
        tyre_width_m=spec.wheel_width_m,
        roof_m=spec.ground_clearance_m + spec.chassis_size_m[2],
    )


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """One vehicle's traversability of one terrain, on the terrain's vertex grid.

    Attributes:
        traversable: (ny, nx) bool, True where the vehicle can drive (module docstring).
        reason: (ny, nx) int8 :class:`Reason`: 0 where traversable, else why not.
        cell_size_m: vertex spacing [m]; x_min_m, y_min_m: world position of vertex [0, 0] [m].
        vehicle: the vehicle's name.
        limits: the limits the label used.
    """

    traversable: np.ndarray
    reason: np.ndarray
    cell_size_m: float
    x_min_m: float
    y_min_m: float
    vehicle: str
    limits: VehicleLimits | None = None

    def __post_init__(self) -> None:
        t, r = self.traversable, self.reason
        if t.ndim != 2 or t.dtype != np.bool_:
            raise ValueError(f"traversable must be a (ny, nx) bool array, got {t.dtype} {t.shape}")
        if r.shape != t.shape or r.dtype != np.int8:
            raise ValueError(f"reason must be int8 of shape {t.shape}, got {r.dtype} {r.shape}")

    def at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Bool per world point (x, y) [m] (broadcastable shapes): the nearest vertex's label;
        False outside the grid (more than half a cell beyond its edge) and for non-finite
        coordinates."""
        x, y = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64))
        ny, nx = self.traversable.shape
        fj = (x - self.x_min_m) / self.cell_size_m
        fi = (y - self.y_min_m) / self.cell_size_m
        with np.errstate(invalid="ignore"):
            inside = (fj > -0.5) & (fj < nx - 0.5) & (fi > -0.5) & (fi < ny - 0.5)
        j = np.where(inside, np.rint(np.where(inside, fj, 0.0)), 0).astype(np.intp)
        i = np.where(inside, np.rint(np.where(inside, fi, 0.0)), 0).astype(np.intp)
        return inside & self.traversable[np.clip(i, 0, ny - 1), np.clip(j, 0, nx - 1)]

    def share(self, classes: np.ndarray, semantic_class: int) -> float:
        """Share of the vertices of ``classes == semantic_class`` that are traversable (NaN
        when there are none)."""
        sel = classes == semantic_class
        return float(self.traversable[sel].mean()) if sel.any() else float("nan")


def obstacle_mask(
    terrain: Terrain, roof_m: float, pad_m: float = 0.0, floor_m: float = 1.0
) -> np.ndarray:
    """(ny, nx) bool: the vertices a vehicle of height ``roof_m`` [m] cannot enter.

    An obstacle counts where it reaches into the band from ``floor_m`` below to ``roof_m``
    above the ground at its centre [m]; its footprint there is a disc about its centre of its
    widest horizontal radius within the band (a box: its half diagonal) plus ``pad_m`` [m].
    So a tree crown above a low car is passed under and a mostly buried rock counts by the
    part of it above ground.
    """
    ny, nx = terrain.heights_m.shape
    cell = terrain.cell_size_m
    mask = np.zeros((ny, nx), bool)
    for ob in terrain.obstacles:
        cx, cy, cz = ob.position_m
        ground = float(terrain.height_at(cx, cy))
        lo, hi = ground - floor_m, ground + roof_m
        if ob.kind in ("sphere", "ellipsoid"):
            c = ob.size_m[2]
            dz = max(0.0, lo - cz, cz - hi)
            if dz >= c:
                continue
            reach = max(ob.size_m[0], ob.size_m[1]) * math.sqrt(1.0 - (dz / c) ** 2)
        else:
            half = 0.5 * ob.size_m[2] if ob.kind == "cylinder" else ob.size_m[2]
            if cz - half >= hi or cz + half <= lo:
                continue
            reach = ob.footprint_radius_m
        reach += pad_m
        j0 = max(0, math.floor((cx - reach - terrain.x_min_m) / cell))
        j1 = min(nx, math.ceil((cx + reach - terrain.x_min_m) / cell) + 1)
        i0 = max(0, math.floor((cy - reach - terrain.y_min_m) / cell))
        i1 = min(ny, math.ceil((cy + reach - terrain.y_min_m) / cell) + 1)
        if j1 <= j0 or i1 <= i0:
            continue
        xs = terrain.x_min_m + cell * np.arange(j0, j1)
        ys = terrain.y_min_m + cell * np.arange(i0, i1)
        mask[i0:i1, j0:j1] |= np.hypot(xs[None, :] - cx, ys[:, None] - cy) <= reach
    return mask


def _wheel_surface(h: np.ndarray, cell: float, radius: float) -> np.ndarray:
    """Height of the lowest point of a sphere tyre of ``radius`` [m] resting over each vertex
    (module docstring) [m]."""
    k = max(1, math.floor(radius / cell))
    d = cell * np.arange(-k, k + 1)
    dist = np.hypot(d[None, :], d[:, None])
    footprint = dist <= radius
    cap = np.sqrt(np.maximum(radius * radius - dist * dist, 0.0)) - radius
    return grey_dilation(h, footprint=footprint, structure=np.where(footprint, cap, 0.0))


@dataclass(frozen=True)
class _Body:
    """The vehicle's geometry facing +u (``sign`` 1) or -u (-1): wheel offsets and chassis
    blocks."""

    wheel_uv: np.ndarray  # (W, 2) wheel offsets [m] (u forward, v left)
    pinv: np.ndarray  # (3, W) least-squares plane coefficients from wheel heights
    blocks: list  # (u_m, v_m, bottom_m, size_key) per block
    slack: dict  # size_key -> (s_u, s_v) half block size [m]
    footprint: tuple[float, float]  # chassis rectangle (length, width) [m]
    sign: float  # 1: facing (and driving) +u, -1: facing -u


def _uncovered(
    lo: float, hi: float, covers: list[tuple[float, float]]
) -> list[tuple[float, float]]:
    """The parts of [lo, hi] outside every interval of ``covers``."""
    parts = [(lo, hi)]
    for a, b in covers:
        parts = [q for p0, p1 in parts for q in ((p0, min(p1, a)), (max(p0, b), p1)) if q[1] > q[0]]
    return [q for q in parts if q[1] - q[0] > 1e-6]


def _body(spec: VehicleSpec, sign: float) -> _Body:
    wheels = sign * np.asarray(spec.wheel_positions_m, np.float64)[:, :2]
    a = np.column_stack([np.ones(len(wheels)), wheels])
    base = spec.chassis_center_height_m
    boxes = sorted(
        (
            (base + cz - 0.5 * sz, cx, cy, sx, sy)
            for (cx, cy, cz), (sx, sy, sz) in spec.chassis_collision_boxes_m
        )
    )
    blocks, slack, lower = [], {}, []
    for bottom, cx, cy, sx, sy in boxes:
        # a lower box as wide is the stricter check where it lies: tile only what it leaves
        covers = [
            (u0, u1)
            for u0, u1, v0, v1 in lower
            if v0 <= cy - sy / 2 + 1e-6 and v1 >= cy + sy / 2 - 1e-6
        ]
        for lo, hi in _uncovered(cx - 0.5 * sx, cx + 0.5 * sx, covers):
            nu, nv = max(1, math.ceil((hi - lo) / _BLOCK_M)), max(1, math.ceil(sy / _BLOCK_M))
            bu, bv = (hi - lo) / nu, sy / nv
            key = (round(bu, 6), round(bv, 6))
            slack[key] = (0.5 * bu, 0.5 * bv)
            for iu in range(nu):
                for iv in range(nv):
                    u = lo + (iu + 0.5) * bu
                    v = cy - 0.5 * sy + (iv + 0.5) * bv
                    blocks.append((sign * u, sign * v, bottom, key))
        lower.append((cx - 0.5 * sx, cx + 0.5 * sx, cy - 0.5 * sy, cy + 0.5 * sy))
    length, width = spec.chassis_size_m[0], spec.chassis_size_m[1]
    return _Body(wheels, np.linalg.pinv(a), blocks, slack, (length, width), sign)


def ground_truth(
    terrain: Terrain,
    spec: VehicleSpec,
    limits: VehicleLimits | None = None,
    *,
    pose_step_m: float = 0.2,
) -> GroundTruth:
    """Label every vertex of ``terrain`` traversable or not for ``spec`` (module docstring).

    Args:
        terrain: the map; its obstacles are never traversable.
        spec: the vehicle.
        limits: default :func:`vehicle_limits` (``spec``) -- which measures and caches the climb
            limit of a vehicle it has not seen.
        pose_step_m: spacing of the vehicle centres tried, rounded to whole cells (at least
            one) [m]; a pose stands for the square of this side about it.

    Returns:
        A :class:`GroundTruth` on the terrain's grid.

    Raises:
        TypeError: not a Terrain or not a VehicleSpec; ValueError: ``pose_step_m`` <= 0.
    """
    if not isinstance(terrain, Terrain):
        raise TypeError(f"terrain must be a scate_gym Terrain, got {type(terrain).__name__}")
    if not isinstance(spec, VehicleSpec):
        raise TypeError(f"spec must be a VehicleSpec (load_vehicle), got {type(spec).__name__}")
    if not (math.isfinite(pose_step_m) and pose_step_m > 0.0):
        raise ValueError(f"pose_step_m must be a positive number [m], got {pose_step_m!r}")
    lim = vehicle_limits(spec) if limits is None else limits
    h = np.asarray(terrain.heights_m, np.float64)
    cell = float(terrain.cell_size_m)
    step = max(1, round(pose_step_m / cell))
    ny, nx = h.shape
    wsurf = _wheel_surface(h, cell, lim.wheel_radius_m)
    obstacles = obstacle_mask(terrain, lim.roof_m, 0.5 * lim.tyre_width_m)
    bodies = (_body(spec, 1.0), _body(spec, -1.0))
    kernels = [
        ride_kernel(spec, b.wheel_uv, speed_mps=lim.speed_mps, spacing_m=step * cell)
        for b in bodies
    ]
    reach = math.hypot(*spec.chassis_size_m[:2]) / 2.0 + lim.wheel_radius_m + 2.0 * cell
    margin = math.ceil(reach / cell) + step
    best = np.zeros((ny, nx), np.int8)
    xs = terrain.x_min_m + cell * np.arange(nx)
    ys = terrain.y_min_m + cell * np.arange(ny)
    for k in range(HEADINGS // 2):
        turned = _Turned(xs, ys, cell, k * 2.0 * math.pi / HEADINGS, margin)
        w = turned.sample(wsurf).astype(np.float32)
        gv, gu = np.gradient(w, cell)
        maps = {
            "h": turned.sample(h).astype(np.float32),
            "w": w,
            "grade": np.hypot(gu, gv),
            "obstacle": turned.sample(obstacles, order=0),
        }
        del gu, gv
        for body, kernel in zip(bodies, kernels, strict=True):
            level, clear = _pose_levels(maps, body, kernel, lim, cell, margin, step)
            spread = _wheel_spread(level, clear, maps["h"].shape, body, lim, cell, margin, step)
            np.maximum(best, turned.back(spread), out=best)
    full = len(_STAGES)
    reason = np.zeros((ny, nx), np.int8)
    for n, stage in enumerate(_STAGES):
        reason[best == n] = int(stage)
    reason[obstacles] = int(Reason.OBSTACLE)
    traversable = (best >= full) & ~obstacles
    return GroundTruth(
        traversable, reason, cell, float(terrain.x_min_m), float(terrain.y_min_m), spec.name, lim
    )


class _Turned:
    """The terrain's grid resampled on a grid turned by ``theta`` [rad]: index (i, j) of the
    turned grid is at u = u0 + j * cell along theta, v = v0 + i * cell across it, with
    ``margin`` cells beyond the map's turned bounding box on every side."""

    def __init__(self, xs: np.ndarray, ys: np.ndarray, cell: float, theta: float, margin: int):
        self.xs, self.ys, self.cell = xs, ys, cell
        self.c, self.s = math.cos(theta), math.sin(theta)
        if abs(self.c) < 1e-12:
            self.c = 0.0
        if abs(self.s) < 1e-12:
            self.s = 0.0
        corners_x = np.array([xs[0], xs[-1], xs[0], xs[-1]])
        corners_y = np.array([ys[0], ys[0], ys[-1], ys[-1]])
        u = self.c * corners_x + self.s * corners_y
        v = -self.s * corners_x + self.c * corners_y
        self.u0 = float(u.min()) - margin * cell
        self.v0 = float(v.min()) - margin * cell
        self.nu = int(np.ceil((u.max() - u.min()) / cell - 1e-9)) + 1 + 2 * margin
        self.nv = int(np.ceil((v.max() - v.min()) / cell - 1e-9)) + 1 + 2 * margin

    def sample(self, values: np.ndarray, order: int = 1) -> np.ndarray:
        """``values`` (ny, nx) on the turned grid (nv, nu), edge values outside the map."""
        uu = self.u0 + self.cell * np.arange(self.nu)
        vv = self.v0 + self.cell * np.arange(self.nv)
        fj = (self.c * uu[None, :] - self.s * vv[:, None] - self.xs[0]) / self.cell
        fi = (self.s * uu[None, :] + self.c * vv[:, None] - self.ys[0]) / self.cell
        ri, rj = np.rint(fi), np.rint(fj)
        if order == 0 or (np.abs(fi - ri).max() < 1e-6 and np.abs(fj - rj).max() < 1e-6):
            ny, nx = values.shape
            i = np.clip(ri, 0, ny - 1).astype(np.intp)
            j = np.clip(rj, 0, nx - 1).astype(np.intp)
            return values[i, j]
        return map_coordinates(values, [fi, fj], order=order, mode="nearest")

    def back(self, turned: np.ndarray) -> np.ndarray:
        """A turned-grid array (nv, nu) read back on the terrain's grid (nearest vertex)."""
        u = self.c * self.xs[None, :] + self.s * self.ys[:, None]
        v = -self.s * self.xs[None, :] + self.c * self.ys[:, None]
        j = np.rint((u - self.u0) / self.cell).astype(np.intp)
        i = np.rint((v - self.v0) / self.cell).astype(np.intp)
        return turned[np.clip(i, 0, self.nv - 1), np.clip(j, 0, self.nu - 1)]


def _shift(
    a: np.ndarray, du_m: float, dv_m: float, cell: float, margin: int, step: int
) -> np.ndarray:
    """``a`` (nv, nu) read at offset (du, dv) [m] from every pose, i.e. every ``step``-th
    vertex of the interior (``a`` less ``margin`` cells on each side)."""
    di, dj = round(dv_m / cell), round(du_m / cell)
    nv, nu = a.shape
    return a[margin + di : nv - margin + di : step, margin + dj : nu - margin + dj : step]


def _pose_levels(
    maps: dict,
    body: _Body,
    kernel: np.ndarray,
    lim: VehicleLimits,
    cell: float,
    margin: int,
    step: int,
) -> np.ndarray:
    """Per pose (every ``step``-th interior vertex of the turned grid, ``body`` facing and
    driving along ``body.sign`` u, its ride model's ``kernel``): how many of the geometric
    checks (the first four of ``_STAGES``) it passes in order (int8), and whether its chassis
    is clear of obstacles (bool)."""
    h = maps["h"]
    z = np.stack([_shift(maps["w"], u, v, cell, margin, step) for u, v in body.wheel_uv])
    pinv = body.pinv.astype(np.float32)
    s0, s1, s2 = np.tensordot(pinv, z, axes=1)  # the static plane
    slope = np.hypot(s1, s2)
    # the driven plane: each row is a straight pass, in driving order along body.sign u
    order = slice(None, None, int(body.sign))
    dev = ride_deviation(kernel, z[:, :, order], axis=-1)[:, :, order]
    a0, a1, a2 = s0 + dev[0], s1 + dev[1], s2 + dev[2]
    del dev, s0, s1, s2
    wu = body.wheel_uv.astype(np.float32)
    plane_w = a0[None] + wu[:, 0, None, None] * a1 + wu[:, 1, None, None] * a2
    lift = np.maximum(0.0, (z - plane_w).max(axis=0) - lim.compression_travel_m)
    del plane_w, z
    ok_tilt = slope <= math.tan(math.radians(lim.max_tilt_deg))
    ok_slope = slope <= math.tan(math.radians(lim.max_climb_deg))
    grade = np.max([_shift(maps["grade"], u, v, cell, margin, step) for u, v in body.wheel_uv], 0)
    ok_step = grade <= math.tan(math.radians(lim.max_wheel_grade_deg))
    # chassis: highest terrain over the plane, block by block
    over = np.full(a0.shape, -np.inf, np.float32)
    tmp = np.empty_like(over)
    for key, (su, sv) in body.slack.items():
        size = (2 * math.ceil(sv / cell - 1e-6) + 1, 2 * math.ceil(su / cell - 1e-6) + 1)
        cache = maps.setdefault("block_max", {})
        if size not in cache:  # both facings share the block sizes
            cache[size] = maximum_filter(h, size=size, mode="nearest")
        block_max = cache[size]
        for u, v, bottom, k in body.blocks:
            if k == key:
                np.subtract(_shift(block_max, u, v, cell, margin, step), bottom, out=tmp)
                tmp -= a1 * np.float32(u) + a2 * np.float32(v)
                np.maximum(over, tmp, out=over)
    su, sv = max(s[0] for s in body.slack.values()), max(s[1] for s in body.slack.values())
    over += np.abs(a1) * np.float32(su) + np.abs(a2) * np.float32(sv)
    ok_chassis = over <= a0 + lift - np.float32(lim.strike_margin_m)
    length, width = body.footprint
    rect = (2 * round(0.5 * width / cell) + 1, 2 * round(0.5 * length / cell) + 1)
    if "obstacle_hit" not in maps:
        maps["obstacle_hit"] = maximum_filter(maps["obstacle"], size=rect, mode="constant")
    hit = maps["obstacle_hit"]
    ok_obstacle = ~_shift(hit, 0.0, 0.0, cell, margin, step)
    level = np.zeros(a0.shape, np.int8)
    passed = np.ones(a0.shape, bool)
    for ok in (ok_tilt, ok_slope, ok_step, ok_chassis):
        passed &= ok
        level += passed
    return level, ok_obstacle


def _wheel_spread(
    level: np.ndarray,
    clear: np.ndarray,
    shape: tuple[int, int],
    body: _Body,
    lim: VehicleLimits,
    cell: float,
    margin: int,
    step: int,
) -> np.ndarray:
    """(nv, nu) int8 on the turned grid: per vertex, the best over the wheels (within half a
    tyre width across the heading) of the worst geometric level of the straight pass along u
    that has the vertex under the vehicle on that wheel's track (bumper to bumper), plus one
    where that is full and the pose with the wheel on the vertex is clear of obstacles."""
    length = body.footprint[0]
    window = 2 * math.ceil(0.5 * length / (step * cell)) + 1
    swept = minimum_filter1d(level, window, axis=1, mode="nearest")
    geometric = len(_STAGES) - 1
    out = np.zeros(shape, np.int8)
    half = round(0.5 * lim.tyre_width_m / cell)
    nv, nu = shape
    for u, v in body.wheel_uv:
        # the pass through the vertex at the pose's u + u_w, on the pose's track
        k = round(u / (step * cell))
        ahead = np.pad(swept, ((0, 0), (max(-k, 0), max(k, 0))), mode="edge")
        ahead = ahead[:, max(k, 0) : max(k, 0) + swept.shape[1]]
        value = ahead + ((ahead == geometric) & clear).astype(np.int8)
        for dv in range(-half, half + 1):
            di, dj = round(v / cell) + dv, round(u / cell)
            view = out[margin + di : nv - margin + di : step, margin + dj : nu - margin + dj : step]
            np.maximum(view, value, out=view)
    if step > 1:
        out = maximum_filter(out, size=step, origin=-(step // 2) if step % 2 == 0 else 0)
    return out


def pose_reasons(
    terrain: Terrain,
    spec: VehicleSpec,
    poses: np.ndarray,
    limits: VehicleLimits | None = None,
    *,
    path: bool = False,
) -> np.ndarray:
    """(N,) int8 :class:`Reason` of each vehicle pose: 0 where it passes every check.

    The same checks as :func:`ground_truth`, without its block bound: the wheel surface and
    its grade are read bilinearly at the wheels, the chassis boxes and the obstacle rectangle
    are sampled every cell. A straight route is feasible when every pose along it is
    (:mod:`scate_gym.ground_truth_check` labels its crossings so).

    Args:
        terrain: the map.
        spec: the vehicle.
        poses: (N, 3) vehicle centre x, y [m] and heading [rad], world frame.
        limits: default :func:`vehicle_limits` (``spec``).
        path: the poses are consecutive points of one path, evenly spaced (within 5 %), driven
            in their order at ``limits.speed_mps`` from rest on the first pose's ground: the
            chassis is checked in the body pose of the ride model (:mod:`scate_gym.ride`), as
            :func:`ground_truth` checks its passes. Without it each pose is checked at rest.

    Raises:
        ValueError: ``poses`` not (N, 3) finite numbers; with ``path``, fewer than 2 poses or
            spacings uneven or zero.
    """
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3 or not np.isfinite(poses).all():
        raise ValueError(f"poses must be (N, 3) finite x [m], y [m], yaw [rad]; got {poses.shape}")
    spacing = 0.0
    if path:
        if len(poses) < 2:
            raise ValueError(f"a path needs 2 or more poses, got {len(poses)}")
        gaps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
        if gaps.min() <= 0.0 or gaps.max() > 1.05 * gaps.min():
            raise ValueError(
                "a path's poses must be evenly spaced (within 5 %), got spacings "
                f"{gaps.min():.4g}-{gaps.max():.4g} m"
            )
        spacing = float(gaps.mean())
    lim = vehicle_limits(spec) if limits is None else limits
    h = np.asarray(terrain.heights_m, np.float64)
    cell = float(terrain.cell_size_m)
    wsurf = _wheel_surface(h, cell, lim.wheel_radius_m)
    gy, gx = np.gradient(wsurf, cell)
    grade_map = np.hypot(gx, gy)
    obstacles = obstacle_mask(terrain, lim.roof_m, 0.5 * lim.tyre_width_m).astype(np.float64)
    x0, y0 = terrain.x_min_m, terrain.y_min_m

    def world(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
        return poses[:, :1] + c * u - s * v, poses[:, 1:2] + s * u + c * v

    wheels = np.asarray(spec.wheel_positions_m, np.float64)[:, :2]
    wx, wy = world(wheels[None, :, 0], wheels[None, :, 1])  # (N, W)
    z = bilinear(wsurf, x0, y0, cell, wx, wy)
    coef = z @ np.linalg.pinv(np.column_stack([np.ones(len(wheels)), wheels])).T  # (N, 3)
    slope = np.hypot(coef[:, 1], coef[:, 2])
    if path:
        kernel = ride_kernel(spec, wheels, speed_mps=lim.speed_mps, spacing_m=spacing)
        coef = coef + ride_deviation(kernel, z.T, axis=-1).T
    a0, a1, a2 = coef[:, 0], coef[:, 1], coef[:, 2]
    plane_w = a0[:, None] + a1[:, None] * wheels[:, 0] + a2[:, None] * wheels[:, 1]
    lift = np.maximum(0.0, (z - plane_w).max(axis=1) - lim.compression_travel_m)
    ok_tilt = slope <= math.tan(math.radians(lim.max_tilt_deg))
    ok_slope = slope <= math.tan(math.radians(lim.max_climb_deg))
    grade = bilinear(grade_map, x0, y0, cell, wx, wy).max(axis=1)
    ok_step = grade <= math.tan(math.radians(lim.max_wheel_grade_deg))
    over = np.full(len(poses), -np.inf)
    base = spec.chassis_center_height_m
    for (cx, cy, cz), (sx, sy, sz) in spec.chassis_collision_boxes_m:
        nu, nv = math.ceil(sx / cell) + 1, math.ceil(sy / cell) + 1
        u, v = np.meshgrid(
            np.linspace(cx - sx / 2, cx + sx / 2, nu), np.linspace(cy - sy / 2, cy + sy / 2, nv)
        )
        u, v = u.ravel()[None, :], v.ravel()[None, :]
        px, py = world(u, v)
        above = bilinear(h, x0, y0, cell, px, py) - (
            a0[:, None] + a1[:, None] * u + a2[:, None] * v
        )
        over = np.maximum(over, (above - (base + cz - 0.5 * sz)).max(axis=1))
    ok_chassis = over <= lift - lim.strike_margin_m
    length, width = spec.chassis_size_m[0], spec.chassis_size_m[1]
    u, v = np.meshgrid(
        np.linspace(-length / 2, length / 2, math.ceil(length / cell) + 1),
        np.linspace(-width / 2, width / 2, math.ceil(width / cell) + 1),
    )
    px, py = world(u.ravel()[None, :], v.ravel()[None, :])
    ok_obstacle = bilinear(obstacles, x0, y0, cell, px, py).max(axis=1) < 0.5
    reason = np.zeros(len(poses), np.int8)
    passed = np.ones(len(poses), bool)
    for stage, ok in zip(
        _STAGES, (ok_tilt, ok_slope, ok_step, ok_chassis, ok_obstacle), strict=True
    ):
        reason[passed & ~ok] = int(stage)
        passed &= ok
    return reason


def point_labels(
    terrain: Terrain,
    spec: VehicleSpec,
    points_xyz: np.ndarray,
    semantic: np.ndarray,
    *,
    truth: GroundTruth | None = None,
) -> np.ndarray:
    """(N,) bool: LiDAR or map points (N, 3) [m, world frame] that ``spec`` can drive on.

    False for points of an obstacle class (:data:`~scate_gym.semantics.OBSTACLE_CLASSES`),
    else the :meth:`GroundTruth.at` label of the point's (x, y). ``truth`` reuses a label
    already computed for this terrain and vehicle.

    Raises:
        ValueError: ``points_xyz`` not (N, 3), ``semantic`` not (N,) integers, or ``truth``
            for another vehicle.
    """
    pts = np.asarray(points_xyz)
    sem = np.asarray(semantic)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points_xyz must have shape (N, 3) [m], got {pts.shape}")
    if sem.shape != (len(pts),) or not np.issubdtype(sem.dtype, np.integer):
        raise ValueError(
            f"semantic must be ({len(pts)},) integer classes (one per point), got "
            f"{sem.dtype} {sem.shape}"
        )
    if truth is None:
        truth = ground_truth(terrain, spec)
    elif truth.vehicle != spec.name:
        raise ValueError(f"truth is for vehicle {truth.vehicle!r}, not {spec.name!r}")
    obstacle = np.isin(sem, sorted(OBSTACLE_CLASSES))
    return ~obstacle & truth.at(pts[:, 0], pts[:, 1])
