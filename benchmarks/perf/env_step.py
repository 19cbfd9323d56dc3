"""Env and physics step rate per vehicle, against raw PyBullet stepping of the same bodies.

Run (with the package installed, e.g. ``pip install -e .``)::

    python benchmarks/perf/env_step.py [--steps 200] [--repeats 3] \
        [--scene scenario_1] [--lidar hdl32] [--vehicles compact_car,suv,offroad_6x6] \
        [--json FILE]

Per vehicle, on one fixed scene, with the same seeded action sequence (throttle 0.5 and a slow
sinusoidal steer) everywhere, it measures:

- ``env_lidar``: ``OffRoadEnv.step`` with the chosen LiDAR preset (env steps per second);
- ``env_no_lidar``: the same env with ``lidar=None``;
- ``physics``: ``World.step`` alone (control steps per second), no env and no sensor;
- ``raw``: a second ``World`` on the same terrain, reset the same way, advanced by
  ``world.substeps`` bare ``stepSimulation()`` calls per control step (no suspension forces,
  no contact reads): the floor that PyBullet itself costs.

Only the step calls are timed. Env resets (the explicit one at the start of each repeat and
those after termination or truncation) are timed on their own and reported as ``reset_s``; the
first reset, which builds the world, is reported as ``build_s``. The four modes are interleaved
within each repeat so that a ratio compares runs made close together in time; every figure is
the median over repeats, and ratios are medians of per-repeat ratios. The overhead ratio is
(physics time per control step) / (raw time per control step).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import scate_gym
from scate_gym.io import atomic_write_json
from scate_gym.lidar import LIDAR_PRESETS
from scate_gym.provenance import run_header
from scate_gym.terrain import Terrain, generate, load_scene
from scate_gym.terrain_spec import SceneSpec
from scate_gym.vehicle import load_vehicle, vehicle_names
from scate_gym.world import World, WorldConfig

ENV_ID = "ScaTE-OffRoad-v0"
DEFAULT_VEHICLES = ("compact_car", "suv", "offroad_6x6")
MODES = ("env_lidar", "env_no_lidar", "physics", "raw")
ACTION_SEED = 12345
"""Seed of the action sequence and of the env resets."""
THROTTLE = 0.5
STEER_AMPLITUDE = 0.5
STEER_PERIOD_STEPS = 80
"""Steer sinusoid period [control steps] (8 s at 10 Hz)."""
STEER_NOISE = 0.05


def make_actions(steps: int, seed: int = ACTION_SEED) -> np.ndarray:
    """``(steps, 2)`` float64 actions ``(throttle, steer)``: constant throttle, sinusoidal
    steer plus small seeded noise, clipped to [-1, 1]."""
    rng = np.random.default_rng(seed)
    k = np.arange(steps)
    steer = STEER_AMPLITUDE * np.sin(2.0 * math.pi * k / STEER_PERIOD_STEPS)
    steer = steer + rng.normal(0.0, STEER_NOISE, steps)
    actions = np.column_stack([np.full(steps, THROTTLE), steer])
    return np.clip(actions, -1.0, 1.0)


@dataclass
class Samples:
    """Timings of one vehicle, one list entry per repeat unless noted."""

    step_s: dict[str, list[float]] = field(default_factory=lambda: {m: [] for m in MODES})
    """Per mode: total time of the ``steps`` timed step calls of each repeat [s]."""
    reset_s: dict[str, list[float]] = field(
        default_factory=lambda: {"env_lidar": [], "env_no_lidar": []}
    )
    """Per env mode: every timed reset (any number per repeat) [s]."""
    build_s: dict[str, float] = field(default_factory=dict)
    """Per mode: first reset of an env, or World construction plus first reset [s]."""
    outcomes: dict[str, Counter[str]] = field(
        default_factory=lambda: {"env_lidar": Counter(), "env_no_lidar": Counter()}
    )
    """Per env mode: episode end outcomes during the timed steps, all repeats."""
    physics_resets: int = 0
    """Untimed World resets in ``physics`` mode after the vehicle left the map."""


def fixed_scene(name: str) -> tuple[SceneSpec, Terrain, Any]:
    """The scene spec, its fixed terrain, and the ``scene`` argument for ``gym.make``.

    A scene with a fixed layout is passed by name (resets reuse its terrain); a random-layout
    scene is fixed by passing the terrain generated with seed 0.
    """
    spec = load_scene(name)
    seed = spec.layout_seed if spec.layout_seed is not None else 0
    terrain = generate(spec, seed)
    return spec, terrain, (name if spec.layout_seed is not None else terrain)


def run_env(env: gym.Env, actions: np.ndarray, seed: int, samples: Samples, mode: str) -> float:
    """Reset ``env`` (timed apart), take every action, resetting on episode end (timed apart).

    Returns the summed time of the step calls [s].
    """
    resets = samples.reset_s[mode]
    t0 = time.perf_counter()
    env.reset(seed=seed)
    resets.append(time.perf_counter() - t0)
    episode = 0
    total = 0.0
    for action in actions:
        t0 = time.perf_counter()
        _, _, terminated, truncated, info = env.step(action)
        total += time.perf_counter() - t0
        if terminated or truncated:
            samples.outcomes[mode][str(info["outcome"])] += 1
            episode += 1
            t0 = time.perf_counter()
            env.reset(seed=seed + 1000 * episode)
            resets.append(time.perf_counter() - t0)
    return total


def run_physics(world: World, actions: np.ndarray, samples: Samples) -> float:
    """``World.step`` for every action from the start pose; returns the step time [s].

    If the vehicle leaves the map (where it would fall off the height field and make steps
    cheaper), the world is reset to the start, untimed.
    """
    terrain = world.terrain
    world.reset_vehicle(terrain.start)
    total = 0.0
    for action in actions:
        t0 = time.perf_counter()
        state = world.step(action)
        total += time.perf_counter() - t0
        x, y = state.position_m[:2]
        if not (state.is_finite() and bool(terrain.in_bounds(x, y, 1.0))):
            samples.physics_resets += 1
            world.reset_vehicle(terrain.start)
    return total


def run_raw(world: World, steps: int) -> float:
    """Reset like ``run_physics``, then ``substeps`` bare ``stepSimulation`` calls per control
    step; returns the time of those calls [s]."""
    world.reset_vehicle(world.terrain.start)
    client, substeps = world.client, world.substeps
    total = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        for _ in range(substeps):
            client.stepSimulation()
        total += time.perf_counter() - t0
    return total


class Progress:
    """A progress counter on stderr (one rewritten line on a terminal, else a line per tick)."""

    def __init__(self, total: int) -> None:
        self.total = total
        self.done = 0
        self.t0 = time.perf_counter()

    def tick(self, label: str) -> None:
        self.done += 1
        elapsed = time.perf_counter() - self.t0
        line = f"[{self.done}/{self.total}] {elapsed:6.1f} s  {label}"
        if sys.stderr.isatty():
            end = "\n" if self.done == self.total else ""
            sys.stderr.write(f"\r{line:<60}{end}")
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()


def bench_vehicle(
    vehicle: str,
    terrain: Terrain,
    scene_arg: Any,
    lidar: str,
    actions: np.ndarray,
    repeats: int,
    progress: Progress,
) -> Samples:
    """All four modes for one vehicle, interleaved within each repeat."""
    samples = Samples()
    spec = load_vehicle(vehicle)
    envs: dict[str, gym.Env] = {}
    worlds: dict[str, World] = {}
    try:
        for mode, lidar_arg in (("env_lidar", lidar), ("env_no_lidar", None)):
            envs[mode] = gym.make(ENV_ID, vehicle=vehicle, scene=scene_arg, lidar=lidar_arg)
            t0 = time.perf_counter()
            envs[mode].reset(seed=ACTION_SEED)
            samples.build_s[mode] = time.perf_counter() - t0
        for mode in ("physics", "raw"):
            t0 = time.perf_counter()
            worlds[mode] = World(terrain, spec)
            worlds[mode].reset_vehicle(terrain.start)
            samples.build_s[mode] = time.perf_counter() - t0
        for r in range(repeats):
            for mode in MODES:
                if mode in envs:
                    t = run_env(envs[mode], actions, ACTION_SEED + r, samples, mode)
                elif mode == "physics":
                    t = run_physics(worlds[mode], actions, samples)
                else:
                    t = run_raw(worlds[mode], len(actions))
                samples.step_s[mode].append(t)
                progress.tick(f"{vehicle} {mode} repeat {r + 1}/{repeats}")
    finally:
        for env in envs.values():
            env.close()
        for world in worlds.values():
            world.close()
    return samples


def summarize(samples: Samples, steps: int) -> dict[str, Any]:
    """Median figures of one vehicle (rates in control steps per second)."""
    med = {m: statistics.median(samples.step_s[m]) for m in MODES}
    ratio = [p / r for p, r in zip(samples.step_s["physics"], samples.step_s["raw"], strict=True)]
    lidar_cost = [
        a / b
        for a, b in zip(samples.step_s["env_lidar"], samples.step_s["env_no_lidar"], strict=True)
    ]
    env_cost = [
        a / b
        for a, b in zip(samples.step_s["env_no_lidar"], samples.step_s["physics"], strict=True)
    ]
    resets = {m: statistics.median(v) for m, v in samples.reset_s.items()}
    return {
        "env_lidar_steps_per_s": steps / med["env_lidar"],
        "env_no_lidar_steps_per_s": steps / med["env_no_lidar"],
        "physics_steps_per_s": steps / med["physics"],
        "raw_pybullet_steps_per_s": steps / med["raw"],
        "overhead_ratio": statistics.median(ratio),
        "lidar_cost_ratio": statistics.median(lidar_cost),
        "env_over_physics_ratio": statistics.median(env_cost),
        "reset_s": resets["env_lidar"],
        "reset_no_lidar_s": resets["env_no_lidar"],
        "num_resets": {m: len(v) for m, v in samples.reset_s.items()},
        "build_s": dict(samples.build_s),
        "outcomes": {m: dict(c) for m, c in samples.outcomes.items()},
        "physics_out_of_map_resets": samples.physics_resets,
        "step_s_per_repeat": {m: list(v) for m, v in samples.step_s.items()},
    }


def format_table(results: dict[str, dict[str, Any]], lidar: str) -> str:
    """The human-readable table."""
    headers = (
        "vehicle",
        f"env/s {lidar}",
        "env/s no-LiDAR",
        "physics/s",
        "raw PyB/s",
        "overhead x",
        "reset s",
        "build s",
    )
    rows = [
        (
            vehicle,
            f"{r['env_lidar_steps_per_s']:.1f}",
            f"{r['env_no_lidar_steps_per_s']:.1f}",
            f"{r['physics_steps_per_s']:.1f}",
            f"{r['raw_pybullet_steps_per_s']:.1f}",
            f"{r['overhead_ratio']:.2f}",
            f"{r['reset_s']:.3f}",
            f"{r['build_s']['env_lidar']:.2f}",
        )
        for vehicle, r in results.items()
    ]
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(headers)]

    def line(cells: tuple[str, ...]) -> str:
        first, *rest = zip(cells, widths, strict=True)
        return "  ".join([first[0].ljust(first[1]), *(c.rjust(w) for c, w in rest)])

    lines = [line(headers), "  ".join("-" * w for w in widths), *(line(row) for row in rows)]
    return "\n".join(lines)


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=200, help="timed control steps per repeat")
    parser.add_argument("--repeats", type=int, default=3, help="repeats; figures are medians")
    parser.add_argument("--scene", default="scenario_1", help="shipped scene name or TOML path")
    parser.add_argument(
        "--lidar", default="hdl32", help=f"LiDAR preset, one of {sorted(LIDAR_PRESETS)}"
    )
    parser.add_argument(
        "--vehicles",
        default=",".join(DEFAULT_VEHICLES),
        help="comma-separated vehicle names or TOML paths",
    )
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this file")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    if args.lidar not in LIDAR_PRESETS:
        parser.error(f"unknown --lidar {args.lidar!r}; valid presets are {sorted(LIDAR_PRESETS)}")
    args.vehicles = [v.strip() for v in args.vehicles.split(",") if v.strip()]
    if not args.vehicles:
        parser.error(f"--vehicles is empty; valid vehicles are {vehicle_names()}")
    for v in args.vehicles:
        try:
            load_vehicle(v)
        except ValueError as e:
            parser.error(f"--vehicles: {e}")
    try:
        args.scene_spec, args.terrain, args.scene_arg = fixed_scene(args.scene)
    except ValueError as e:
        parser.error(f"--scene: {e}")
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    actions = make_actions(args.steps)
    progress = Progress(len(args.vehicles) * args.repeats * len(MODES))
    results = {
        v: summarize(
            bench_vehicle(
                v, args.terrain, args.scene_arg, args.lidar, actions, args.repeats, progress
            ),
            args.steps,
        )
        for v in args.vehicles
    }
    spec: SceneSpec = args.scene_spec
    print(
        f"\nScaTE-Gym {scate_gym.__version__}, scene {args.scene}, {args.steps} steps x "
        f"{args.repeats} repeats (medians), control steps per second"
    )
    print(format_table(results, args.lidar))
    print(
        "overhead x = World.step time / raw stepSimulation time per control step; reset s = "
        f"median env reset ({args.lidar}), build s = first reset incl. world construction"
    )
    if args.json is not None:
        lidar_cfg = LIDAR_PRESETS[args.lidar]
        data = {
            **run_header(argv),
            "config": {
                "env_id": ENV_ID,
                "steps": args.steps,
                "repeats": args.repeats,
                "scene": args.scene,
                "layout_seed": spec.layout_seed,
                "terrain_seed": args.terrain.seed,
                "lidar": args.lidar,
                "lidar_rays": lidar_cfg.num_rays,
                "vehicles": args.vehicles,
                "action_seed": ACTION_SEED,
                "throttle": THROTTLE,
                "steer_amplitude": STEER_AMPLITUDE,
                "steer_period_steps": STEER_PERIOD_STEPS,
                "steer_noise": STEER_NOISE,
                "physics_hz": WorldConfig().physics_hz,
                "control_hz": WorldConfig().control_hz,
                "substeps": WorldConfig().physics_hz // WorldConfig().control_hz,
                "modes": list(MODES),
            },
            "results": results,
        }
        atomic_write_json(args.json, data)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
