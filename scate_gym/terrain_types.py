"""The terrain data types: a generated map (:class:`Terrain`), its obstacles and poses.

The world frame is x east, y north, z up, metres. The height field is sampled at grid vertices
(``heights_m[i, j]`` at ``x = x_min_m + j * cell_size_m``, ``y = y_min_m + i * cell_size_m``);
every vertex carries a ground class (GROUND, TRAIL, ROUGH, BUMP, POTHOLE, SLOPE) and every
non-traversable primitive (tree, bush, pillar, rock) is an :class:`Obstacle` with its own class.
:func:`scate_gym.terrain.generate` builds a :class:`Terrain` from a scene spec and a seed.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from scate_gym.semantics import OBSTACLE_CLASSES

__all__ = ["Obstacle", "ObstacleKind", "Pose2D", "Terrain", "bilinear", "flat", "grid_coord"]

_ARRAY = np.ndarray
ObstacleKind = Literal["cylinder", "sphere", "box", "ellipsoid"]
"""The collision primitives an :class:`Obstacle` can be."""


@dataclass(frozen=True)
class Obstacle:
    """A non-traversable collision primitive in the world frame.

    ``size_m``: cylinder (radius, radius, height); sphere (r, r, r); box half extents
    (hx, hy, hz); ellipsoid semi-axes (a, b, c). ``position_m`` is the primitive's centre.
    """

    kind: ObstacleKind
    semantic_class: int
    position_m: tuple[float, float, float]
    size_m: tuple[float, float, float]
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("cylinder", "sphere", "box", "ellipsoid"):
            raise ValueError(f"kind {self.kind!r}: use cylinder, sphere, box or ellipsoid")
        if self.semantic_class not in OBSTACLE_CLASSES:
            raise ValueError(f"semantic_class {self.semantic_class}: obstacles use 6..9")
        if len(self.size_m) != 3 or not min(self.size_m) > 0.0:
            raise ValueError(f"size_m {self.size_m}: need three sizes > 0 [m]")

    @property
    def footprint_radius_m(self) -> float:
        """Radius of a vertical cylinder about the centre that contains the primitive [m]."""
        if self.kind == "box":
            return math.hypot(self.size_m[0], self.size_m[1])
        return max(self.size_m[0], self.size_m[1])


@dataclass(frozen=True)
class Pose2D:
    """Planar pose in the world frame: position [m], heading about z [rad]."""

    x_m: float
    y_m: float
    yaw_rad: float = 0.0


def grid_coord(v: _ARRAY, v0: float, cell: float, n: int) -> _ARRAY:
    """Fractional vertex index of world coordinate ``v``, clamped to [0, n-1], snapped to
    integers within 1e-6 cells so that vertices evaluate exactly."""
    f = np.clip((np.asarray(v, dtype=np.float64) - v0) / cell, 0.0, n - 1.0)
    snapped = np.rint(f)
    return np.where(np.abs(f - snapped) < 1e-6, snapped, f)


def bilinear(h: _ARRAY, x0: float, y0: float, cell: float, x: _ARRAY, y: _ARRAY) -> _ARRAY:
    """Bilinear interpolation of vertex values ``h`` (ny, nx) on the grid with vertex [0, 0]
    at world (``x0``, ``y0``) [m] and spacing ``cell`` [m], at world ``x``, ``y`` [m] (any
    broadcastable shapes), clamped to the grid; exact on vertices."""
    ny, nx = h.shape
    fx = grid_coord(x, x0, cell, nx)
    fy = grid_coord(y, y0, cell, ny)
    j = np.minimum(fx.astype(np.intp), nx - 2)
    i = np.minimum(fy.astype(np.intp), ny - 2)
    tx, ty = fx - j, fy - i
    bottom = h[i, j] * (1.0 - tx) + h[i, j + 1] * tx
    top = h[i + 1, j] * (1.0 - tx) + h[i + 1, j + 1] * tx
    return bottom * (1.0 - ty) + top * ty


@dataclass(frozen=True, eq=False)
class Terrain:
    """A generated map: vertex heights and classes, obstacles, start and goal.

    Attributes:
        heights_m: (ny, nx) float64 ground height at the grid vertices (see module doc) [m].
        classes: (ny, nx) int8 ground :class:`~scate_gym.semantics.SemanticClass` (0..5).
        cell_size_m: vertex spacing [m].
        x_min_m, y_min_m: world coordinates of vertex [0, 0] [m].
        obstacles: non-traversable primitives (classes 6..9); a tree is a trunk then a crown.
        start: start pose; goal: goal position (yaw ignored); goal_radius_m [m].
        friction: ground friction coefficient.
    """

    name: str
    seed: int
    heights_m: _ARRAY
    classes: _ARRAY
    cell_size_m: float
    x_min_m: float
    y_min_m: float
    obstacles: tuple[Obstacle, ...]
    start: Pose2D
    goal: Pose2D
    goal_radius_m: float
    friction: float = 1.0

    def __post_init__(self) -> None:
        h, c = self.heights_m, self.classes
        if h.ndim != 2 or min(h.shape) < 2 or h.dtype != np.float64:
            raise ValueError(
                f"heights_m must be a (ny, nx) float64 array, ny, nx >= 2; got {h.shape}"
            )
        if c.shape != h.shape or c.dtype != np.int8:
            raise ValueError(f"classes must be int8 of shape {h.shape}; got {c.dtype} {c.shape}")
        if not self.cell_size_m > 0.0:
            raise ValueError(f"cell_size_m = {self.cell_size_m}: must be > 0")

    @functools.cached_property
    def min_height_m(self) -> float:
        """Lowest ground height of the map [m] (computed once)."""
        return float(self.heights_m.min())

    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the vertex grid [m]."""
        ny, nx = self.heights_m.shape
        return (
            self.x_min_m,
            self.x_min_m + (nx - 1) * self.cell_size_m,
            self.y_min_m,
            self.y_min_m + (ny - 1) * self.cell_size_m,
        )

    def height_at(self, x: _ARRAY | float, y: _ARRAY | float) -> _ARRAY:
        """Bilinear ground height [m] at world (x, y) [m] (any broadcastable shapes).

        Points outside the map are clamped to its edge. Exact on grid vertices.
        """
        return bilinear(self.heights_m, self.x_min_m, self.y_min_m, self.cell_size_m, x, y)

    def class_at(self, x: _ARRAY | float, y: _ARRAY | float) -> _ARRAY:
        """Ground class (int8) of the vertex nearest to world (x, y) [m], clamped to the map."""
        ny, nx = self.heights_m.shape
        j = np.rint(grid_coord(x, self.x_min_m, self.cell_size_m, nx)).astype(np.intp)
        i = np.rint(grid_coord(y, self.y_min_m, self.cell_size_m, ny)).astype(np.intp)
        return self.classes[i, j]

    def in_bounds(self, x: _ARRAY | float, y: _ARRAY | float, margin_m: float = 0.0) -> _ARRAY:
        """Boolean array: (x, y) [m] lies inside the map shrunk by ``margin_m`` [m]."""
        x0, x1, y0, y1 = self.extent()
        x, y = np.asarray(x), np.asarray(y)
        return (
            (x >= x0 + margin_m)
            & (x <= x1 - margin_m)
            & (y >= y0 + margin_m)
            & (y <= y1 - margin_m)
        )

    @classmethod
    def flat(
        cls,
        size_m: tuple[float, float] = (20.0, 10.0),
        cell_size_m: float = 0.1,
        *,
        obstacles: Sequence[Obstacle] = (),
        start: Pose2D | None = None,
        goal: Pose2D | None = None,
        goal_radius_m: float = 1.0,
        friction: float = 1.0,
        name: str = "flat",
    ) -> Terrain:
        """A flat GROUND plane at z = 0 of ``size_m`` (x, y) [m], centred on the origin.

        Start defaults to (-0.3 * size_x, 0) facing +x, the goal to (+0.3 * size_x, 0).
        """
        nx = round(size_m[0] / cell_size_m) + 1
        ny = round(size_m[1] / cell_size_m) + 1
        heights = np.zeros((ny, nx))
        classes = np.zeros((ny, nx), np.int8)
        heights.setflags(write=False)
        classes.setflags(write=False)
        return cls(
            name=name,
            seed=0,
            heights_m=heights,
            classes=classes,
            cell_size_m=cell_size_m,
            x_min_m=-(nx - 1) * cell_size_m / 2.0,
            y_min_m=-(ny - 1) * cell_size_m / 2.0,
            obstacles=tuple(obstacles),
            start=start or Pose2D(-0.3 * size_m[0], 0.0, 0.0),
            goal=goal or Pose2D(0.3 * size_m[0], 0.0, 0.0),
            goal_radius_m=goal_radius_m,
            friction=friction,
        )


flat = Terrain.flat
