"""The public entry point: :class:`HeightfieldScene` casts batches of segments in parallel.

Rays are cast in contiguous blocks of ``BLOCK`` and the blocks are dealt to threads in
``CHUNKS`` interleaved chunks (numba ``prange``, compiled on a machine's first use and cached
on disk). A process forked from one that already cast in parallel casts on one thread, as GNU
OpenMP does not survive a fork.

Numba's disk cache checks only the file that defines a cached function, and the parallel
kernel here inlines the kernels of its sibling modules; :data:`KERNEL_SOURCES_SHA256` names
their sources, so that editing a sibling kernel means editing this file too, which recompiles
the kernel (``tests/scate_gym/test_raycast.py`` fails with the new digest until then).
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from scate_gym.raycast.heightfield import terrain_hit
from scate_gym.raycast.jit import JIT
from scate_gym.raycast.obstacles import obstacles_hit
from scate_gym.raycast.scene import BUCKET_M, SceneArrays, build_scene_arrays
from scate_gym.terrain_types import Terrain

KERNEL_SOURCES_SHA256 = "a8520116ea5b077381aee375f06e10d4bf785e72aac1cf44b1b704870704f32a"
"""sha256 of the kernel modules compiled into :func:`_cast_kernel` (see
:func:`kernel_sources_sha256`)."""

KERNEL_SOURCES = ("heightfield.py", "jit.py", "obstacles.py", "scene.py")
"""The sibling modules whose code or constants numba compiles into :func:`_cast_kernel`."""

BLOCK = 64
"""Rays are cast in contiguous blocks of this many (cache-friendly) ..."""
CHUNKS = 64
"""... and the blocks are dealt to threads in this many interleaved chunks, so that every
thread gets rays from every part of a scan (downward rays cost more than upward ones)."""


def kernel_sources_sha256() -> str:
    """sha256 (hex) over the names and bytes of :data:`KERNEL_SOURCES`, in that order."""
    digest = hashlib.sha256()
    here = Path(__file__).parent
    for name in KERNEL_SOURCES:
        digest.update(name.encode() + b"\0" + (here / name).read_bytes())
    return digest.hexdigest()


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


@dataclass(frozen=True, eq=False)
class HeightfieldScene:
    """A terrain's height field and obstacles, laid out for the ray-casting kernels.

    Build it once per terrain with :meth:`from_terrain` and cast with :meth:`cast`.
    """

    arrays: SceneArrays
    """The kernels' record (read-only arrays, world frame [m])."""

    @classmethod
    def from_terrain(
        cls, terrain: Terrain, *, bullet_chunks: bool = False, bucket_size_m: float = BUCKET_M
    ) -> HeightfieldScene:
        """Precompute the kernels' arrays for ``terrain``.

        Args:
            terrain: the height field and obstacles (classes are not needed).
            bullet_chunks: reproduce the chunk test of Bullet's height-field ray cast, which
                lets some rising segments through the ground (see
                :func:`scate_gym.raycast.heightfield.chunk_skipped`); ``False`` casts against
                the exact surface everywhere.
            bucket_size_m: side of the obstacle buckets [m], > 0.
        """
        return cls(
            build_scene_arrays(terrain, bullet_chunks=bullet_chunks, bucket_size_m=bucket_size_m)
        )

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
        kernel(starts, ends, self.arrays, obstacle, fraction, point)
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
    return numba.njit(**{**JIT, "cache": False})(_cast_kernel.py_func)


@numba.njit(**JIT)
def _ray_range(c: int, chunks: int, blocks: int, n: int) -> np.ndarray:
    """Indices of the rays of chunk ``c``: blocks ``c, c + chunks, ...`` of ``BLOCK`` rays."""
    count = 0
    for b in range(c, blocks, chunks):
        count += min(BLOCK, n - b * BLOCK)
    out = np.empty(count, dtype=np.int64)
    k = 0
    for b in range(c, blocks, chunks):
        for r in range(b * BLOCK, min((b + 1) * BLOCK, n)):
            out[k] = r
            k += 1
    return out


@numba.njit(parallel=True, **JIT)
def _cast_kernel(
    starts: np.ndarray,
    ends: np.ndarray,
    scene: SceneArrays,
    out_obstacle: np.ndarray,
    out_fraction: np.ndarray,
    out_point: np.ndarray,
) -> None:
    """Fill ``out_*`` (N,) / (N, 3) for the segments ``starts -> ends`` (N, 3) [m]."""
    n = starts.shape[0]
    n_obstacles = len(scene.obstacle_kind)
    blocks = (n + BLOCK - 1) // BLOCK
    chunks = min(CHUNKS, blocks)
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
            t = terrain_hit(sx, sy, sz, dx, dy, dz, scene)
            k = -1
            if n_obstacles:
                to, ko = obstacles_hit(sx, sy, sz, dx, dy, dz, min(t, 1.0), scene)
                if to <= t:
                    t, k = to, ko
            if t < 1.0:
                out_obstacle[r] = k
                out_fraction[r] = t
                out_point[r, 0] = sx + t * dx
                out_point[r, 1] = sy + t * dy
                out_point[r, 2] = sz + t * dz
