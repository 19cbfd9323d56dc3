"""The height-field kernel: where a segment first crosses the triangulated ground.

Vertex ``(i, j)`` (row ``i`` along y, column ``j`` along x) sits at world
``(x_min + j * cell, y_min + i * cell, heights[i, j])``. Every quad is split along the
diagonal from vertex ``(i, j + 1)`` to ``(i + 1, j)`` (``btHeightfieldTerrainShape`` without
diamond or zig-zag subdivision), both triangles are two-sided, and a segment hits a triangle
only where it crosses the triangle's plane strictly between its ends. Nothing exists outside
the grid. The walk descends the max-height pyramid of :mod:`scate_gym.raycast.scene` and skips
every block the segment passes above.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from scate_gym.raycast.jit import JIT, MAX_STEPS, NUDGE_CELLS, slab
from scate_gym.raycast.scene import CHUNK, SceneArrays


@numba.njit(**JIT)
def cell_hit(
    h: np.ndarray, i: int, j: int, a0: float, b0: float, z0: float, da: float, db: float, dz: float
) -> float:
    """First crossing (0 < t < 1) of the two triangles of cell (row ``i``, column ``j``) by
    the segment ``(a0, b0, z0) + t (da, db, dz)`` in cell-local grid units (a along x, b along
    y, both 0..1 over the cell; z in m); ``inf`` if none."""
    h00 = h[i, j]
    h10 = h[i, j + 1]
    h01 = h[i + 1, j]
    h11 = h[i + 1, j + 1]
    tol = 1e-7
    best = np.inf
    # Lower-left triangle (0,0), (1,0), (0,1): z = h00 + (h10 - h00) a + (h01 - h00) b.
    ga = h10 - h00
    gb = h01 - h00
    f0 = z0 - h00 - ga * a0 - gb * b0
    f1 = dz - ga * da - gb * db
    if f1 != 0.0:
        t = -f0 / f1
        if 0.0 < t < 1.0:
            a = a0 + t * da
            b = b0 + t * db
            if a >= -tol and b >= -tol and a + b <= 1.0 + tol:
                best = t
    # Upper-right triangle (1,1), (0,1), (1,0): z = h11 + (h01 - h11)(1 - a) + (h10 - h11)(1 - b).
    ga = h11 - h01
    gb = h11 - h10
    f0 = z0 - h11 + ga * (1.0 - a0) + gb * (1.0 - b0)
    f1 = dz - ga * da - gb * db
    if f1 != 0.0:
        t = -f0 / f1
        if 0.0 < t < best and t < 1.0:
            a = a0 + t * da
            b = b0 + t * db
            if a <= 1.0 + tol and b <= 1.0 + tol and a + b >= 1.0 - tol:
                best = t
    return best


@numba.njit(**JIT)
def chunk_skipped(
    cx: int,
    cz: int,
    us: float,
    vs: float,
    sz: float,
    du: float,
    dv: float,
    dz: float,
    c_min: float,
    c_max: float,
) -> bool:
    """Whether Bullet skips chunk (``cx``, ``cz``) for segment ``(us, vs, sz) + t (du, dv, dz)``
    (grid units along x and y, metres along z).

    ``btHeightfieldTerrainShape::performRaycast`` walks the chunks of its accelerator along a
    segment at least one chunk long (in the plane) and skips a chunk when the segment's entry
    point and exit point are both above its highest vertex or both below its lowest one, but it
    reads the entry point's *y grid coordinate* where it means its height (``enterPos[1]``).
    This reproduces that test, so that the segments it lets through the ground agree.
    """
    te, tx = slab(us, du, cx * CHUNK, (cx + 1) * CHUNK, 0.0, 1.0)
    te, tx = slab(vs, dv, cz * CHUNK, (cz + 1) * CHUNK, te, tx)
    enter_y = vs + te * dv
    exit_z = sz + tx * dz
    return (enter_y > c_max and exit_z > c_max) or (enter_y < c_min and exit_z < c_min)


@numba.njit(**JIT)
def _chunk_skipped_at(
    u: int,
    v: int,
    us: float,
    vs: float,
    sz: float,
    du: float,
    dv: float,
    dz: float,
    chunk_min: np.ndarray,
    chunk_max: np.ndarray,
) -> bool:
    """:func:`chunk_skipped` for the chunk of cell (column ``u``, row ``v``); chunks outside
    the accelerator are skipped."""
    cx = u // CHUNK
    cz = v // CHUNK
    if u < 0 or v < 0 or cx >= chunk_min.shape[1] or cz >= chunk_min.shape[0]:
        return True
    return chunk_skipped(cx, cz, us, vs, sz, du, dv, dz, chunk_min[cz, cx], chunk_max[cz, cx])


@numba.njit(inline="always", **JIT)
def terrain_hit(
    sx: float, sy: float, sz: float, dx: float, dy: float, dz: float, scene: SceneArrays
) -> float:
    """Hit fraction of segment ``s + t d`` (t in (0, 1), world frame [m]) on the height field
    of ``scene``, ``inf`` if none.

    With ``scene.chunk_min_m`` / ``chunk_max_m`` non-empty, cells of the ``CHUNK`` x ``CHUNK``
    chunks that Bullet's chunk test skips are skipped too (see :func:`chunk_skipped`)."""
    h = scene.heights_m
    pyr = scene.pyramid
    pyr_off = scene.pyramid_offset
    pyr_w = scene.pyramid_width
    chunk_min = scene.chunk_min_m
    chunk_max = scene.chunk_max_m
    ny, nx = h.shape
    top = len(pyr_off) - 1
    inv = 1.0 / scene.cell_size_m
    us = (sx - scene.x_min_m) * inv
    vs = (sy - scene.y_min_m) * inv
    du = dx * inv
    dv = dy * inv
    t0, t1 = slab(us, du, 0.0, nx - 1.0, 0.0, 1.0)
    t0, t1 = slab(vs, dv, 0.0, ny - 1.0, t0, t1)
    t0, t1 = slab(sz, dz, scene.h_min_m - 1e-6, scene.h_max_m + 1e-6, t0, t1)
    if not t0 <= t1:
        return np.inf
    m = max(abs(du), abs(dv))
    nudge = NUDGE_CELLS / m if m > 0.0 else 0.0
    inv_du = 1.0 / du if du != 0.0 else 0.0
    inv_dv = 1.0 / dv if dv != 0.0 else 0.0
    use_chunks = chunk_min.size > 0 and du * du + dv * dv >= CHUNK * CHUNK
    rising = dz > 0.0
    t = t0
    # Start at the level whose blocks are about as long as the segment's path over the map.
    level = min(top, max(0, int(math.log2(m * (t1 - t0) + 1.0))))
    ci_old = -1
    cj_old = -1
    for _ in range(MAX_STEPS):
        # The cell just past t (t is where the segment enters the next block).
        tp = min(t + nudge, t1)
        ci = min(max(math.floor(us + tp * du), 0), nx - 2)
        cj = min(max(math.floor(vs + tp * dv), 0), ny - 2)
        # Climb while the new block lies in another parent block (or the segment rises,
        # so that the parent may now pass).
        if ci_old >= 0:
            while level < top and (
                rising
                or (ci >> (level + 1)) != (ci_old >> (level + 1))
                or (cj >> (level + 1)) != (cj_old >> (level + 1))
            ):
                level += 1
                if rising:
                    break
        ci_old = ci
        cj_old = cj
        z_t = sz + t * dz
        t_exit = t1
        while True:
            size = 1 << level
            bi = ci >> level
            bj = cj >> level
            t_exit = t1
            if du > 0.0:
                t_exit = min(t_exit, (min((bi + 1) * size, nx - 1) - us) * inv_du)
            elif du < 0.0:
                t_exit = min(t_exit, (bi * size - us) * inv_du)
            if dv > 0.0:
                t_exit = min(t_exit, (min((bj + 1) * size, ny - 1) - vs) * inv_dv)
            elif dv < 0.0:
                t_exit = min(t_exit, (bj * size - vs) * inv_dv)
            if t_exit < tp:
                t_exit = tp
            if min(z_t, sz + t_exit * dz) > pyr[pyr_off[level] + bj * pyr_w[level] + bi]:
                break  # the segment passes above the whole block
            if level > 0:
                level -= 1
                continue
            process = True
            if use_chunks:
                # Bullet tests a cell if its chunk passes the chunk test, or if the segment has
                # just left a chunk that passes it (each chunk's cell walk ends in the cell past
                # its exit).
                process = not _chunk_skipped_at(
                    ci, cj, us, vs, sz, du, dv, dz, chunk_min, chunk_max
                )
                if not process and t - nudge >= 0.0:
                    pu = math.floor(us + (t - nudge) * du)
                    pv = math.floor(vs + (t - nudge) * dv)
                    if pu // CHUNK != ci // CHUNK or pv // CHUNK != cj // CHUNK:
                        process = not _chunk_skipped_at(
                            pu, pv, us, vs, sz, du, dv, dz, chunk_min, chunk_max
                        )
            if process:
                th = cell_hit(h, cj, ci, us - ci, vs - cj, sz, du, dv, dz)
                if th < np.inf:
                    return th
            break
        if t_exit >= t1:
            return np.inf
        t = t_exit
    return np.inf
