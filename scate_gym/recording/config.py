"""What an :class:`~scate_gym.recording.EpisodeRecorder` writes, and the lazy rerun-sdk import."""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType

__all__ = ["INSTALL_HINT", "RecorderConfig", "require_rerun"]

INSTALL_HINT = 'pip install "scate-gym[viz]"'
"""The line that installs rerun-sdk, the ``viz`` extra."""


@dataclass(frozen=True)
class RecorderConfig:
    """What an :class:`~scate_gym.recording.EpisodeRecorder` writes, and how much of it."""

    terrain_cell_m: float = 0.5
    """Vertex spacing of the static terrain meshes [m] (rounded to a multiple of the terrain's
    cell size; at least one cell)."""
    lidar_every_k: int = 1
    """Log the LiDAR points of every k-th step (the latest scan stays on screen in between)."""
    lidar_max_points: int | None = 20_000
    """At most this many LiDAR points per logged scan (every k-th valid return); ``None``: all."""
    lidar_point_radius_m: float = 0.04
    """Drawn radius of a LiDAR point [m]."""
    max_rollouts: int = 64
    """At most this many MPPI rollouts per step."""
    application_id: str = "scate_gym"
    """Rerun application id (the viewer groups recordings and keeps blueprints by it)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.terrain_cell_m) and self.terrain_cell_m > 0):
            raise ValueError(f"terrain_cell_m must be > 0 [m], got {self.terrain_cell_m!r}")
        if self.lidar_every_k < 1:
            raise ValueError(f"lidar_every_k must be >= 1, got {self.lidar_every_k}")
        if self.lidar_max_points is not None and self.lidar_max_points < 1:
            raise ValueError(f"lidar_max_points must be >= 1 or None, got {self.lidar_max_points}")
        if not self.lidar_point_radius_m > 0:
            raise ValueError(
                f"lidar_point_radius_m must be > 0 [m], got {self.lidar_point_radius_m}"
            )
        if self.max_rollouts < 0:
            raise ValueError(f"max_rollouts must be >= 0, got {self.max_rollouts}")


def require_rerun() -> tuple[ModuleType, ModuleType]:
    """Import ``rerun`` and ``rerun.blueprint``.

    Raises:
        gymnasium.error.DependencyNotInstalled: rerun-sdk is missing; the message has the line
            to install it.
    """
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError as exc:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            f"recording needs rerun-sdk, which is not installed; run `{INSTALL_HINT}`"
        ) from exc
    return rr, rrb
