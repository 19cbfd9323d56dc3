"""LiDAR speed: the numba ray caster against PyBullet's ``rayTestBatch``, same rays, same scene.

Run (with the package installed, e.g. ``pip install -e .``)::

    python benchmarks/perf/lidar.py [--scene train] [--lidar os128] [--poses 20] \
        [--repeats 3] [--env-steps 20] [--vehicle suv] [--json FILE]

On one fixed scene, from ``--poses`` seeded sensor poses (1.8 m above the ground, clear of
obstacles, random heading, small roll and pitch), with one LiDAR preset, it measures:

- ``cast``: rays per second of the casting engine alone on each scan's segments (cast after
  the scans of the same pose):
  ``HeightfieldScene.cast`` against the ``rayTestBatch`` calls (``numThreads=0``: all threads)
  including the list conversions of the segments and the unpacking of the results into arrays;
- ``scan``: ``Lidar.cast`` end to end (engine, ranges, points, semantic classes), per engine,
  each engine's first cast at a pose; the numba engine's median full-scan time is what a 10 Hz
  sensor must stay under (0.1 s);
- ``agreement``: fractions of rays on which the two engines' scans agree: hit or miss; on rays
  both hit, range within 1 cm and the same semantic class; all three together;
- ``env``: ``OffRoadEnv.step`` rate (control steps per second) with this LiDAR, per engine,
  on the same scene with the same seeded actions.

Before any timing each engine casts once untimed and each env takes one reset and step
untimed: the numba kernels compile on a machine's first run and load from numba's cache later,
and that cost (``warmup_s``) is reported apart. Engines alternate within each repeat so that a
ratio compares runs made close together in time; figures are medians over poses and repeats,
ratios are medians of per-repeat ratios. The load average before and after is reported:
other processes on the machine slow both engines and the numba one (all cores) the most.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numba
import numpy as np

import scate_gym
from scate_gym.io import atomic_write_json
from scate_gym.lidar import LIDAR_PRESETS, Lidar, LidarConfig, LidarScan
from scate_gym.provenance import run_header
from scate_gym.raycast import HeightfieldScene
from scate_gym.rotation import rpy_matrix
from scate_gym.terrain import Terrain, generate, load_scene
from scate_gym.vehicle import load_vehicle, vehicle_names
from scate_gym.world import ENV_GROUP, World

ENV_ID = "ScaTE-OffRoad-v0"
ENGINES = ("numba", "pybullet")
POSE_SEED = 2024
ACTION_SEED = 12345
SENSOR_HEIGHT_M = 1.8
RANGE_TOL_M = 0.01
RAY_BATCH_LIMIT = 16383
"""Largest ``rayTestBatch`` call that PyBullet answers completely."""
SCAN_BUDGET_S = 0.1
"""One revolution at 10 Hz [s]."""


def sensor_poses(terrain: Terrain, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` seeded (origin (3,) [m], sensor-to-world rotation (3, 3)) pairs: uniform over
    the map 5 m inside its edge, ``SENSOR_HEIGHT_M`` above the ground, at least 1 m outside
    every obstacle's footprint, uniform heading, roll and pitch ~ N(0, 0.05 rad)."""
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = terrain.extent()
    xy = np.array([ob.position_m[:2] for ob in terrain.obstacles]).reshape(-1, 2)
    reach = np.array([ob.footprint_radius_m for ob in terrain.obstacles]) + 1.0
    poses = []
    while len(poses) < count:
        x, y = rng.uniform(x0 + 5.0, x1 - 5.0), rng.uniform(y0 + 5.0, y1 - 5.0)
        if (np.hypot(xy[:, 0] - x, xy[:, 1] - y) < reach).any():
            continue
        origin = np.array([x, y, float(terrain.height_at(x, y)) + SENSOR_HEIGHT_M])
        roll, pitch = rng.normal(0.0, 0.05, 2)
        poses.append((origin, rpy_matrix(roll, pitch, rng.uniform(-math.pi, math.pi))))
    return poses


def segments(lidar: Lidar, origin: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, ...]:
    """The scan's segments, (N, 3) starts and ends [m], as ``Lidar.cast`` builds them."""
    cfg = lidar.config
    dirs = np.einsum("nj,ij->ni", lidar.directions_sensor, rotation)  # (no BLAS threads)
    return origin + dirs * cfg.min_range_m, origin + dirs * cfg.max_range_m


def bullet_cast(world: World, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """``rayTestBatch`` on all threads, in chunks under its limit, with the conversions to and
    from lists; returns the (N,) hit fractions (the body, link and point are unpacked too)."""
    n = len(starts)
    body = np.empty(n, dtype=np.int64)
    link = np.empty(n, dtype=np.int64)
    frac = np.empty(n)
    pos = np.empty((n, 3))
    for lo in range(0, n, RAY_BATCH_LIMIT):
        hi = min(lo + RAY_BATCH_LIMIT, n)
        results = world.client.rayTestBatch(
            starts[lo:hi].tolist(),
            ends[lo:hi].tolist(),
            numThreads=0,
            collisionFilterMask=ENV_GROUP,
        )
        body[lo:hi] = [r[0] for r in results]
        link[lo:hi] = [r[1] for r in results]
        frac[lo:hi] = [r[2] for r in results]
        pos[lo:hi] = [r[3] for r in results]
    return frac


def agreement(a: LidarScan, b: LidarScan) -> dict[str, int]:
    """Ray counts: total, same hit/miss, both hit, both hit with ranges within
    ``RANGE_TOL_M``, both hit with the same class, agreeing on all three."""
    both = a.hit & b.hit
    close = np.abs(a.range_m - b.range_m) <= RANGE_TOL_M
    same = a.semantic == b.semantic
    agree = (a.hit == b.hit) & (~both | (close & same))
    return {
        "rays": int(a.hit.size),
        "hit_miss": int((a.hit == b.hit).sum()),
        "both_hit": int(both.sum()),
        "range_within_tol": int((both & close).sum()),
        "same_class": int((both & same).sum()),
        "all": int(agree.sum()),
    }


def make_actions(steps: int, seed: int = ACTION_SEED) -> np.ndarray:
    """``(steps, 2)`` actions: throttle 0.5, slow sinusoidal steer plus seeded noise."""
    rng = np.random.default_rng(seed)
    steer = 0.5 * np.sin(2.0 * math.pi * np.arange(steps) / 80.0) + rng.normal(0.0, 0.05, steps)
    return np.clip(np.column_stack([np.full(steps, 0.5), steer]), -1.0, 1.0)


def env_steps(env: gym.Env, actions: np.ndarray, seed: int) -> float:
    """Reset ``env`` (untimed) and take every action, resetting untimed on episode end;
    returns the summed time of the step calls [s]."""
    env.reset(seed=seed)
    total = 0.0
    for action in actions:
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        total += time.perf_counter() - t0
        if terminated or truncated:
            env.reset(seed=seed)
    return total


def progress(label: str, t0: float) -> None:
    sys.stderr.write(f"{time.perf_counter() - t0:7.1f} s  {label}\n")
    sys.stderr.flush()


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Every measurement; the figures and the raw samples."""
    t_start = time.perf_counter()
    spec = load_scene(args.scene)
    seed = spec.layout_seed if spec.layout_seed is not None else 0
    terrain = generate(spec, seed)
    cfg: LidarConfig = LIDAR_PRESETS[args.lidar]
    lidars = {e: Lidar(dataclasses.replace(cfg, engine=e, range_noise_std_m=0.0)) for e in ENGINES}
    world = World(terrain, load_vehicle(args.vehicle))
    poses = sensor_poses(terrain, args.poses, POSE_SEED)
    progress(f"scene {args.scene} built, {len(terrain.obstacles)} obstacles", t_start)
    t0 = time.perf_counter()
    scene = HeightfieldScene.from_terrain(terrain)
    build_s = time.perf_counter() - t0
    # Warm-up: compile or load the kernels, build the Lidar's scene; untimed.
    origin, rot = poses[0]
    t0 = time.perf_counter()
    scene.cast(*segments(lidars["numba"], origin, rot))
    warmup_s = time.perf_counter() - t0
    for lidar in lidars.values():
        lidar.cast(world, origin, rot)
    cast_s: dict[str, list[float]] = {e: [] for e in ENGINES}
    scan_s: dict[str, list[float]] = {e: [] for e in ENGINES}
    counts = {k: 0 for k in ("rays", "hit_miss", "both_hit", "range_within_tol", "same_class")}
    counts["all"] = 0
    per_pose_agreement = []
    try:
        for r in range(args.repeats):
            for origin, rot in poses:
                # Scans first: each engine's first look at this pose (no warm caches).
                scans = {}
                for e in ENGINES:
                    t0 = time.perf_counter()
                    scans[e] = lidars[e].cast(world, origin, rot)
                    scan_s[e].append(time.perf_counter() - t0)
                starts, ends = segments(lidars["numba"], origin, rot)
                t0 = time.perf_counter()
                scene.cast(starts, ends)
                cast_s["numba"].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                bullet_cast(world, starts, ends)
                cast_s["pybullet"].append(time.perf_counter() - t0)
                if r == 0:
                    a = agreement(scans["numba"], scans["pybullet"])
                    per_pose_agreement.append(a["all"] / a["rays"])
                    for k, v in a.items():
                        counts[k] += v
            progress(f"casts, repeat {r + 1}/{args.repeats}", t_start)
    finally:
        world.close()
    env_s: dict[str, list[float]] = {e: [] for e in ENGINES}
    actions = make_actions(args.env_steps)
    envs = {}
    try:
        for e in ENGINES:
            lidar_arg = {**dataclasses.asdict(cfg), "engine": e}
            envs[e] = gym.make(ENV_ID, vehicle=args.vehicle, scene=args.scene, lidar=lidar_arg)
            envs[e].reset(seed=ACTION_SEED)
            envs[e].step(actions[0])  # warm-up
        for r in range(args.repeats):
            for e in ENGINES:
                env_s[e].append(env_steps(envs[e], actions, ACTION_SEED + r))
            progress(f"env steps, repeat {r + 1}/{args.repeats}", t_start)
    finally:
        for env in envs.values():
            env.close()

    n = cfg.num_rays
    med = statistics.median
    by_repeat = args.poses

    def ratio(samples: dict[str, list[float]], chunk: int) -> float:
        """Median over repeats of (pybullet time / numba time), each summed per repeat."""
        ratios = []
        for r in range(len(samples["numba"]) // chunk):
            sl = slice(r * chunk, (r + 1) * chunk)
            ratios.append(sum(samples["pybullet"][sl]) / sum(samples["numba"][sl]))
        return med(ratios)

    return {
        "cast_rays_per_s": {e: n / med(cast_s[e]) for e in ENGINES},
        "cast_ratio": ratio(cast_s, by_repeat),
        "scan_s": {e: med(scan_s[e]) for e in ENGINES},
        "scan_s_p90": {e: float(np.percentile(scan_s[e], 90)) for e in ENGINES},
        "scan_rays_per_s": {e: n / med(scan_s[e]) for e in ENGINES},
        "scan_ratio": ratio(scan_s, by_repeat),
        "env_steps_per_s": {e: args.env_steps / med(env_s[e]) for e in ENGINES},
        "env_ratio": ratio(env_s, 1),
        "agreement": {k: v / counts["rays"] for k, v in counts.items() if k != "rays"}
        | {
            "range_within_tol_on_both_hit": counts["range_within_tol"] / max(counts["both_hit"], 1),
            "same_class_on_both_hit": counts["same_class"] / max(counts["both_hit"], 1),
            "worst_pose_all": min(per_pose_agreement),
        },
        "agreement_counts": counts,
        "warmup_s": warmup_s,
        "scene_build_s": build_s,
        "samples_s": {"cast": cast_s, "scan": scan_s, "env": env_s},
    }


def format_table(res: dict[str, Any], args: argparse.Namespace) -> str:
    """The human-readable table and the agreement line."""
    headers = ("engine", "cast Mrays/s", "scan ms", "scan p90 ms", "scan Mrays/s", "env steps/s")
    rows = [
        (
            e,
            f"{res['cast_rays_per_s'][e] / 1e6:.3f}",
            f"{res['scan_s'][e] * 1e3:.1f}",
            f"{res['scan_s_p90'][e] * 1e3:.1f}",
            f"{res['scan_rays_per_s'][e] / 1e6:.3f}",
            f"{res['env_steps_per_s'][e]:.2f}",
        )
        for e in ENGINES
    ]
    rows.append(
        (
            "ratio",
            f"{res['cast_ratio']:.1f}x",
            "",
            "",
            f"{res['scan_ratio']:.1f}x",
            f"{res['env_ratio']:.1f}x",
        )
    )
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(headers)]

    def line(cells: tuple[str, ...]) -> str:
        first, *rest = zip(cells, widths, strict=True)
        return "  ".join([first[0].ljust(first[1]), *(c.rjust(w) for c, w in rest)])

    ag = res["agreement"]
    lines = [line(headers), "  ".join("-" * w for w in widths), *(line(row) for row in rows)]
    lines.append(
        f"agreement over {res['agreement_counts']['rays']} rays: hit/miss "
        f"{100 * ag['hit_miss']:.3f} %, range within {100 * RANGE_TOL_M:.0f} cm on rays both hit "
        f"{100 * ag['range_within_tol_on_both_hit']:.3f} %, same class on rays both hit "
        f"{100 * ag['same_class_on_both_hit']:.3f} %, all {100 * ag['all']:.3f} % "
        f"(worst pose {100 * ag['worst_pose_all']:.3f} %)"
    )
    budget = "within" if res["scan_s"]["numba"] <= SCAN_BUDGET_S else "OVER"
    lines.append(
        f"numba full scan {res['scan_s']['numba'] * 1e3:.1f} ms: {budget} the "
        f"{SCAN_BUDGET_S * 1e3:.0f} ms of a 10 Hz revolution; kernel warm-up (compile or cache "
        f"load) {res['warmup_s']:.2f} s, scene build {res['scene_build_s']:.3f} s, untimed"
    )
    return "\n".join(lines)


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default="train", help="shipped scene name or TOML path")
    parser.add_argument(
        "--lidar", default="os128", help=f"LiDAR preset, one of {sorted(LIDAR_PRESETS)}"
    )
    parser.add_argument("--poses", type=int, default=20, help="seeded sensor poses")
    parser.add_argument("--repeats", type=int, default=3, help="repeats; figures are medians")
    parser.add_argument(
        "--env-steps", type=int, default=20, help="timed env steps per engine and repeat"
    )
    parser.add_argument("--vehicle", default="suv", help="vehicle of the world and the env")
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this file")
    args = parser.parse_args(argv)
    for name in ("poses", "repeats", "env_steps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.lidar not in LIDAR_PRESETS:
        parser.error(f"unknown --lidar {args.lidar!r}; valid presets are {sorted(LIDAR_PRESETS)}")
    try:
        load_vehicle(args.vehicle)
    except ValueError as e:
        parser.error(f"--vehicle: {e}; shipped vehicles are {vehicle_names()}")
    try:
        load_scene(args.scene)
    except ValueError as e:
        parser.error(f"--scene: {e}")
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    load_before = os.getloadavg()
    res = run(args)
    load_after = os.getloadavg()
    cfg = LIDAR_PRESETS[args.lidar]
    print(
        f"\nScaTE-Gym {scate_gym.__version__}, scene {args.scene}, LiDAR {args.lidar} "
        f"({cfg.channels} x {cfg.horizontal_resolution} = {cfg.num_rays} rays, "
        f"{cfg.max_range_m:.0f} m), {args.poses} poses x {args.repeats} repeats (medians), "
        f"{numba.get_num_threads()} numba threads on {os.cpu_count()} CPUs, load average "
        f"{load_before[0]:.2f} -> {load_after[0]:.2f}"
    )
    print(format_table(res, args))
    if args.json is not None:
        data = {
            **run_header(argv, ("pybullet", "numba", "numpy")),
            "run_conditions": {
                "numba_threads": numba.get_num_threads(),
                "numba_threading_layer": numba.threading_layer(),
                "load_average_before": load_before,
                "load_average_after": load_after,
            },
            "config": {
                "env_id": ENV_ID,
                "scene": args.scene,
                "lidar": args.lidar,
                "lidar_config": dataclasses.asdict(cfg),
                "lidar_rays": cfg.num_rays,
                "poses": args.poses,
                "pose_seed": POSE_SEED,
                "sensor_height_m": SENSOR_HEIGHT_M,
                "repeats": args.repeats,
                "env_steps": args.env_steps,
                "vehicle": args.vehicle,
                "action_seed": ACTION_SEED,
                "range_tolerance_m": RANGE_TOL_M,
                "engines": list(ENGINES),
            },
            "results": res,
        }
        atomic_write_json(args.json, data)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
