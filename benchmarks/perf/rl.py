"""RL training throughput (env steps per second) with 1 and N vectorised envs, to size a run.

Run (with the package and the ``rl`` extra installed)::

    python benchmarks/perf/rl.py [--algo ppo] [--n-envs 1,N] [--rollouts 2] [--repeats 2] \
        [--n-steps 128] [--vehicle compact_car] [--scene scenario_1] [--lidar hdl32] \
        [--update-threads 0] [--json FILE]

For each env count it builds the training vector env of ``scate_model.rl.train`` (the same
``SubprocVecEnv``, BEV observation and learner settings that ``scate-rl train`` uses, on one
fixed scene), lets the learner run one untimed warm-up rollout, then times ``--repeats`` blocks
of ``--rollouts`` PPO rollouts + updates each (SAC: the same number of env steps) and reports,
as medians over the blocks:

- ``train_steps_per_s``: env steps per second of ``model.learn`` (rollouts and updates): the
  figure to divide a step budget by;
- ``rollout_steps_per_s``: env steps per second while collecting (PPO; env stepping plus the
  policy's forward passes);
- ``update_s``: PPO update time per rollout [s];
- ``startup_s``: vector env construction and first reset (worker processes, world builds) [s].

``speedup`` is ``train_steps_per_s`` over that of the first (smallest) env count, measured in
the same run. Periodic evaluation, checkpoints and CSV logging are not included (see
``eval_every_steps`` / ``eval_episodes`` of ``TrainConfig`` to estimate their share).
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import scate_gym
from scate_gym.io import atomic_write_json
from scate_gym.lidar import LIDAR_PRESETS
from scate_gym.provenance import run_header
from scate_gym.terrain import load_scene
from scate_gym.vehicle import load_vehicle

SEED = 0


def bench(config: Any, rollouts: int, repeats: int) -> dict[str, Any]:
    """Timings of one env count (see the module docstring)."""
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
            if config.algo == "ppo":
                torch.set_num_threads(update_threads)
            phases.append(("update", time.perf_counter()))

        def _on_step(self) -> bool:
            return True

    n = venv.num_envs
    per_block = rollouts * config.n_steps * n
    try:
        torch.set_num_threads(config.torch_threads)
        model = _build_model(config, venv, SEED)
        model.learn(config.n_steps * n, callback=Clock())  # warm-up: one rollout + update
        blocks = []
        for _ in range(repeats):
            phases.clear()
            start_steps = model.num_timesteps
            t = time.perf_counter()
            model.learn(per_block, callback=Clock(), reset_num_timesteps=False)
            wall = time.perf_counter() - t
            phases.append(("end", t + wall))
            rollout = sum(b[1] - a[1] for a, b in itertools.pairwise(phases) if a[0] == "rollout")
            update = sum(b[1] - a[1] for a, b in itertools.pairwise(phases) if a[0] == "update")
            steps = model.num_timesteps - start_steps
            blocks.append(
                {
                    "steps": steps,
                    "wall_s": wall,
                    "rollout_s": rollout,
                    "update_s_per_rollout": update / max(1, rollouts),
                }
            )
    finally:
        venv.close()
        torch.set_num_threads(threads_before)
    return {
        "n_envs": n,
        "steps_per_block": per_block,
        "train_steps_per_s": statistics.median(b["steps"] / b["wall_s"] for b in blocks),
        "rollout_steps_per_s": statistics.median(b["steps"] / b["rollout_s"] for b in blocks),
        "update_s": statistics.median(b["update_s_per_rollout"] for b in blocks),
        "startup_s": startup,
        "blocks": blocks,
    }


def format_table(results: list[dict[str, Any]]) -> str:
    """The human-readable table."""
    headers = ("envs", "train steps/s", "rollout steps/s", "update s", "startup s", "speedup")
    base = results[0]["train_steps_per_s"]
    rows = [
        (
            str(r["n_envs"]),
            f"{r['train_steps_per_s']:.1f}",
            f"{r['rollout_steps_per_s']:.1f}",
            f"{r['update_s']:.2f}",
            f"{r['startup_s']:.1f}",
            f"{r['train_steps_per_s'] / base:.2f}",
        )
        for r in results
    ]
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
    parser.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    parser.add_argument(
        "--n-envs",
        default=",".join(sorted({"1", str(cores)}, key=int)),
        help=f"comma-separated env counts (default 1,{cores} = 1 and the CPU count)",
    )
    parser.add_argument("--rollouts", type=int, default=2, help="timed rollouts per block")
    parser.add_argument("--repeats", type=int, default=2, help="timed blocks; figures are medians")
    parser.add_argument("--n-steps", type=int, default=128, help="rollout length per env")
    parser.add_argument("--vehicle", default="compact_car", help="vehicle name or TOML path")
    parser.add_argument("--scene", default="scenario_1", help="scene name or TOML path")
    parser.add_argument(
        "--lidar", default="hdl32", help=f"LiDAR preset, one of {sorted(LIDAR_PRESETS)}"
    )
    parser.add_argument("--vec-env", choices=("subproc", "dummy"), default="subproc")
    parser.add_argument(
        "--update-threads",
        type=int,
        default=0,
        help="torch threads of the PPO updates (0 = one per core, the TrainConfig default)",
    )
    parser.add_argument(
        "--extra-channels",
        default="",
        help="extra BEV channels by import string, e.g. "
        "scate_model.rl.scate_channels:scate_channels (rl_ppo_scate's; default: none)",
    )
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this file")
    args = parser.parse_args(argv)
    try:
        args.n_envs = sorted({int(v) for v in args.n_envs.split(",") if v.strip()})
    except ValueError:
        parser.error(f"--n-envs must be comma-separated integers, got {args.n_envs!r}")
    if not args.n_envs or min(args.n_envs) < 1:
        parser.error(f"--n-envs must list counts >= 1, got {args.n_envs}")
    for name in ("rollouts", "repeats", "n_steps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.lidar not in LIDAR_PRESETS:
        parser.error(f"unknown --lidar {args.lidar!r}; valid presets are {sorted(LIDAR_PRESETS)}")
    try:
        load_vehicle(args.vehicle)
        load_scene(args.scene)
    except ValueError as e:
        parser.error(str(e))
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    from scate_model.rl.train import make_train_config

    results = []
    configs = {}
    for k, n in enumerate(args.n_envs):
        config = make_train_config(
            algo=args.algo,
            vehicle=args.vehicle,
            scenes=[args.scene],
            lidar=args.lidar,
            n_envs=n,
            n_steps=args.n_steps,
            batch_size=min(256, args.n_steps * n),
            learning_starts=0,
            buffer_size=10_000,
            vec_env=args.vec_env,
            update_threads=args.update_threads,
            extra_channels=args.extra_channels,
        )
        configs[n] = config.as_dict()
        t = time.perf_counter()
        results.append(bench(config, args.rollouts, args.repeats))
        sys.stderr.write(
            f"[{k + 1}/{len(args.n_envs)}] {n} env(s): {time.perf_counter() - t:.1f} s\n"
        )
    print(
        f"\nScaTE-Gym {scate_gym.__version__} RL training throughput: {args.algo}, "
        f"{args.vehicle} on {args.scene}, LiDAR {args.lidar}, {args.vec_env} vec env, "
        f"{args.rollouts} rollouts x {args.n_steps} steps/env per block, {args.repeats} blocks "
        f"(medians), {os.cpu_count()} CPUs"
        + (f", extra channels {args.extra_channels}" if args.extra_channels else "")
    )
    print(format_table(results))
    print(
        "train steps/s = env steps per second of model.learn (rollouts + updates): divide a "
        "step budget by it; speedup vs the first row, same run"
    )
    if args.json is not None:
        data = {
            **run_header(argv, packages=("pybullet", "stable-baselines3", "torch")),
            "config": {
                "algo": args.algo,
                "n_envs": args.n_envs,
                "rollouts": args.rollouts,
                "repeats": args.repeats,
                "n_steps": args.n_steps,
                "vehicle": args.vehicle,
                "scene": args.scene,
                "lidar": args.lidar,
                "vec_env": args.vec_env,
                "update_threads": args.update_threads,
                "extra_channels": args.extra_channels,
                "seed": SEED,
                "train_configs": configs,
            },
            "results": results,
        }
        atomic_write_json(args.json, data)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
