"""Solvable seeds: procedural terrains on which a route from the start to the goal exists.

A benchmark's headroom is only meaningful on terrains some method could solve. A route exists
(:func:`route_exists`) when the vehicle's centre can move from the start to the goal region
over *drivable* vertices, 8-connected on the terrain's vertex grid:

1. a vertex is *blocked* where the ground stops the vehicle or an obstacle stands: not
   traversable in :func:`scate_gym.ground_truth.ground_truth` for a ground reason (tilt,
   slope, step, chassis strike), or inside an obstacle's footprint
   (:func:`scate_gym.ground_truth.obstacle_mask`: obstacles reaching below the roof, padded
   by half a tyre width). The label's other ``OBSTACLE`` vertices -- those no wheel can touch
   because the body would hit an obstacle beside them -- are left to step 2, which stands
   for the body; blocking them too would count the vehicle's width twice;
2. a vertex is *drivable* when every blocked vertex, and the map edge, is more than the
   clearance ``0.5 * track_m + 0.5 * wheel_width_m`` away (a binary dilation of the blocked
   vertices by that radius, computed as a Euclidean distance transform): the outer edge of
   either wheel stays off blocked ground;
3. the start region is the vertex nearest the start pose, the goal region every drivable
   vertex within ``goal_radius_m`` of the goal.

The test is conservative where the chassis could straddle a narrow blocked strip between its
wheels (a low ridge it clears) and ignores headings (a gap wide enough for the vehicle is taken
as passable at any angle).

:func:`solvable_seeds` returns the first ``n`` seeds of a scene's split, in order, on which a
route exists, deterministic for a scene file and vehicle; answers are cached in a JSON file per
(scene file sha256, vehicle physics digest) under :func:`cache_dir`, so a second expansion of
the same suite reads them instead of labelling terrains again (about 4-5 s a terrain of one
core).

This module imports numpy and scipy only (never torch).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from scipy.ndimage import distance_transform_edt, label

from scate_gym.ground_truth import Reason, ground_truth, obstacle_mask
from scate_gym.io import atomic_write_json
from scate_gym.io import cache_dir as _cache_root
from scate_gym.terrain import generate
from scate_gym.terrain_spec import SeedSplit, check_seed, load_scene, scene_path
from scate_gym.terrain_types import Terrain
from scate_gym.vehicle import VehicleSpec

__all__ = [
    "ROUTE_RULE",
    "blocked_mask",
    "cache_dir",
    "clearance_m",
    "drivable_mask",
    "route_exists",
    "solvable_seeds",
]

ROUTE_RULE = "route-v2"
"""Version of the route rule; part of the cache key, so a changed rule never reads old answers."""

LABELS = "ground_truth+ride"
"""What the route runs over (:func:`scate_gym.ground_truth.ground_truth`); part of the cache key."""

_EIGHT = np.ones((3, 3), bool)


def clearance_m(spec: VehicleSpec) -> float:
    """The clearance the vehicle's centre keeps from blocked ground: half the track plus half a
    wheel width [m]."""
    return 0.5 * spec.track_m + 0.5 * spec.wheel_width_m


def blocked_mask(terrain: Terrain, spec: VehicleSpec) -> np.ndarray:
    """(ny, nx) bool on ``terrain.heights_m``'s grid: vertices the vehicle's wheels cannot
    touch for the ground's sake, and obstacle footprints (module docstring, step 1)."""
    truth = ground_truth(terrain, spec)
    ground = ~truth.traversable & (truth.reason != int(Reason.OBSTACLE))
    lim = truth.limits
    return ground | obstacle_mask(terrain, lim.roof_m, 0.5 * lim.tyre_width_m)


def drivable_mask(blocked: np.ndarray, cell_size_m: float, clearance: float) -> np.ndarray:
    """(ny, nx) bool: vertices farther than ``clearance`` [m] from every ``blocked`` vertex and
    from the grid's edge (the complement of ``blocked`` dilated by a disc of that radius).

    Raises:
        ValueError: ``blocked`` is not a 2-D bool array, or ``cell_size_m`` / ``clearance``
            is not a finite number > 0 / >= 0.
    """
    blocked = np.asarray(blocked)
    if blocked.ndim != 2 or blocked.dtype != np.bool_:
        raise ValueError(
            f"blocked must be a (ny, nx) bool array, got {blocked.dtype} {blocked.shape}"
        )
    if not (math.isfinite(cell_size_m) and cell_size_m > 0.0):
        raise ValueError(f"cell_size_m must be a finite number > 0 [m], got {cell_size_m!r}")
    if not (math.isfinite(clearance) and clearance >= 0.0):
        raise ValueError(f"clearance must be a finite number >= 0 [m], got {clearance!r}")
    padded = np.pad(~blocked, 1, constant_values=False)  # the map edge blocks too
    distance = distance_transform_edt(padded, sampling=cell_size_m)[1:-1, 1:-1]
    return distance > clearance


def _route(drivable: np.ndarray, terrain: Terrain, goal_radius_m: float | None = None) -> bool:
    ny, nx = drivable.shape
    cell = terrain.cell_size_m
    si = round((terrain.start.y_m - terrain.y_min_m) / cell)
    sj = round((terrain.start.x_m - terrain.x_min_m) / cell)
    if not (0 <= si < ny and 0 <= sj < nx) or not drivable[si, sj]:
        return False
    labels, _ = label(drivable, structure=_EIGHT)
    component = labels == labels[si, sj]
    radius = terrain.goal_radius_m if goal_radius_m is None else goal_radius_m
    xs = terrain.x_min_m + cell * np.arange(nx)
    ys = terrain.y_min_m + cell * np.arange(ny)
    near = np.hypot(xs[None, :] - terrain.goal.x_m, ys[:, None] - terrain.goal.y_m) <= radius
    return bool((component & near).any())


def route_exists(terrain: Terrain, spec: VehicleSpec, *, blocked: np.ndarray | None = None) -> bool:
    """Whether the vehicle ``spec`` can drive from ``terrain``'s start to its goal region.

    Args:
        terrain: the map (start pose, goal and ``goal_radius_m`` included).
        spec: the vehicle; its ``track_m`` and ``wheel_width_m`` set the clearance
            (:func:`clearance_m`).
        blocked: (ny, nx) bool of the vertices the vehicle cannot drive on, on
            ``terrain.heights_m``'s grid; default :func:`blocked_mask` (the vehicle-aware
            ground truth, about 4-5 s for a 60 m map at 0.1 m).

    Returns:
        True when a route exists (module docstring); False also when the start vertex itself
        lacks the clearance.

    Raises:
        TypeError: not a Terrain or not a VehicleSpec; ValueError: ``blocked`` of another
            shape than the terrain's grid.
    """
    if not isinstance(terrain, Terrain):
        raise TypeError(f"terrain must be a scate_gym Terrain, got {type(terrain).__name__}")
    if not isinstance(spec, VehicleSpec):
        raise TypeError(f"spec must be a VehicleSpec (load_vehicle), got {type(spec).__name__}")
    if blocked is None:
        blocked = blocked_mask(terrain, spec)
    elif np.shape(blocked) != terrain.heights_m.shape:
        raise ValueError(
            f"blocked has shape {np.shape(blocked)}; the terrain's grid is "
            f"{terrain.heights_m.shape}"
        )
    drivable = drivable_mask(np.asarray(blocked, bool), terrain.cell_size_m, clearance_m(spec))
    return _route(drivable, terrain)


def cache_dir() -> Path:
    """Where :func:`solvable_seeds` caches its answers: :func:`scate_gym.io.cache_dir`'s
    ``solvable`` sub-folder."""
    return _cache_root("solvable")


def _scene_file(scene: str | Path) -> Path:
    text = str(scene)
    if isinstance(scene, Path) or text.endswith(".toml") or "/" in text or "\\" in text:
        return Path(scene)
    return scene_path(text)


def _vehicle_digest(spec: VehicleSpec) -> str:
    from scate_gym.limits import spec_digest

    return spec_digest(spec)


def _cache_path(scene_sha: str, vehicle_sha: str, directory: Path) -> Path:
    key = hashlib.sha256(f"{ROUTE_RULE}/{LABELS}/{scene_sha}/{vehicle_sha}".encode())
    return directory / f"{key.hexdigest()[:24]}.json"


def _read_cache(path: Path) -> dict[int, bool]:
    try:
        data = json.loads(path.read_text())
        return {int(k): bool(v) for k, v in data["routes"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}  # absent or unreadable: answers are recomputed and the file rewritten


def solvable_seeds(
    scene: str | Path,
    spec: VehicleSpec | Sequence[VehicleSpec],
    split: SeedSplit,
    n: int,
    *,
    cache: Path | str | None = None,
    on_seed: Callable[[int, bool], None] | None = None,
) -> list[int]:
    """The first ``n`` seeds of ``scene``'s ``split`` range, in order, on which
    :func:`route_exists` holds for ``spec`` (for every vehicle, given several: one terrain
    list a whole suite shares).

    Args:
        scene: a procedural scene's name (``"random_hard"``) or TOML path.
        spec: the vehicle, or several.
        split: ``"train"`` or ``"test"``.
        n: how many seeds (>= 1).
        cache: folder of the answer cache (default :func:`cache_dir`); one JSON file per scene
            file content, vehicle physics and :data:`ROUTE_RULE`.
        on_seed: called with ``(seed, route exists for every vehicle)`` for each seed that
            needed labelling (not for one every answer of which was cached), e.g. for progress.

    Returns:
        ``n`` seeds, ascending; the same for the same scene file and vehicles.

    Raises:
        ValueError: ``n`` < 1, no vehicle, a fixed-layout scene, an unknown split, or fewer
            than ``n`` seeds of the split have a route (the message says how many do).
        TypeError: a vehicle that is not a VehicleSpec.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    specs = [spec] if isinstance(spec, VehicleSpec) else list(spec)
    if not specs:
        raise ValueError("give at least one vehicle")
    for s in specs:
        if not isinstance(s, VehicleSpec):
            raise TypeError(f"spec must be a VehicleSpec (load_vehicle), got {type(s).__name__}")
    path = _scene_file(scene)
    scene_spec = load_scene(path)
    ranges = {"train": scene_spec.train_seeds, "test": scene_spec.test_seeds}
    if split not in ranges:
        raise ValueError(f"unknown seed split {split!r}; valid splits are {sorted(ranges)}")
    lo_hi = ranges[split]
    if lo_hi is None:
        raise ValueError(
            f"scene {scene_spec.name!r} has a fixed layout and no seed splits; solvable seeds "
            "are for procedural scenes (random, random_easy, random_hard)"
        )
    scene_sha = hashlib.sha256(path.read_bytes()).hexdigest()
    folder = Path(cache) if cache is not None else cache_dir()
    files = [_cache_path(scene_sha, _vehicle_digest(s), folder) for s in specs]
    routes = [_read_cache(f) for f in files]
    known = [len(r) for r in routes]
    found: list[int] = []
    try:
        for seed in range(*lo_hi):
            missing = [i for i, r in enumerate(routes) if seed not in r]
            if missing:
                check_seed(scene_spec, seed, split)
                terrain = generate(scene_spec, seed)
                for i in missing:
                    routes[i][seed] = route_exists(terrain, specs[i])
            ok = all(r[seed] for r in routes)
            if missing and on_seed is not None:
                on_seed(seed, ok)
            if ok:
                found.append(seed)
                if len(found) == n:
                    return found
    finally:
        for s, f, r, k in zip(specs, files, routes, known, strict=True):
            if len(r) > k:
                atomic_write_json(
                    f,
                    {
                        "rule": ROUTE_RULE,
                        "labels": LABELS,
                        "scene": scene_spec.name,
                        "scene_sha256": scene_sha,
                        "vehicle": s.name,
                        "vehicle_digest": _vehicle_digest(s),
                        "routes": {str(seed): v for seed, v in sorted(r.items())},
                    },
                )
    names = ", ".join(s.name for s in specs)
    raise ValueError(
        f"only {len(found)} of the {lo_hi[1] - lo_hi[0]} {split} seeds of scene "
        f"{scene_spec.name!r} have a route for {names}; asked for {n}"
    )
