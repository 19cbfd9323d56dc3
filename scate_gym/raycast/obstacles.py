"""The obstacle kernel: where a segment first enters one of the scene's primitives.

Cylinders (axis z, full height ``size_m[2]``), spheres and boxes are exact: Bullet's internal
collision margin does not round their edges for ray tests. Ellipsoids are the convex hull of
:func:`scate_gym.world._ellipsoid_vertices` (a 10 x 20 latitude-longitude polytope), grown by
the hull's collision margin :data:`~scate_gym.raycast.scene.HULL_MARGIN_M`. A segment that
starts inside an obstacle does not hit that obstacle. The segment visits the buckets of
:mod:`scate_gym.raycast.scene` along its path in order and stops at the first hit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from scate_gym.raycast.jit import JIT, MAX_STEPS, NUDGE_CELLS, slab
from scate_gym.raycast.scene import KIND_BOX, KIND_CYLINDER, KIND_SPHERE, SceneArrays


@numba.njit(**JIT)
def _entry(t_in: float, t_out: float, t_max: float) -> float:
    """Entry fraction of an interval ``[t_in, t_out]`` hit from outside, ``inf`` if the
    segment misses it, starts inside it, or enters it after ``t_max``."""
    if t_in > t_out or t_in < 0.0 or t_in > t_max:
        return np.inf
    return t_in


@numba.njit(inline="always", **JIT)
def obstacle_hit(
    k: int,
    sx: float,
    sy: float,
    sz: float,
    dx: float,
    dy: float,
    dz: float,
    t_max: float,
    scene: SceneArrays,
) -> float:
    """Entry fraction of segment ``s + t d`` (world frame [m]) into obstacle ``k`` of
    ``scene`` (0 <= t <= t_max), or ``inf``."""
    center = scene.obstacle_center_m
    size = scene.obstacle_size_m
    ox = sx - center[k, 0]
    oy = sy - center[k, 1]
    oz = sz - center[k, 2]
    code = scene.obstacle_kind[k]
    if code == KIND_CYLINDER:
        rr = size[k, 0]
        half = 0.5 * size[k, 2]
        a2 = dx * dx + dy * dy
        c2 = ox * ox + oy * oy - rr * rr
        if a2 == 0.0:
            if c2 > 0.0:
                return np.inf
            t_in, t_out = -np.inf, np.inf
        else:
            b2 = dx * ox + dy * oy
            d2 = b2 * b2 - a2 * c2
            if d2 < 0.0:
                return np.inf
            q = math.sqrt(d2)
            t_in, t_out = (-b2 - q) / a2, (-b2 + q) / a2
        t_in, t_out = slab(oz, dz, -half, half, t_in, t_out)
        return _entry(t_in, t_out, t_max)
    # Bounding sphere (the exact shape for spheres): reject misses early.
    aa = dx * dx + dy * dy + dz * dz
    bb = dx * ox + dy * oy + dz * oz
    r = scene.obstacle_radius_m[k]
    cc = ox * ox + oy * oy + oz * oz - r * r
    disc = bb * bb - aa * cc
    if disc < 0.0 or aa == 0.0:
        return np.inf
    root = math.sqrt(disc)
    ts_in = (-bb - root) / aa
    ts_out = (-bb + root) / aa
    if ts_out < 0.0 or ts_in > t_max:
        return np.inf
    if code == KIND_SPHERE:
        return _entry(ts_in, ts_out, t_max)
    # Boxes and hulls: into the obstacle's frame (yaw about z).
    c = scene.obstacle_yaw_cs[k, 0]
    s = scene.obstacle_yaw_cs[k, 1]
    lx = c * ox + s * oy
    ly = -s * ox + c * oy
    ldx = c * dx + s * dy
    ldy = -s * dx + c * dy
    if code == KIND_BOX:
        t_in, t_out = slab(lx, ldx, -size[k, 0], size[k, 0], -np.inf, np.inf)
        t_in, t_out = slab(ly, ldy, -size[k, 1], size[k, 1], t_in, t_out)
        t_in, t_out = slab(oz, dz, -size[k, 2], size[k, 2], t_in, t_out)
        return _entry(t_in, t_out, t_max)
    planes = scene.planes
    t_in, t_out = -np.inf, np.inf
    for p in range(scene.obstacle_plane_start[k], scene.obstacle_plane_start[k + 1]):
        nx = planes[p, 0]
        ny = planes[p, 1]
        nz = planes[p, 2]
        num = planes[p, 3] - (nx * lx + ny * ly + nz * oz)
        den = nx * ldx + ny * ldy + nz * dz
        if den == 0.0:
            if num < 0.0:
                return np.inf
        elif den < 0.0:
            t_in = max(t_in, num / den)
        else:
            t_out = min(t_out, num / den)
        if t_in > t_out:
            return np.inf
    return _entry(t_in, t_out, t_max)


@numba.njit(inline="always", **JIT)
def obstacles_hit(
    sx: float,
    sy: float,
    sz: float,
    dx: float,
    dy: float,
    dz: float,
    t_max: float,
    scene: SceneArrays,
) -> tuple[float, int]:
    """First obstacle entry of segment ``s + t d`` (world frame [m]) up to ``t_max``:
    (fraction, index into ``terrain.obstacles``) or (``inf``, -1). Walks the buckets along the
    segment in order."""
    center = scene.obstacle_center_m
    z_range = scene.obstacle_z_range_m
    b_origin = scene.bucket_origin_m
    b_start = scene.bucket_start
    b_items = scene.bucket_items
    b_top = scene.bucket_top_m
    foot2 = scene.obstacle_footprint_sq_m2
    nbx = scene.bucket_shape[0]
    nby = scene.bucket_shape[1]
    inv = 1.0 / scene.bucket_size_m
    us = (sx - b_origin[0]) * inv
    vs = (sy - b_origin[1]) * inv
    du = dx * inv
    dv = dy * inv
    t0, t1 = slab(us, du, 0.0, float(nbx), 0.0, t_max)
    t0, t1 = slab(vs, dv, 0.0, float(nby), t0, t1)
    t0, t1 = slab(sz, dz, z_range[0] - 1e-6, z_range[1] + 1e-6, t0, t1)
    best = np.inf
    best_k = -1
    if not t0 <= t1:
        return best, best_k
    # Amanatides-Woo walk over the buckets, from the bucket holding the point just past t0.
    m = max(abs(du), abs(dv))
    tp = min(t0 + NUDGE_CELLS / m, t1) if m > 0.0 else t0
    bi = min(max(math.floor(us + tp * du), 0), nbx - 1)
    bj = min(max(math.floor(vs + tp * dv), 0), nby - 1)
    step_i = 1 if du > 0.0 else (-1 if du < 0.0 else 0)
    step_j = 1 if dv > 0.0 else (-1 if dv < 0.0 else 0)
    inv_du = 1.0 / du if du != 0.0 else 0.0
    inv_dv = 1.0 / dv if dv != 0.0 else 0.0
    dxy2 = dx * dx + dy * dy
    seen0 = seen1 = seen2 = seen3 = -1
    t = t0
    for _ in range(MAX_STEPS):
        ti = (bi + (step_i > 0) - us) * inv_du if step_i != 0 else np.inf
        tj = (bj + (step_j > 0) - vs) * inv_dv if step_j != 0 else np.inf
        t_exit = min(ti, tj, t1)
        row = bj * nbx + bi
        lo = b_start[row]
        if min(sz + t * dz, sz + t_exit * dz) > b_top[row]:
            lo = b_start[row + 1]  # the segment passes above everything in the bucket
        t = t_exit
        for q in range(lo, b_start[row + 1]):
            k = b_items[q]
            # An obstacle that spans several buckets is met again: test it once.
            if k == seen0 or k == seen1 or k == seen2 or k == seen3:
                continue
            seen3, seen2, seen1, seen0 = seen2, seen1, seen0, k
            # Cheap rejection: the segment's line passes outside the footprint circle.
            cross = (sx - center[k, 0]) * dy - (sy - center[k, 1]) * dx
            if cross * cross > foot2[k] * dxy2:
                continue
            tk = obstacle_hit(k, sx, sy, sz, dx, dy, dz, t_max, scene)
            if tk < best:
                best = tk
                best_k = k
        if best <= t_exit or t_exit >= t1:
            break
        if ti < tj:
            bi += step_i
            if bi < 0 or bi >= nbx:
                break
        else:
            bj += step_j
            if bj < 0 or bj >= nby:
                break
    return best, best_k
