"""A local point map fused from the latest LiDAR scans: the input the learned map was trained on.

The traversability model learns from maps fused over many scans (``scate-collect`` fuses an
os128 at 2 Hz into 0.1 m voxels); one scan of the benchmark's sparser hdl32 has the density of
none of them: its far rings lie metres apart, and a network that reads the geometry of each
point's neighbours sees another terrain there (on ``scenario_1`` the shipped 6x6 map blocked
48 % of the mound points of one hdl32 scan after 3 s of driving, 21 % of the fused map of 8;
``benchmarks/results/perf/fusion.json``, ``docs/navigation.md``). A navigator with a
predictor therefore feeds it a local map: the points of the last :attr:`FusionConfig.scans`
scans, world frame (the env's pose, as the collection uses), each scan thinned to
:attr:`FusionConfig.voxel_m` voxels on arrival, and the whole cropped to
:attr:`FusionConfig.radius_m` around the vehicle. ``scans = 1`` is a single scan (no fusion).

Shapes and units: points ``(N, 3)`` float32, world frame [m].
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from scate_gym.collect.mapping import voxel_downsample
from scate_gym.config import Bound, at_least, check_bounds, positive

__all__ = ["FusionConfig", "ScanFusion", "thin"]


@dataclass(frozen=True)
class FusionConfig:
    """How many scans the navigator's local map holds, how far, how fine."""

    scans: int = 8
    """Scans fused (the newest included); 1: the latest scan as it came, unthinned and
    uncropped (the navigator without fusion)."""
    radius_m: float = 24.0
    """Points farther than this from the vehicle (horizontal distance) are left out [m]."""
    voxel_m: float = 0.1
    """Each scan is thinned to one point (the mean) per voxel of this side on arrival [m]:
    the collection's map voxel, and the predictor's (``Predictor.voxel_m``), so the thinning
    changes nothing the predictor would not."""

    BOUNDS: ClassVar[dict[str, Bound]] = {
        "scans": at_least(1),
        "radius_m": positive(),
        "voxel_m": positive(),
    }
    """Accepted values of each numeric field (:func:`scate_gym.config.check_bounds`)."""

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)


def thin(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """The mean point ``(M, 3)`` float32 of each occupied ``voxel_m`` voxel of ``points
    (N, 3)`` [m] (the voxels of the collection's fused map)."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) == 0:
        return np.zeros((0, 3), np.float32)
    return voxel_downsample(pts, voxel_m)[0]


class ScanFusion:
    """The last :attr:`FusionConfig.scans` scans, thinned, as one local cloud."""

    def __init__(self, config: FusionConfig | None = None) -> None:
        self.config = config or FusionConfig()
        self._scans: deque[np.ndarray] = deque(maxlen=self.config.scans)

    def __len__(self) -> int:
        """Scans held."""
        return len(self._scans)

    def reset(self) -> None:
        """Forget every scan (a new episode)."""
        self._scans.clear()

    def add(
        self, points_world: np.ndarray, vehicle_xy: np.ndarray | tuple[float, float]
    ) -> np.ndarray:
        """Add one scan ``(N, 3)`` [m] (finite rows only; the oldest scan drops out when
        full) and return the fused cloud ``(M, 3)`` float32 within ``radius_m`` of
        ``vehicle_xy`` (world x, y [m]); with ``scans = 1`` the scan's finite rows as they
        came.

        Raises:
            ValueError: ``points_world`` is not ``(N, 3)``.
        """
        pts = np.asarray(points_world, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points_world must have shape (N, 3), got {pts.shape}")
        pts = pts[np.isfinite(pts).all(axis=1)]
        cfg = self.config
        if cfg.scans == 1:
            return np.ascontiguousarray(pts)
        self._scans.append(thin(pts, cfg.voxel_m))
        cloud = np.concatenate(list(self._scans))
        xy = np.asarray(vehicle_xy, dtype=np.float64).reshape(2)
        near = np.hypot(cloud[:, 0] - xy[0], cloud[:, 1] - xy[1]) <= cfg.radius_m
        return np.ascontiguousarray(cloud[near])
