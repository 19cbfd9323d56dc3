"""RL training throughput (env steps per second, PPO updates included) of the fast training env
against today's configuration and against the physics alone, per vehicle, in one run.

Run (with the package and the ``rl`` extra installed)::

    python benchmarks/perf/rl.py [--vehicles compact_car,suv,offroad_6x6] [--scene random] \
        [--configs baseline,fast[,fast_scate]] [--n-envs N] [--rollouts 3] [--n-steps 256] \
        [--physics-steps 300] [--extra-channels ''] [--json FILE]

Per vehicle it measures, on the same cores and close together in time:

- ``physics``: ``World.step`` alone in one process per env (``--n-envs``, default one per core),
  all at once, on a train-split terrain of the scene: the summed control steps per second, the
  rate the physics alone allows; measured right before each config, so that each ratio
  compares runs made close together in time;
- per config (``--configs``): the training vector env of ``scate_model.rl.train`` (the same
  ``SubprocVecEnv``, BEV observation and PPO learner ``scate-rl train`` uses, on the scene),
  untimed warm-up rollouts + updates until every env has filled its terrain pool and started
  one more episode (at most 6), then ``--rollouts`` PPO rollouts + updates timed as one block;
  ``train_steps_per_s`` is env steps over that wall time (resets, LiDAR, BEV, policy, IPC and
  updates all included). The configs:

  - ``baseline``: today's settings (``terrain_pool = 0``: a terrain generated and built at every
    reset; ``bev.scan_every = 1``: a LiDAR scan every step);
  - ``fast``: ``rl_ppo_1m``'s settings (``terrain_pool = 3``, refreshed every 20 episodes;
    ``bev.scan_every = 5``);
  - ``fast_scate``: ``rl_ppo_scate_1m``'s, ``fast`` plus the ScaTE cost channels (with the
    per-terrain prediction cache of training); ``over_fast`` is its time per step over
    ``fast``'s (target <= 1.5).

``over_physics`` = ``train_steps_per_s`` / ``physics`` (target >= 0.7 for ``fast``) and
``over_baseline`` = ``train_steps_per_s`` / the baseline's, both from the same run. Other load
on the machine moves every figure (the JSON records the 1-minute load average during each
timed block): read the ratios, not the absolute rates.
"""

from __future__ import annotations

import argparse
import itertools
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import scate_gym
from scate_gym.io import atomic_write_json
from scate_gym.lidar import LIDAR_PRESETS
from scate_gym.provenance import run_header
from scate_gym.terrain import load_scene
from scate_gym.vehicle import load_vehicle, vehicle_names

SEED = 0
CONFIGS: dict[str, dict[str, Any]] = {
    "baseline": {"terrain_pool": 0, "bev": {"scan_every": 1}},
    "fast": {"terrain_pool": 3, "terrain_refresh_episodes": 20, "bev": {"scan_every": 5}},
    "fast_scate": {
        "terrain_pool": 3,
        "terrain_refresh_episodes": 20,
        "bev": {"scan_every": 5},
        "extra_channels": "scate_model.rl.scate_channels:scate_channels",
    },
}
"""TrainConfig overrides of each benchmarked configuration."""
WARMUP_ROLLOUTS = 6
"""Most untimed warm-up rollouts per config."""


def _physics_worker(vehicle: str, scene: str, terrain_seed: int, steps: int, queue: Any) -> None:
    """One process: ``World.step`` ``steps`` times (untimed world build); puts steps/s."""
    import numba

    numba.set_num_threads(1)
    from scate_gym.terrain import generate
    from scate_gym.world import World

    terrain = generate(load_scene(scene), terrain_seed)
    world = World(terrain, load_vehicle(vehicle))
    rng = np.random.default_rng(terrain_seed)
    actions = np.column_stack([np.full(steps, 0.6), rng.uniform(-0.5, 0.5, steps)])
    world.reset_vehicle(terrain.start)
    queue.put(("ready", 0.0))
    total = 0.0
    for action in actions:
        t0 = time.perf_counter()
        state = world.step(action)
        total += time.perf_counter() - t0
        x, y = state.position_m[:2]
        if not (state.is_finite() and bool(terrain.in_bounds(x, y, 1.0))):
            world.reset_vehicle(terrain.start)
    world.close()
    queue.put(("rate", steps / total))


def physics_rate(vehicle: str, scene: str, n_procs: int, steps: int) -> dict[str, Any]:
    """Summed ``World.step`` rate of ``n_procs`` concurrent processes [control steps/s]."""
    spec = load_scene(scene)
    lo = spec.train_seeds[0] if spec.layout_seed is None else spec.layout_seed
    ctx = mp.get_context("forkserver")
    queue = ctx.Queue()
    procs = [
        ctx.Process(target=_physics_worker, args=(vehicle, scene, lo + i, steps, queue))
        for i in range(n_procs)
    ]
    for proc in procs:
        proc.start()
    rates = [v for kind, v in (queue.get() for _ in range(2 * n_procs)) if kind == "rate"]
    for proc in procs:
        proc.join()
    return {"steps_per_s": float(sum(rates)), "per_process": rates, "steps": steps}


def bench(config: Any, rollouts: int) -> dict[str, Any]:
    """Training throughput of one config (see the module docstring)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from scate_model.rl.train import _build_model, make_vec_env

    threads_before = torch.get_num_threads()
    update_threads = config.update_threads or os.cpu_count() or 1
    t0 = time.perf_counter()
    venv = make_vec_env(config)
    venv.seed(SEED)
    venv.reset()
    startup = time.perf_counter() - t0
    phases: list[tuple[str, float]] = []

    class Clock(BaseCallback):
        def _on_rollout_start(self) -> None:
            torch.set_num_threads(config.torch_threads)
            phases.append(("rollout", time.perf_counter()))

        def _on_rollout_end(self) -> None:
            torch.set_num_threads(update_threads)
            phases.append(("update", time.perf_counter()))

        def _on_step(self) -> bool:
            return True

    n = venv.num_envs
    try:
        torch.set_num_threads(config.torch_threads)
        model = _build_model(config, venv, SEED)
        # warm-up: rollouts + updates until every env has started the episode after its pool
        # filled (the steady state a long run is in), at most WARMUP_ROLLOUTS
        fill = n * (max(1, config.terrain_pool) + 1)
        model.learn(config.n_steps * n, callback=Clock())
        warmup = 1
        while venv.episode_count < fill and warmup < WARMUP_ROLLOUTS:
            model.learn(config.n_steps * n, callback=Clock(), reset_num_timesteps=False)
            warmup += 1
        phases.clear()
        episodes0 = venv.episode_count
        load0 = os.getloadavg()[0]
        start_steps = model.num_timesteps
        t = time.perf_counter()
        model.learn(rollouts * config.n_steps * n, callback=Clock(), reset_num_timesteps=False)
        wall = time.perf_counter() - t
        phases.append(("end", t + wall))
        pairs = list(itertools.pairwise(phases))
        rollout = sum(b[1] - a[1] for a, b in pairs if a[0] == "rollout")
        update = sum(b[1] - a[1] for a, b in pairs if a[0] == "update")
        steps = model.num_timesteps - start_steps
        episodes = venv.episode_count - episodes0
        load = (load0 + os.getloadavg()[0]) / 2.0
    finally:
        venv.close()
        torch.set_num_threads(threads_before)
    return {
        "n_envs": n,
        "steps": steps,
        "wall_s": wall,
        "train_steps_per_s": steps / wall,
        "rollout_steps_per_s": steps / rollout,
        "update_s_per_rollout": update / rollouts,
        "startup_s": startup,
        "warmup_rollouts": warmup,
        "episodes_timed": episodes,
        "load_average_1min": load,
    }


def format_table(results: dict[str, dict[str, Any]]) -> str:
    """The human-readable table: one row per vehicle and config."""
    headers = (
        "vehicle",
        "config",
        "train steps/s",
        "rollout steps/s",
        "update s",
        "physics steps/s",
        "over physics",
        "over baseline",
    )
    rows = []
    for vehicle, r in results.items():
        for name, c in r["configs"].items():
            rows.append(
                (
                    vehicle,
                    name,
                    f"{c['train_steps_per_s']:.1f}",
                    f"{c['rollout_steps_per_s']:.1f}",
                    f"{c['update_s_per_rollout']:.2f}",
                    f"{c['physics_steps_per_s']:.1f}",
                    f"{c['over_physics']:.2f}",
                    "-" if c.get("over_baseline") is None else f"{c['over_baseline']:.2f}",
                )
            )
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(headers)]
    lines = [
        "  ".join(h.rjust(w) for h, w in zip(headers, widths, strict=True)),
        "  ".join("-" * w for w in widths),
        *("  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in rows),
    ]
    return "\n".join(lines)


def parse_args(argv: list[str]) -> argparse.Namespace:
    cores = os.cpu_count() or 1
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--vehicles", default="compact_car,suv,offroad_6x6", help="comma-separated vehicles"
    )
    parser.add_argument("--scene", default="random", help="training scene name or TOML path")
    parser.add_argument(
        "--configs",
        default="baseline,fast",
        help=f"comma-separated configs, of {list(CONFIGS)} (baseline first for over_baseline)",
    )
    parser.add_argument(
        "--n-envs", type=int, default=cores, help=f"envs = physics processes (default {cores})"
    )
    parser.add_argument("--rollouts", type=int, default=3, help="timed rollouts per config")
    parser.add_argument("--n-steps", type=int, default=256, help="rollout length per env")
    parser.add_argument(
        "--physics-steps", type=int, default=300, help="World.step calls per physics process"
    )
    parser.add_argument(
        "--lidar", default="hdl32", help=f"LiDAR preset, one of {sorted(LIDAR_PRESETS)}"
    )
    parser.add_argument(
        "--extra-channels",
        default="",
        help="extra BEV channels by import string, e.g. "
        "scate_model.rl.scate_channels:scate_channels (rl_ppo_scate's; default: none)",
    )
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this file")
    args = parser.parse_args(argv)
    args.vehicles = [v.strip() for v in args.vehicles.split(",") if v.strip()]
    args.configs = [c.strip() for c in args.configs.split(",") if c.strip()]
    unknown = [c for c in args.configs if c not in CONFIGS]
    if unknown or not args.configs:
        parser.error(f"--configs: unknown {unknown}; valid configs are {list(CONFIGS)}")
    if not args.vehicles:
        parser.error(f"--vehicles is empty; valid vehicles are {vehicle_names()}")
    for name in ("n_envs", "rollouts", "n_steps", "physics_steps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.lidar not in LIDAR_PRESETS:
        parser.error(f"unknown --lidar {args.lidar!r}; valid presets are {sorted(LIDAR_PRESETS)}")
    try:
        for v in args.vehicles:
            load_vehicle(v)
        load_scene(args.scene)
    except ValueError as e:
        parser.error(str(e))
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    from scate_model.rl.train import make_train_config

    results: dict[str, dict[str, Any]] = {}
    train_configs: dict[str, dict[str, Any]] = {}
    t_all = time.perf_counter()
    for vehicle in args.vehicles:
        configs: dict[str, dict[str, Any]] = {}
        physics_runs = []
        for name in args.configs:
            t = time.perf_counter()
            physics = physics_rate(vehicle, args.scene, args.n_envs, args.physics_steps)
            physics_runs.append(physics["steps_per_s"])
            sys.stderr.write(
                f"{vehicle} physics: {physics['steps_per_s']:.1f} steps/s "
                f"({time.perf_counter() - t:.0f} s)\n"
            )
            overrides = {"extra_channels": args.extra_channels, **CONFIGS[name]}
            config = make_train_config(
                vehicle=vehicle,
                scenes=[args.scene],
                lidar=args.lidar,
                n_envs=args.n_envs,
                n_steps=args.n_steps,
                batch_size=min(256, args.n_steps * args.n_envs),
                update_threads=args.n_envs,
                **overrides,
            )
            train_configs[name] = config.as_dict()
            t = time.perf_counter()
            r = bench(config, args.rollouts)
            r["physics_steps_per_s"] = physics["steps_per_s"]
            r["over_physics"] = r["train_steps_per_s"] / physics["steps_per_s"]
            configs[name] = r
            sys.stderr.write(
                f"{vehicle} {name}: {r['train_steps_per_s']:.1f} steps/s "
                f"({time.perf_counter() - t:.0f} s)\n"
            )
        if "baseline" in configs:
            base = configs["baseline"]["train_steps_per_s"]
            for r in configs.values():
                r["over_baseline"] = r["train_steps_per_s"] / base
        if "fast" in configs and "fast_scate" in configs:
            fast = configs["fast"]["train_steps_per_s"]
            configs["fast_scate"]["over_fast"] = fast / configs["fast_scate"]["train_steps_per_s"]
        results[vehicle] = {"physics_steps_per_s": physics_runs, "configs": configs}
    print(
        f"\nScaTE-Gym {scate_gym.__version__} RL training throughput: PPO, scene {args.scene}, "
        f"LiDAR {args.lidar}, {args.n_envs} envs, {args.rollouts} rollouts x {args.n_steps} "
        f"steps/env timed, {os.cpu_count()} CPUs, {time.perf_counter() - t_all:.0f} s"
        + (f", extra channels {args.extra_channels}" if args.extra_channels else "")
    )
    print(format_table(results))
    print(
        "over physics = train steps/s / World.step steps/s of one process per env, same run "
        "(target >= 0.7); over baseline = against today's config, same run"
    )
    for vehicle, r in results.items():
        if "over_fast" in r["configs"].get("fast_scate", {}):
            print(
                f"{vehicle}: fast_scate time per step / fast's = "
                f"{r['configs']['fast_scate']['over_fast']:.2f} (target <= 1.5)"
            )
    if args.json is not None:
        data = {
            **run_header(argv, packages=("pybullet", "stable-baselines3", "torch")),
            "config": {
                "vehicles": args.vehicles,
                "scene": args.scene,
                "configs": {name: CONFIGS[name] for name in args.configs},
                "n_envs": args.n_envs,
                "rollouts": args.rollouts,
                "n_steps": args.n_steps,
                "physics_steps": args.physics_steps,
                "lidar": args.lidar,
                "extra_channels": args.extra_channels,
                "seed": SEED,
                "train_configs": train_configs,
            },
            "results": results,
        }
        atomic_write_json(args.json, data)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
