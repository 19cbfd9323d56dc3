"""What the agent made of a step, as the recorder draws it: the agent debug dict (per-point
scores, cost map, MPPI rollouts, chosen plan, cost terms; keys in
:mod:`scate_gym.recording`), all in the world frame [m]."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from types import ModuleType
from typing import Any

import numpy as np

from scate_gym.recording.colors import COST_RAMP, SCORE_RAMP, normalise, ramp
from scate_gym.recording.scene import PATH_LIFT_M, grid_triangles
from scate_gym.recording.vehicle import LoggedScan
from scate_gym.terrain import Terrain

__all__ = [
    "AGENT_DEBUG_KEYS",
    "COSTMAP_KEYS",
    "COSTMAP_LIFT_M",
    "agent_debug",
    "check_debug_keys",
    "costmap_mesh",
    "lift",
    "plan_strip",
    "predicted_points",
    "rollout_strips",
]

AGENT_DEBUG_KEYS = ("point_scores", "costmap", "rollouts", "rollout_costs", "plan", "costs")
"""Keys an agent debug dict may carry (see :mod:`scate_gym.recording`)."""

COSTMAP_KEYS = ("values", "origin_m", "cell_size_m", "yaw_rad", "range")
"""Keys of ``agent_debug["costmap"]``; the first three are required."""
COSTMAP_LIFT_M = 0.05
"""Height of the drawn cost map above the terrain [m]."""


def agent_debug(agent: Any) -> Mapping[str, Any] | None:
    """The agent's debug dict: ``agent.debug()`` if the agent has that method, else ``None``."""
    fn: Callable[[], Any] | None = getattr(agent, "debug", None)
    return fn() if callable(fn) else None


def check_debug_keys(debug: Mapping[str, Any]) -> None:
    """Raises ``ValueError`` naming the keys of ``debug`` not in :data:`AGENT_DEBUG_KEYS`."""
    unknown = sorted(set(debug) - set(AGENT_DEBUG_KEYS))
    if unknown:
        raise ValueError(
            f"unknown agent_debug key(s) {unknown}; valid keys are {list(AGENT_DEBUG_KEYS)}"
        )


def predicted_points(rr: ModuleType, scan: LoggedScan, scores: Any, radius_m: float) -> Any:
    """``world/lidar/predicted``: the points of ``scan`` coloured by ``scores`` (one per row of
    ``obs["points"]`` or one per valid point; 1 green, 0 red)."""
    values = np.asarray(scores, dtype=np.float64).ravel()
    if len(values) == scan.num_rows:
        picked = values[scan.rows]
    elif len(values) == scan.num_valid:
        picked = values[:: scan.stride]
    else:
        raise ValueError(
            f"agent_debug['point_scores'] has {len(values)} values; expected one per row of "
            f"obs['points'] ({scan.num_rows}) or per valid point ({scan.num_valid})"
        )
    return rr.Points3D(scan.xyz, colors=ramp(picked, SCORE_RAMP), radii=[radius_m])


def lift(terrain: Terrain, xy: np.ndarray, key: str) -> np.ndarray:
    """``(..., 2 | 3)`` positions -> ``(..., 3)`` float32, 2D ones lifted
    :data:`~scate_gym.recording.scene.PATH_LIFT_M` above the terrain; ``key`` names the debug
    entry in the error for any other shape."""
    if xy.shape[-1] == 3:
        return xy.astype(np.float32)
    if xy.shape[-1] != 2:
        raise ValueError(f"agent_debug[{key!r}] must end in 2 or 3 coordinates, got {xy.shape}")
    z = terrain.height_at(xy[..., 0], xy[..., 1]) + PATH_LIFT_M
    return np.concatenate([xy, z[..., None]], axis=-1).astype(np.float32)


def plan_strip(rr: ModuleType, terrain: Terrain, plan: Any) -> Any:
    """``world/plan/chosen``: the ``(T, 2 | 3)`` chosen path."""
    path = lift(terrain, np.asarray(plan, dtype=np.float64), "plan")
    return rr.LineStrips3D(path[None], colors=[(0, 200, 255)], radii=[0.06])


def rollout_strips(
    rr: ModuleType, terrain: Terrain, debug: Mapping[str, Any], max_rollouts: int
) -> Any:
    """``world/plan/rollouts``: at most ``max_rollouts`` of ``debug["rollouts"]`` ``(K, T, 2|3)``,
    the cheapest coloured by ``debug["rollout_costs"]`` ``(K,)`` when given, else every k-th in
    grey."""
    paths = np.asarray(debug["rollouts"], dtype=np.float64)
    if paths.ndim != 3:
        raise ValueError(f"agent_debug['rollouts'] must be (K, T, 2|3), got {paths.shape}")
    k = len(paths)
    costs = debug.get("rollout_costs")
    if costs is not None:
        costs = np.asarray(costs, dtype=np.float64).ravel()
        if len(costs) != k:
            raise ValueError(
                f"agent_debug['rollout_costs'] has {len(costs)} values for {k} rollouts"
            )
        keep = np.argsort(costs, kind="stable")[:max_rollouts]
        finite = costs[np.isfinite(costs)]
        lo, hi = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0)
        colors = ramp(normalise(np.nan_to_num(costs[keep], nan=hi), lo, hi), COST_RAMP)
    else:
        keep = np.arange(0, k, max(1, math.ceil(k / max_rollouts)))
        colors = np.tile(np.array([[200, 200, 200]], np.uint8), (len(keep), 1))
    strips = lift(terrain, paths[keep], "rollouts")
    return rr.LineStrips3D(strips, colors=colors, radii=[0.015])


def costmap_mesh(rr: ModuleType, terrain: Terrain, costmap: Mapping[str, Any]) -> Any:
    """``world/costmap``: ``costmap["values"]`` ``(H, W)`` draped :data:`COSTMAP_LIFT_M` above
    the terrain, coloured by cost; NaN (unknown) cells are left out."""
    unknown = sorted(set(costmap) - set(COSTMAP_KEYS))
    missing = sorted({"values", "origin_m", "cell_size_m"} - set(costmap))
    if unknown or missing:
        raise ValueError(
            f"agent_debug['costmap']: unknown keys {unknown}, missing keys {missing}; "
            f"valid keys are {list(COSTMAP_KEYS)}"
        )
    values = np.asarray(costmap["values"], dtype=np.float64)
    if values.ndim != 2 or min(values.shape) < 2:
        raise ValueError(
            f"agent_debug['costmap']['values'] must be (H, W), H, W >= 2; got {values.shape}"
        )
    ny, nx = values.shape
    cell = float(costmap["cell_size_m"])
    ox, oy = (float(v) for v in costmap["origin_m"])
    yaw = float(costmap.get("yaw_rad", 0.0))
    jj, ii = np.meshgrid(np.arange(nx) * cell, np.arange(ny) * cell)
    c, s = math.cos(yaw), math.sin(yaw)
    x = ox + c * jj - s * ii
    y = oy + s * jj + c * ii
    z = terrain.height_at(x, y) + COSTMAP_LIFT_M
    vertices = np.stack([x, y, z], axis=-1).reshape(-1, 3).astype(np.float32)
    flat = values.ravel()
    known = np.isfinite(flat)
    if "range" in costmap:
        lo, hi = (float(v) for v in costmap["range"])
    elif known.any():
        lo, hi = float(flat[known].min()), float(flat[known].max())
    else:
        lo, hi = 0.0, 1.0
    colors = ramp(normalise(np.where(known, flat, lo), lo, hi), COST_RAMP)
    tris = grid_triangles(ny, nx)
    tris = tris[known[tris].all(axis=1)]
    return rr.Mesh3D(vertex_positions=vertices, triangle_indices=tris, vertex_colors=colors)
