"""Shared fixtures: tiny hand-made terrains so the physics tests run in seconds."""

from __future__ import annotations

import os

import numpy as np
import pytest

from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Obstacle, Pose2D, Terrain

CELL_M = 0.1


def pytest_configure(config: pytest.Config) -> None:
    """Under pytest-xdist (``pytest -n auto``, the README's test command), each worker's torch
    gets its share of the cores, so that workers running torch side by side do not
    oversubscribe them."""
    workers = os.environ.get("PYTEST_XDIST_WORKER_COUNT")
    if workers:
        import torch

        torch.set_num_threads(max(1, (os.cpu_count() or 1) // int(workers)))


def make_terrain(
    heights: np.ndarray | None = None,
    *,
    size_m: tuple[float, float] = (40.0, 12.0),
    obstacles: tuple[Obstacle, ...] = (),
    start: Pose2D | None = None,
    goal: Pose2D | None = None,
    friction: float = 1.0,
    name: str = "test",
) -> Terrain:
    """A terrain from a height array ``(ny, nx)`` (or flat of ``size_m``) at 0.1 m cells."""
    if heights is None:
        nx, ny = round(size_m[0] / CELL_M) + 1, round(size_m[1] / CELL_M) + 1
        heights = np.zeros((ny, nx))
    ny, nx = heights.shape
    return Terrain(
        name=name,
        seed=0,
        heights_m=np.asarray(heights, dtype=np.float64),
        classes=np.full((ny, nx), int(SemanticClass.GROUND), dtype=np.int8),
        cell_size_m=CELL_M,
        x_min_m=-(nx - 1) * CELL_M / 2,
        y_min_m=-(ny - 1) * CELL_M / 2,
        obstacles=obstacles,
        start=start or Pose2D(-15.0, 0.0, 0.0),
        goal=goal or Pose2D(15.0, 0.0, 0.0),
        goal_radius_m=2.0,
        friction=friction,
    )


def grid(size_m: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """World x, y of every vertex of a ``size_m`` terrain, each ``(ny, nx)`` [m]."""
    nx, ny = round(size_m[0] / CELL_M) + 1, round(size_m[1] / CELL_M) + 1
    x = (np.arange(nx) - (nx - 1) / 2) * CELL_M
    y = (np.arange(ny) - (ny - 1) / 2) * CELL_M
    return np.meshgrid(x, y)
