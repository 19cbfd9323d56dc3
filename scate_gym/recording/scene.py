"""The static scene of a recording: terrain meshes (by height and by semantic class), the goal
and start markers, and the obstacles, in the world frame [m]."""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np

from scate_gym.recording.colors import CLASS_COLORS, HEIGHT_RAMP, normalise, ramp
from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Terrain

__all__ = ["PATH_LIFT_M", "decimated_grid", "grid_triangles", "static_scene"]

PATH_LIFT_M = 0.15
"""Height above the terrain of drawn 2D paths and markers [m]."""

Entity = tuple[str, tuple[Any, ...]]
"""An entity path and the Rerun archetypes logged to it in one call."""


def grid_triangles(ny: int, nx: int) -> np.ndarray:
    """``(2 (ny-1) (nx-1), 3)`` uint32 triangles of a row-major ``(ny, nx)`` vertex grid,
    counter-clockwise seen from +z when rows run along +y and columns along +x."""
    i, j = np.meshgrid(np.arange(ny - 1), np.arange(nx - 1), indexing="ij")
    v00 = (i * nx + j).ravel()
    v01, v10 = v00 + 1, v00 + nx
    v11 = v10 + 1
    tris = np.concatenate(
        [np.stack([v00, v01, v11], axis=1), np.stack([v00, v11, v10], axis=1)], axis=0
    )
    return tris.astype(np.uint32)


def decimated_grid(terrain: Terrain, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the terrain vertices kept at a spacing of about ``cell_m`` [m]
    (the last row and column always kept, so the mesh covers the whole map)."""
    ny, nx = terrain.heights_m.shape
    k = max(1, round(cell_m / terrain.cell_size_m))

    def keep(n: int) -> np.ndarray:
        idx = np.arange(0, n, k)
        return idx if idx[-1] == n - 1 else np.append(idx, n - 1)

    return keep(ny), keep(nx)


def static_scene(rr: ModuleType, terrain: Terrain, terrain_cell_m: float) -> list[Entity]:
    """The static entities of ``world`` in logging order: view coordinates and annotation
    context, ``world/terrain/{height,semantic,goal}`` and ``world/obstacles/*``.

    Args:
        rr: the ``rerun`` module.
        terrain: the episode's terrain.
        terrain_cell_m: vertex spacing of the terrain meshes [m] (see :func:`decimated_grid`).
    """
    classes = [(int(c), c.name.lower(), CLASS_COLORS[c]) for c in SemanticClass]
    return [
        ("world", (rr.ViewCoordinates.RIGHT_HAND_Z_UP,)),
        ("world", (rr.AnnotationContext(classes),)),
        *_terrain_meshes(rr, terrain, terrain_cell_m),
        ("world/terrain/goal", _goal(rr, terrain)),
        *_obstacles(rr, terrain),
    ]


def _terrain_meshes(rr: ModuleType, terrain: Terrain, cell_m: float) -> list[Entity]:
    rows, cols = decimated_grid(terrain, cell_m)
    heights = terrain.heights_m[np.ix_(rows, cols)]
    x = terrain.x_min_m + cols * terrain.cell_size_m
    y = terrain.y_min_m + rows * terrain.cell_size_m
    xx, yy = np.meshgrid(x, y)
    vertices = np.stack([xx, yy, heights], axis=-1).reshape(-1, 3).astype(np.float32)
    triangles = grid_triangles(len(rows), len(cols))
    h = heights.ravel()
    by_height = rr.Mesh3D(
        vertex_positions=vertices,
        triangle_indices=triangles,
        vertex_colors=ramp(normalise(h, float(h.min()), float(h.max())), HEIGHT_RAMP),
    )
    by_class = rr.Mesh3D(
        vertex_positions=vertices,
        triangle_indices=triangles,
        class_ids=terrain.classes[np.ix_(rows, cols)].ravel().astype(np.uint16),
    )
    return [("world/terrain/height", (by_height,)), ("world/terrain/semantic", (by_class,))]


def _goal(rr: ModuleType, terrain: Terrain) -> tuple[Any, ...]:
    """The goal circle (goal radius) and the start arrow (2 m along the start heading)."""
    goal, start = terrain.goal, terrain.start
    theta = np.linspace(0.0, 2.0 * math.pi, 49)
    gx = goal.x_m + terrain.goal_radius_m * np.cos(theta)
    gy = goal.y_m + terrain.goal_radius_m * np.sin(theta)
    gz = terrain.height_at(gx, gy) + PATH_LIFT_M
    sz = float(terrain.height_at(start.x_m, start.y_m)) + PATH_LIFT_M
    heading = (math.cos(start.yaw_rad), math.sin(start.yaw_rad), 0.0)
    return (
        rr.LineStrips3D([np.stack([gx, gy, gz], axis=-1)], colors=[(255, 215, 0)], radii=[0.08]),
        rr.Arrows3D(
            origins=[(start.x_m, start.y_m, sz)],
            vectors=[tuple(2.0 * v for v in heading)],
            colors=[(255, 255, 255)],
            radii=[0.08],
            labels=["start"],
        ),
    )


def _obstacles(rr: ModuleType, terrain: Terrain) -> list[Entity]:
    """``world/obstacles/{boxes,cylinders,ellipsoids}``, those that the terrain has."""
    groups: dict[str, list[Any]] = {"boxes": [], "cylinders": [], "ellipsoids": []}
    for ob in terrain.obstacles:
        key = {"box": "boxes", "cylinder": "cylinders"}.get(ob.kind, "ellipsoids")
        groups[key].append(ob)

    def yaw_quats(obs: list[Any]) -> list[Any]:
        return [
            rr.Quaternion(xyzw=[0.0, 0.0, math.sin(o.yaw_rad / 2), math.cos(o.yaw_rad / 2)])
            for o in obs
        ]

    solid = rr.components.FillMode.Solid
    entities: list[Entity] = []
    for key, obs in groups.items():
        if not obs:
            continue
        common = {
            "centers": [o.position_m for o in obs],
            "quaternions": yaw_quats(obs),
            "class_ids": [o.semantic_class for o in obs],
            "fill_mode": solid,
        }
        if key == "boxes":
            archetype = rr.Boxes3D(half_sizes=[o.size_m for o in obs], **common)
        elif key == "cylinders":
            archetype = rr.Cylinders3D(
                radii=[o.size_m[0] for o in obs], lengths=[o.size_m[2] for o in obs], **common
            )
        else:
            archetype = rr.Ellipsoids3D(half_sizes=[o.size_m for o in obs], **common)
        entities.append((f"world/obstacles/{key}", (archetype,)))
    return entities
