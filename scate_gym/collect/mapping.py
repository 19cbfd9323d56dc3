"""Fusing LiDAR scans into one world-frame voxel map.

Points are binned into cubic voxels of ``voxel_m``; a voxel keeps the sum and count of its
points (its centroid is the fused point) and the semantic class of the first point that fell in
it. Maps from several runs merge exactly (sums and counts add; the earlier run's class wins), so
the fused cloud does not depend on how collection was split into runs.

Optional SLAM-like drift: :class:`PoseDrift` is a random walk of a rigid planar transform whose
standard deviation grows with the square root of the distance driven; everything observed at a
time step (scan points and wheel contact points) goes through the same transform, as a SLAM
estimate would shift them together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PoseDrift", "VoxelMap", "merge_voxel_maps", "voxel_downsample", "voxel_keys"]

_BITS = 21
_OFFSET = 1 << (_BITS - 1)


def voxel_keys(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """Packed int64 voxel index of each point (N, 3) [m]; valid within +-2^20 voxels."""
    idx = np.floor(points / voxel_m).astype(np.int64) + _OFFSET
    return (idx[:, 0] << (2 * _BITS)) | (idx[:, 1] << _BITS) | idx[:, 2]


def voxel_downsample(points: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean point per occupied voxel of side ``voxel_m`` [m] (the voxels of
    :func:`voxel_keys`, those of the fused training map).

    Returns:
        (M, 3) float32 voxel centroids [m] and (N,) int64 index of each input point's voxel.
    """
    keys = voxel_keys(points, voxel_m)
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3), dtype=np.float64)
    np.add.at(sums, inverse, points)
    return (sums / counts[:, None]).astype(np.float32), inverse


@dataclass
class VoxelMap:
    """A fused cloud: sorted unique ``keys`` (V,), ``sums`` (V, 3) [m], ``counts`` (V,),
    ``classes`` (V,) int8."""

    keys: np.ndarray
    sums: np.ndarray
    counts: np.ndarray
    classes: np.ndarray

    @classmethod
    def empty(cls) -> VoxelMap:
        return cls(
            np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int8)
        )

    @classmethod
    def from_points(cls, points: np.ndarray, classes: np.ndarray, voxel_m: float) -> VoxelMap:
        """Voxelise points (N, 3) [m] with classes (N,); first point's class per voxel."""
        keys = voxel_keys(points, voxel_m)
        uniq, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        sums = np.zeros((len(uniq), 3))
        np.add.at(sums, inverse, points.astype(np.float64))
        counts = np.bincount(inverse, minlength=len(uniq)).astype(np.int64)
        return cls(uniq, sums, counts, classes[first].astype(np.int8))

    @property
    def points(self) -> np.ndarray:
        """(V, 3) float64 voxel centroids [m]."""
        return self.sums / self.counts[:, None]

    def __len__(self) -> int:
        return len(self.keys)


def merge_voxel_maps(maps: list[VoxelMap]) -> VoxelMap:
    """Exact merge: sums and counts add, the class of the earliest map holding a voxel wins."""
    maps = [m for m in maps if len(m)]
    if not maps:
        return VoxelMap.empty()
    keys = np.concatenate([m.keys for m in maps])
    order = np.argsort(keys, kind="stable")  # stable: earlier maps first within a key
    keys = keys[order]
    sums = np.concatenate([m.sums for m in maps])[order]
    counts = np.concatenate([m.counts for m in maps])[order]
    classes = np.concatenate([m.classes for m in maps])[order]
    uniq, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    out_sums = np.zeros((len(uniq), 3))
    np.add.at(out_sums, inverse, sums)
    out_counts = np.bincount(inverse, weights=counts, minlength=len(uniq)).astype(np.int64)
    return VoxelMap(uniq, out_sums, out_counts, classes[first])


class PoseDrift:
    """Planar SLAM-like drift: ``p_map = R(yaw_d) (p - c) + c + t_d`` at each time step, with
    ``c`` the vehicle position and (t_d, yaw_d) a random walk.

    Args:
        drift_m_per_sqrt_m: std of the translation error after 1 m driven [m]; 0 disables.
        drift_deg_per_sqrt_m: std of the heading error after 1 m driven [deg].
        rng: random source.
    """

    def __init__(
        self, drift_m_per_sqrt_m: float, drift_deg_per_sqrt_m: float, rng: np.random.Generator
    ) -> None:
        if drift_m_per_sqrt_m < 0 or drift_deg_per_sqrt_m < 0:
            raise ValueError("drift magnitudes must be >= 0")
        self.sigma_m = drift_m_per_sqrt_m
        self.sigma_rad = math.radians(drift_deg_per_sqrt_m)
        self.rng = rng
        self.t = np.zeros(2)
        self.yaw = 0.0

    @property
    def enabled(self) -> bool:
        return self.sigma_m > 0 or self.sigma_rad > 0

    def advance(self, distance_m: float) -> None:
        """Grow the error after driving ``distance_m`` [m]."""
        if not self.enabled:
            return
        s = math.sqrt(max(distance_m, 0.0))
        self.t += self.rng.normal(0.0, self.sigma_m * s, 2)
        self.yaw += float(self.rng.normal(0.0, self.sigma_rad * s))

    def apply(self, points: np.ndarray, centre_xy: np.ndarray) -> np.ndarray:
        """Points (N, 3) [m] as the drifted estimate sees them."""
        if not self.enabled:
            return points
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        out = points.astype(np.float64).copy()
        dx, dy = out[:, 0] - centre_xy[0], out[:, 1] - centre_xy[1]
        out[:, 0] = c * dx - s * dy + centre_xy[0] + self.t[0]
        out[:, 1] = s * dx + c * dy + centre_xy[1] + self.t[1]
        return out
