"""A ray caster for ScaTE scenes: a 2.5D height field plus simple obstacle primitives.

It answers what PyBullet's ``rayTestBatch`` answers for the same world (see
:mod:`scate_gym.world`), an order of magnitude faster: the first surface that each segment
``start -> end`` crosses, as a hit fraction along the segment, a hit point and what was hit
(the height field or obstacle ``k`` of ``terrain.obstacles``).

Geometry, as Bullet builds it (measured against ``rayTestBatch``, see
``tests/scate_gym/test_raycast.py``):

- Height field: vertex ``(i, j)`` (row ``i`` along y, column ``j`` along x) sits at world
  ``(x_min + j * cell, y_min + i * cell, heights[i, j])``. Every quad is split along the diagonal
  from vertex ``(i, j + 1)`` to ``(i + 1, j)`` (``btHeightfieldTerrainShape`` without diamond or
  zig-zag subdivision), both triangles are two-sided, and a segment hits a triangle only where it
  crosses the triangle's plane strictly between its ends. Nothing exists outside the grid.
- Cylinders (axis z, full height ``size_m[2]``), spheres and boxes are exact: Bullet's internal
  collision margin does not round their edges for ray tests.
- Ellipsoids are the convex hull of :func:`scate_gym.world._ellipsoid_vertices` (a 10 x 20
  latitude-longitude polytope), grown by the hull's collision margin of 1 mm.
- A segment that starts inside an obstacle does not hit that obstacle.

Where the two differ: Bullet's convex ray test stops within about a millimetre of a surface, so
a ray that grazes an obstacle within that distance may hit in one and miss in the other, and
its range may differ by more than 1 cm (about 0.05 % of LiDAR rays on the ``train`` scene).
Bullet's height-field ray cast also skips some chunks of the grid that a *rising* segment
crosses (see :func:`_chunk_skipped`), so a segment that starts below the ground may pass
through it; this caster hits the first surface instead, or reproduces the skip with
``HeightfieldScene.from_terrain(terrain, bullet_chunks=True)``. LiDAR rays from above the
ground are hardly affected (11 of 2.6 million rays from 20 sensor poses on ``train``).

Acceleration: a max-height pyramid over the height-field cells (level ``k`` holds the highest
vertex of each ``2^k x 2^k`` block of cells) lets a ray skip every block it passes above; a
coarse 2D bucket grid lists the obstacles whose footprint touches each bucket, and a ray visits
the buckets along its path in order, stopping at the first hit. Rays run in parallel on all
cores (numba, compiled on a machine's first use and cached on disk; a process forked from one
that already cast in parallel casts on one thread, as GNU OpenMP does not survive a fork).

Frames: everything is in the world frame [m].
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass

import numba
import numpy as np

from scate_gym.terrain import Obstacle, Terrain

__all__ = ["HULL_MARGIN_M", "HeightfieldScene", "RayHits"]

HULL_MARGIN_M = 0.001
"""Collision margin of PyBullet's convex-hull mesh shapes (the ellipsoids) [m]: a ray sees the
hull grown by this much (measured: a ray along an axis hits ``a + 0.001``)."""

KIND_CYLINDER, KIND_SPHERE, KIND_BOX, KIND_ELLIPSOID = 0, 1, 2, 3
_KINDS = {"cylinder": KIND_CYLINDER, "sphere": KIND_SPHERE, "box": KIND_BOX}
_KINDS["ellipsoid"] = KIND_ELLIPSOID
_ELLIPSOID_LAT, _ELLIPSOID_LON = 10, 20
"""Latitude and longitude counts of the ellipsoid hull (as ``world._ellipsoid_vertices``)."""
_BUCKET_M = 2.0
"""Side of an obstacle bucket [m]."""
_NUDGE_CELLS = 1e-9
"""How far past a block boundary a ray's position is probed to find the next block [cells]."""
_MAX_STEPS = 1_000_000
"""Safety cap on traversal steps per ray (never reached by finite rays in a finite map)."""
_BLOCK = 64
"""Rays are cast in contiguous blocks of this many (cache-friendly) ..."""
_CHUNKS = 64
"""... and the blocks are dealt to threads in this many interleaved chunks, so that every
thread gets rays from every part of a scan (downward rays cost more than upward ones)."""
_CHUNK = 16
"""Side of the chunks of Bullet's height-field accelerator (``buildAccelerator()``) [cells]."""


@dataclass(frozen=True, eq=False)
class RayHits:
    """What a batch of ``N`` segments hit, in the order they were given.

    ``rayTestBatch`` conventions: ``fraction`` is 1 and ``point_m`` is 0 where nothing was hit.
    """

    hit: np.ndarray
    """(N,) bool: the segment hit the height field or an obstacle."""
    obstacle: np.ndarray
    """(N,) int64 index into ``terrain.obstacles`` of the obstacle hit; -1 for the height field
    or no hit."""
    fraction: np.ndarray
    """(N,) float64 hit position along the segment, 0 at ``start`` and 1 at ``end``."""
    point_m: np.ndarray
    """(N, 3) float64 world-frame hit point ``start + fraction * (end - start)`` [m]."""

    @property
    def terrain(self) -> np.ndarray:
        """(N,) bool: the segment hit the height field."""
        return self.hit & (self.obstacle < 0)


@functools.cache
def _unit_hull() -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) of the unit-sphere latitude-longitude polytope, in the order of
    :func:`scate_gym.world._ellipsoid_vertices`, and its faces (F, 3) as vertex indices: the
    triangles around each pole and one (planar) trapezoid, given by three of its corners,
    between each pair of neighbouring rings."""
    n_lat, n_lon = _ELLIPSOID_LAT, _ELLIPSOID_LON
    verts = [[0.0, 0.0, 1.0]]
    for i in range(1, n_lat):
        theta = math.pi * i / n_lat
        for j in range(n_lon):
            phi = 2 * math.pi * j / n_lon
            verts.append(
                [math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)]
            )
    verts.append([0.0, 0.0, -1.0])

    def ring(i: int, j: int) -> int:
        return 1 + (i - 1) * n_lon + j % n_lon

    south = len(verts) - 1
    faces = []
    for j in range(n_lon):
        faces.append((0, ring(1, j), ring(1, j + 1)))
        faces.append((south, ring(n_lat - 1, j + 1), ring(n_lat - 1, j)))
        for i in range(1, n_lat - 1):
            faces.append((ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)))
    return np.array(verts), np.array(faces)


def ellipsoid_hull_planes(a: float, b: float, c: float) -> np.ndarray:
    """Face planes of the convex hull of the ellipsoid polytope with semi-axes ``a, b, c`` [m]
    (the mesh of :func:`scate_gym.world._ellipsoid_vertices`).

    Returns:
        (200, 4) float64 rows ``(nx, ny, nz, d)``: unit outward normal and offset [m] of each
        face in the ellipsoid's own frame, so that the hull is ``{x : n . x <= d}``. The hull
        margin is not included.
    """
    unit, faces = _unit_hull()
    verts = unit * np.array([a, b, c])
    p0, p1, p2 = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    normal = np.cross(p1 - p0, p2 - p0)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    offset = np.einsum("ij,ij->i", normal, p0)
    normal[offset < 0] *= -1.0
    offset = np.abs(offset)
    # Every vertex lies inside every plane: these are the hull's faces (an affine image of a
    # convex polytope keeps its faces).
    if (verts @ normal.T - offset).max() > 1e-9 * max(a, b, c):  # pragma: no cover
        raise RuntimeError("ellipsoid hull construction produced a non-supporting plane")
    return np.column_stack([normal, offset])


def _max_pyramid(heights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Max-height pyramid of the cells of ``heights`` (ny, nx) [m].

    Returns a flat float64 buffer and per level its offset and width (blocks along x); a level
    is stored row-major (rows along y). Level 0 holds each cell's highest corner, level ``k``
    the highest vertex of each block of ``2^k x 2^k`` cells (blocks at the far edges are
    smaller).
    """
    h = heights
    level = np.maximum(np.maximum(h[:-1, :-1], h[:-1, 1:]), np.maximum(h[1:, :-1], h[1:, 1:]))
    levels = [level]
    while max(level.shape) > 1:
        ny, nx = level.shape
        pad = np.full((ny + ny % 2, nx + nx % 2), -np.inf)
        pad[:ny, :nx] = level
        level = np.maximum(
            np.maximum(pad[0::2, 0::2], pad[0::2, 1::2]),
            np.maximum(pad[1::2, 0::2], pad[1::2, 1::2]),
        )
        levels.append(level)
    sizes = np.array([lv.size for lv in levels])
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    flat = np.concatenate([lv.ravel() for lv in levels]).astype(np.float64)
    widths = np.array([lv.shape[1] for lv in levels], dtype=np.int64)
    return flat, offsets, widths


def _chunk_ranges(heights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest vertex of each ``_CHUNK`` x ``_CHUNK`` chunk of ``heights`` (ny, nx),
    one extra vertex row and column included, as ``btHeightfieldTerrainShape::buildAccelerator``
    computes them [m]."""
    ny, nx = heights.shape
    cy, cx = -(-ny // _CHUNK), -(-nx // _CHUNK)
    lo = np.empty((cy, cx))
    hi = np.empty((cy, cx))
    for i in range(cy):
        for j in range(cx):
            block = heights[i * _CHUNK : (i + 1) * _CHUNK + 1, j * _CHUNK : (j + 1) * _CHUNK + 1]
            lo[i, j], hi[i, j] = block.min(), block.max()
    return lo, hi


@dataclass(frozen=True, eq=False)
class HeightfieldScene:
    """A terrain's height field and obstacles, laid out for the ray-casting kernel.

    Build it once per terrain with :meth:`from_terrain` (about 0.1 s for a 1001 x 1001 grid)
    and cast with :meth:`cast`. All arrays are read-only after construction.
    """

    heights_m: np.ndarray
    """(ny, nx) float64 vertex heights [m]."""
    x_min_m: float
    y_min_m: float
    cell_size_m: float
    pyramid: np.ndarray
    """Flat float64 max-height pyramid (see :func:`_max_pyramid`) [m]."""
    pyramid_offset: np.ndarray
    pyramid_width: np.ndarray
    h_min_m: float
    """Lowest vertex [m]."""
    h_max_m: float
    """Highest vertex [m]."""
    obstacle_kind: np.ndarray
    """(K,) int64 ``KIND_*`` code of each obstacle."""
    obstacle_center_m: np.ndarray
    """(K, 3) float64 primitive centre [m]."""
    obstacle_size_m: np.ndarray
    """(K, 3) float64 ``Obstacle.size_m`` (cylinder: radius, radius, full height) [m]."""
    obstacle_yaw_cs: np.ndarray
    """(K, 2) float64 cos and sin of the obstacle's yaw about z."""
    obstacle_radius_m: np.ndarray
    """(K,) float64 radius of a sphere about the centre that holds the primitive [m]."""
    obstacle_footprint_m: np.ndarray
    """(K,) float64 radius of a vertical cylinder about the centre that holds it [m]."""
    obstacle_plane_start: np.ndarray
    """(K + 1,) int64: the face planes of obstacle ``k`` are rows ``[start[k], start[k+1])`` of
    ``planes`` (ellipsoids only)."""
    planes: np.ndarray
    """(P, 4) float64 hull face planes in the obstacle's frame, margin included [m]."""
    obstacle_z_range_m: np.ndarray
    """(2,) float64 lowest bottom and highest top over all obstacles [m]."""
    bucket_origin_m: np.ndarray
    """(2,) float64 world (x, y) of the bucket grid's corner [m]."""
    bucket_size_m: float
    bucket_shape: np.ndarray
    """(2,) int64 buckets along (x, y)."""
    bucket_start: np.ndarray
    """(nbx * nby + 1,) int64 CSR row starts; bucket ``(bx, by)`` is row ``by * nbx + bx``."""
    bucket_items: np.ndarray
    """int64 obstacle indices of each bucket, CSR order."""
    bucket_top_m: np.ndarray
    """(nbx * nby,) float64 highest obstacle top in each bucket; -inf where empty [m]."""
    chunk_min_m: np.ndarray
    """(ceil(ny / 16), ceil(nx / 16)) float64 lowest vertex of each chunk of Bullet's height-field
    accelerator (vertices ``16 c .. 16 c + 16``); (0, 0) when Bullet's chunk test is off [m]."""
    chunk_max_m: np.ndarray
    """Highest vertex of each chunk, as ``chunk_min_m`` [m]."""

    @classmethod
    def from_terrain(
        cls, terrain: Terrain, *, bullet_chunks: bool = False, bucket_size_m: float = _BUCKET_M
    ) -> HeightfieldScene:
        """Precompute the kernel's arrays for ``terrain``.

        Args:
            terrain: the height field and obstacles (classes are not needed).
            bullet_chunks: reproduce the chunk test of Bullet's height-field ray cast, which
                lets some rising segments through the ground (see :func:`_chunk_skipped`);
                ``False`` casts against the exact surface everywhere.
            bucket_size_m: side of the obstacle buckets [m].
        """
        heights = np.ascontiguousarray(terrain.heights_m, dtype=np.float64)
        pyramid, offset, width = _max_pyramid(heights)
        obs: tuple[Obstacle, ...] = terrain.obstacles
        k = len(obs)
        kind = np.array([_KINDS[o.kind] for o in obs], dtype=np.int64)
        center = np.array([o.position_m for o in obs], dtype=np.float64).reshape(k, 3)
        size = np.array([o.size_m for o in obs], dtype=np.float64).reshape(k, 3)
        yaw = np.array([o.yaw_rad for o in obs], dtype=np.float64)
        yaw_cs = np.column_stack([np.cos(yaw), np.sin(yaw)]).reshape(k, 2)
        radius = np.empty(k)
        half_z = np.empty(k)
        plane_blocks = []
        plane_start = np.zeros(k + 1, dtype=np.int64)
        for n, o in enumerate(obs):
            sx, sy, sz = o.size_m
            if o.kind == "cylinder":
                radius[n], half_z[n] = math.hypot(sx, 0.5 * sz), 0.5 * sz
            elif o.kind == "sphere":
                radius[n], half_z[n] = sx, sx
            elif o.kind == "box":
                radius[n], half_z[n] = math.sqrt(sx * sx + sy * sy + sz * sz), sz
            else:
                planes = ellipsoid_hull_planes(sx, sy, sz)
                planes[:, 3] += HULL_MARGIN_M
                plane_blocks.append(planes)
                radius[n], half_z[n] = max(sx, sy, sz) + HULL_MARGIN_M, sz + HULL_MARGIN_M
            plane_start[n + 1] = plane_start[n] + (
                len(plane_blocks[-1]) if o.kind == "ellipsoid" else 0
            )
        planes_all = np.concatenate(plane_blocks) if plane_blocks else np.zeros((0, 4))
        # Footprint (xy) radius: horizontal extent about the centre.
        foot = np.array(
            [
                (o.footprint_radius_m + (HULL_MARGIN_M if o.kind == "ellipsoid" else 0.0))
                for o in obs
            ]
        ).reshape(k)
        if k:
            z_range = np.array([(center[:, 2] - half_z).min(), (center[:, 2] + half_z).max()])
            lo = (center[:, :2] - foot[:, None]).min(axis=0)
            hi = (center[:, :2] + foot[:, None]).max(axis=0)
        else:
            z_range = np.array([np.inf, -np.inf])
            lo, hi = np.zeros(2), np.zeros(2)
        shape = np.maximum(np.ceil((hi - lo) / bucket_size_m).astype(np.int64), 1)
        lists: list[list[int]] = [[] for _ in range(int(shape[0] * shape[1]))]
        for n in range(k):
            b0 = np.floor((center[n, :2] - foot[n] - lo) / bucket_size_m).astype(np.int64)
            b1 = np.floor((center[n, :2] + foot[n] - lo) / bucket_size_m).astype(np.int64)
            b0, b1 = np.clip(b0, 0, shape - 1), np.clip(b1, 0, shape - 1)
            for by in range(b0[1], b1[1] + 1):
                for bx in range(b0[0], b1[0] + 1):
                    lists[by * shape[0] + bx].append(n)
        start = np.zeros(len(lists) + 1, dtype=np.int64)
        start[1:] = np.cumsum([len(items) for items in lists])
        items = np.array([n for row in lists for n in row], dtype=np.int64)
        top = center[:, 2] + half_z
        bucket_top = np.array([max((top[n] for n in row), default=-np.inf) for row in lists])
        if bullet_chunks:
            chunk_min, chunk_max = _chunk_ranges(heights)
        else:
            chunk_min = chunk_max = np.zeros((0, 0))
        scene = cls(
            heights_m=heights,
            x_min_m=float(terrain.x_min_m),
            y_min_m=float(terrain.y_min_m),
            cell_size_m=float(terrain.cell_size_m),
            pyramid=pyramid,
            pyramid_offset=offset,
            pyramid_width=width,
            h_min_m=float(heights.min()),
            h_max_m=float(heights.max()),
            obstacle_kind=kind,
            obstacle_center_m=center,
            obstacle_size_m=size,
            obstacle_yaw_cs=yaw_cs,
            obstacle_radius_m=radius,
            obstacle_footprint_m=foot,
            obstacle_plane_start=plane_start,
            planes=planes_all,
            obstacle_z_range_m=z_range,
            bucket_origin_m=lo.astype(np.float64),
            bucket_size_m=float(bucket_size_m),
            bucket_shape=shape,
            bucket_start=start,
            bucket_items=items,
            bucket_top_m=bucket_top,
            chunk_min_m=chunk_min,
            chunk_max_m=chunk_max,
        )
        for value in vars(scene).values():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
        return scene

    def cast(self, starts_m: np.ndarray, ends_m: np.ndarray) -> RayHits:
        """Cast the segments ``starts_m[i] -> ends_m[i]``, both (N, 3) world frame [m].

        A segment with a non-finite coordinate or zero length hits nothing. A segment that
        starts below the ground hits the ground from below (the surface it crosses first);
        one that starts outside the map can hit the map where it enters it.
        """
        starts = np.ascontiguousarray(starts_m, dtype=np.float64)
        ends = np.ascontiguousarray(ends_m, dtype=np.float64)
        if starts.ndim != 2 or starts.shape[1] != 3 or starts.shape != ends.shape:
            raise ValueError(
                f"starts_m and ends_m must both be (N, 3) arrays, got {starts.shape} and "
                f"{ends.shape}"
            )
        n = len(starts)
        obstacle = np.empty(n, dtype=np.int64)
        fraction = np.empty(n, dtype=np.float64)
        point = np.empty((n, 3), dtype=np.float64)
        kernel = _cast_kernel if _parallel_allowed() else _cast_kernel_serial()
        kernel(
            starts,
            ends,
            self.heights_m,
            self.x_min_m,
            self.y_min_m,
            self.cell_size_m,
            self.pyramid,
            self.pyramid_offset,
            self.pyramid_width,
            self.h_min_m,
            self.h_max_m,
            self.obstacle_kind,
            self.obstacle_center_m,
            self.obstacle_size_m,
            self.obstacle_yaw_cs,
            self.obstacle_radius_m,
            self.obstacle_plane_start,
            self.planes,
            self.obstacle_z_range_m,
            self.bucket_origin_m,
            self.bucket_size_m,
            self.bucket_shape,
            self.bucket_start,
            self.bucket_items,
            self.bucket_top_m,
            self.obstacle_footprint_m**2,
            self.chunk_min_m,
            self.chunk_max_m,
            obstacle,
            fraction,
            point,
        )
        hit = fraction < 1.0
        return RayHits(hit=hit, obstacle=obstacle, fraction=fraction, point_m=point)


_parallel_pid: int | None = None
"""The process that runs the parallel kernel (GNU OpenMP threads cannot cross a ``fork``)."""


def _parallel_allowed() -> bool:
    """Whether this process may run the parallel kernel: not in a child forked from a process
    that already did (numba's OpenMP layer would terminate it; e.g. a ``fork``-started vector
    env after a scan in the parent). Such children cast on one thread."""
    global _parallel_pid
    if _parallel_pid is None:
        _parallel_pid = os.getpid()
    return _parallel_pid == os.getpid()


@functools.cache
def _cast_kernel_serial() -> numba.core.registry.CPUDispatcher:
    """:func:`_cast_kernel` compiled for one thread (``prange`` runs as ``range``), for forked
    children; compiled on first use in each such process (a few seconds), not cached on disk,
    where it would share the parallel kernel's cache entries."""
    return numba.njit(**{**_JIT, "cache": False})(_cast_kernel.py_func)


# ---------------------------------------------------------------------------------- kernels

_JIT = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}


@numba.njit(**_JIT)
def _slab(s: float, d: float, lo: float, hi: float, t0: float, t1: float) -> tuple[float, float]:
    """Clip the parameter interval [t0, t1] of ``s + t d`` to ``lo <= . <= hi``."""
    if d == 0.0:
        if s < lo or s > hi:
            return 1.0, 0.0
        return t0, t1
    ta = (lo - s) / d
    tb = (hi - s) / d
    if ta > tb:
        ta, tb = tb, ta
    return max(t0, ta), min(t1, tb)


@numba.njit(**_JIT)
def _cell_hit(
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


@numba.njit(**_JIT)
def _chunk_skipped(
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
    te, tx = _slab(us, du, cx * _CHUNK, (cx + 1) * _CHUNK, 0.0, 1.0)
    te, tx = _slab(vs, dv, cz * _CHUNK, (cz + 1) * _CHUNK, te, tx)
    enter_y = vs + te * dv
    exit_z = sz + tx * dz
    return (enter_y > c_max and exit_z > c_max) or (enter_y < c_min and exit_z < c_min)


@numba.njit(**_JIT)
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
    """:func:`_chunk_skipped` for the chunk of cell (column ``u``, row ``v``); chunks outside
    the accelerator are skipped."""
    cx = u // _CHUNK
    cz = v // _CHUNK
    if u < 0 or v < 0 or cx >= chunk_min.shape[1] or cz >= chunk_min.shape[0]:
        return True
    return _chunk_skipped(cx, cz, us, vs, sz, du, dv, dz, chunk_min[cz, cx], chunk_max[cz, cx])


@numba.njit(**_JIT)
def _terrain_hit(
    sx: float,
    sy: float,
    sz: float,
    dx: float,
    dy: float,
    dz: float,
    h: np.ndarray,
    x0: float,
    y0: float,
    cell: float,
    pyr: np.ndarray,
    pyr_off: np.ndarray,
    pyr_w: np.ndarray,
    h_min: float,
    h_max: float,
    chunk_min: np.ndarray,
    chunk_max: np.ndarray,
) -> float:
    """Hit fraction of segment ``s + t d`` (t in (0, 1)) on the height field, ``inf`` if none.

    With ``chunk_min`` / ``chunk_max`` non-empty, cells of the ``_CHUNK`` x ``_CHUNK`` chunks
    that Bullet's chunk test skips are skipped too (see :func:`_chunk_skipped`)."""
    ny, nx = h.shape
    top = len(pyr_off) - 1
    inv = 1.0 / cell
    us = (sx - x0) * inv
    vs = (sy - y0) * inv
    du = dx * inv
    dv = dy * inv
    t0, t1 = _slab(us, du, 0.0, nx - 1.0, 0.0, 1.0)
    t0, t1 = _slab(vs, dv, 0.0, ny - 1.0, t0, t1)
    t0, t1 = _slab(sz, dz, h_min - 1e-6, h_max + 1e-6, t0, t1)
    if not t0 <= t1:
        return np.inf
    m = max(abs(du), abs(dv))
    nudge = _NUDGE_CELLS / m if m > 0.0 else 0.0
    inv_du = 1.0 / du if du != 0.0 else 0.0
    inv_dv = 1.0 / dv if dv != 0.0 else 0.0
    use_chunks = chunk_min.size > 0 and du * du + dv * dv >= _CHUNK * _CHUNK
    rising = dz > 0.0
    t = t0
    # Start at the level whose blocks are about as long as the segment's path over the map.
    level = min(top, max(0, int(math.log2(m * (t1 - t0) + 1.0))))
    ci_old = -1
    cj_old = -1
    for _ in range(_MAX_STEPS):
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
                    if pu // _CHUNK != ci // _CHUNK or pv // _CHUNK != cj // _CHUNK:
                        process = not _chunk_skipped_at(
                            pu, pv, us, vs, sz, du, dv, dz, chunk_min, chunk_max
                        )
            if process:
                th = _cell_hit(h, cj, ci, us - ci, vs - cj, sz, du, dv, dz)
                if th < np.inf:
                    return th
            break
        if t_exit >= t1:
            return np.inf
        t = t_exit
    return np.inf


@numba.njit(**_JIT)
def _entry(t_in: float, t_out: float, t_max: float) -> float:
    """Entry fraction of an interval ``[t_in, t_out]`` hit from outside, ``inf`` if the
    segment misses it, starts inside it, or enters it after ``t_max``."""
    if t_in > t_out or t_in < 0.0 or t_in > t_max:
        return np.inf
    return t_in


@numba.njit(**_JIT)
def _obstacle_hit(
    k: int,
    sx: float,
    sy: float,
    sz: float,
    dx: float,
    dy: float,
    dz: float,
    t_max: float,
    kind: np.ndarray,
    center: np.ndarray,
    size: np.ndarray,
    yaw_cs: np.ndarray,
    radius: np.ndarray,
    plane_start: np.ndarray,
    planes: np.ndarray,
) -> float:
    """Entry fraction of segment ``s + t d`` into obstacle ``k`` (0 <= t <= t_max), or
    ``inf``."""
    ox = sx - center[k, 0]
    oy = sy - center[k, 1]
    oz = sz - center[k, 2]
    code = kind[k]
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
        t_in, t_out = _slab(oz, dz, -half, half, t_in, t_out)
        return _entry(t_in, t_out, t_max)
    # Bounding sphere (the exact shape for spheres): reject misses early.
    aa = dx * dx + dy * dy + dz * dz
    bb = dx * ox + dy * oy + dz * oz
    r = radius[k]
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
    c = yaw_cs[k, 0]
    s = yaw_cs[k, 1]
    lx = c * ox + s * oy
    ly = -s * ox + c * oy
    ldx = c * dx + s * dy
    ldy = -s * dx + c * dy
    if code == KIND_BOX:
        t_in, t_out = _slab(lx, ldx, -size[k, 0], size[k, 0], -np.inf, np.inf)
        t_in, t_out = _slab(ly, ldy, -size[k, 1], size[k, 1], t_in, t_out)
        t_in, t_out = _slab(oz, dz, -size[k, 2], size[k, 2], t_in, t_out)
        return _entry(t_in, t_out, t_max)
    t_in, t_out = -np.inf, np.inf
    for p in range(plane_start[k], plane_start[k + 1]):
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


@numba.njit(**_JIT)
def _obstacles_hit(
    sx: float,
    sy: float,
    sz: float,
    dx: float,
    dy: float,
    dz: float,
    t_max: float,
    kind: np.ndarray,
    center: np.ndarray,
    size: np.ndarray,
    yaw_cs: np.ndarray,
    radius: np.ndarray,
    plane_start: np.ndarray,
    planes: np.ndarray,
    z_range: np.ndarray,
    b_origin: np.ndarray,
    b_size: float,
    b_shape: np.ndarray,
    b_start: np.ndarray,
    b_items: np.ndarray,
    b_top: np.ndarray,
    foot2: np.ndarray,
) -> tuple[float, int]:
    """First obstacle entry of segment ``s + t d`` up to ``t_max``: (fraction, index) or
    (``inf``, -1). Walks the buckets along the segment in order."""
    nbx = b_shape[0]
    nby = b_shape[1]
    inv = 1.0 / b_size
    us = (sx - b_origin[0]) * inv
    vs = (sy - b_origin[1]) * inv
    du = dx * inv
    dv = dy * inv
    t0, t1 = _slab(us, du, 0.0, float(nbx), 0.0, t_max)
    t0, t1 = _slab(vs, dv, 0.0, float(nby), t0, t1)
    t0, t1 = _slab(sz, dz, z_range[0] - 1e-6, z_range[1] + 1e-6, t0, t1)
    best = np.inf
    best_k = -1
    if not t0 <= t1:
        return best, best_k
    # Amanatides-Woo walk over the buckets, from the bucket holding the point just past t0.
    m = max(abs(du), abs(dv))
    tp = min(t0 + _NUDGE_CELLS / m, t1) if m > 0.0 else t0
    bi = min(max(math.floor(us + tp * du), 0), nbx - 1)
    bj = min(max(math.floor(vs + tp * dv), 0), nby - 1)
    step_i = 1 if du > 0.0 else (-1 if du < 0.0 else 0)
    step_j = 1 if dv > 0.0 else (-1 if dv < 0.0 else 0)
    inv_du = 1.0 / du if du != 0.0 else 0.0
    inv_dv = 1.0 / dv if dv != 0.0 else 0.0
    dxy2 = dx * dx + dy * dy
    seen0 = seen1 = seen2 = seen3 = -1
    t = t0
    for _ in range(_MAX_STEPS):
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
            tk = _obstacle_hit(
                k, sx, sy, sz, dx, dy, dz, t_max, kind, center, size, yaw_cs, radius,
                plane_start, planes,
            )  # fmt: skip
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


@numba.njit(**_JIT)
def _ray_range(c: int, chunks: int, blocks: int, n: int) -> np.ndarray:
    """Indices of the rays of chunk ``c``: blocks ``c, c + chunks, ...`` of ``_BLOCK`` rays."""
    count = 0
    for b in range(c, blocks, chunks):
        count += min(_BLOCK, n - b * _BLOCK)
    out = np.empty(count, dtype=np.int64)
    k = 0
    for b in range(c, blocks, chunks):
        for r in range(b * _BLOCK, min((b + 1) * _BLOCK, n)):
            out[k] = r
            k += 1
    return out


@numba.njit(parallel=True, **_JIT)
def _cast_kernel(
    starts: np.ndarray,
    ends: np.ndarray,
    h: np.ndarray,
    x0: float,
    y0: float,
    cell: float,
    pyr: np.ndarray,
    pyr_off: np.ndarray,
    pyr_w: np.ndarray,
    h_min: float,
    h_max: float,
    kind: np.ndarray,
    center: np.ndarray,
    size: np.ndarray,
    yaw_cs: np.ndarray,
    radius: np.ndarray,
    plane_start: np.ndarray,
    planes: np.ndarray,
    z_range: np.ndarray,
    b_origin: np.ndarray,
    b_size: float,
    b_shape: np.ndarray,
    b_start: np.ndarray,
    b_items: np.ndarray,
    b_top: np.ndarray,
    foot2: np.ndarray,
    chunk_min: np.ndarray,
    chunk_max: np.ndarray,
    out_obstacle: np.ndarray,
    out_fraction: np.ndarray,
    out_point: np.ndarray,
) -> None:
    """Fill ``out_*`` (N,) / (N, 3) for the segments ``starts -> ends`` (N, 3) [m]."""
    n = starts.shape[0]
    n_obstacles = len(kind)
    blocks = (n + _BLOCK - 1) // _BLOCK
    chunks = min(_CHUNKS, blocks)
    for c in numba.prange(chunks):
        for r in _ray_range(c, chunks, blocks, n):
            sx, sy, sz = starts[r, 0], starts[r, 1], starts[r, 2]
            dx, dy, dz = ends[r, 0] - sx, ends[r, 1] - sy, ends[r, 2] - sz
            out_obstacle[r] = -1
            out_fraction[r] = 1.0
            out_point[r, 0] = 0.0
            out_point[r, 1] = 0.0
            out_point[r, 2] = 0.0
            ok = math.isfinite(sx) and math.isfinite(sy) and math.isfinite(sz)
            ok = ok and math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dz)
            if not ok or (dx == 0.0 and dy == 0.0 and dz == 0.0):
                continue
            t = _terrain_hit(sx, sy, sz, dx, dy, dz, h, x0, y0, cell, pyr, pyr_off, pyr_w,
                             h_min, h_max, chunk_min, chunk_max)  # fmt: skip
            k = -1
            if n_obstacles:
                to, ko = _obstacles_hit(
                    sx, sy, sz, dx, dy, dz, min(t, 1.0), kind, center, size, yaw_cs, radius,
                    plane_start, planes, z_range, b_origin, b_size, b_shape, b_start, b_items,
                    b_top, foot2,
                )  # fmt: skip
                if to <= t:
                    t, k = to, ko
            if t < 1.0:
                out_obstacle[r] = k
                out_fraction[r] = t
                out_point[r, 0] = sx + t * dx
                out_point[r, 1] = sy + t * dy
                out_point[r, 2] = sz + t * dz
