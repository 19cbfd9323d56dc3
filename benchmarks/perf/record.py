"""Cost of recording episodes to Rerun: time per env step with and without recording, file size.

Run (with the package and its ``viz`` extra installed, ``pip install -e ".[viz]"``)::

    python benchmarks/perf/record.py [--steps 200] [--repeats 1] [--lidar hdl32|os128|...] \
        [--scene scenario_1] [--vehicle compact_car] [--with-debug] \
        [--lidar-max-points 20000] [--lidar-every-k 1] [--json FILE]

Two envs of the same vehicle, scene and LiDAR take the same seeded action sequence (throttle 0.5
and a slow sinusoidal steer, as ``env_step.py``) from the same reset seed, so they drive the same
trajectory; one of them is recorded by an :class:`~scate_gym.recording.EpisodeRecorder`
(``log_agent`` + ``env.step`` + ``log_step``, as ``scate-drive --record`` does). The two take
turns of ``--chunk`` steps (the order alternating), so that load from other processes falls on
both alike. When an episode ends (untimed reset), the next seed is the same for both and the
recorder starts a new file. With ``--with-debug`` every step also logs a made-up SMPPI debug dict
(256 rollouts x 30 steps, a 40 x 40 cost map, per-point scores, two costs).

Figures (medians over repeats):

- ``plain_ms`` / ``record_ms``: wall time per step of the step loop without and with recording;
  ``overhead_pct`` = record / plain - 1 [%];
- ``cpu_pct``: the same ratio of process CPU time (all threads: PyBullet's ray casting and the
  recorder's background writer; writer work that spills into the next plain turn is counted
  there, so this is a slight underestimate);
- ``log_ms``: time per step in the recorder's calls alone (the direct cost);
- ``all_in_pct``: ``overhead_pct`` with the recorder's per-episode costs added (opening the file
  and logging the static scene; the final flush on close);
- ``kib_per_step``: size of the written ``.rrd`` files over the steps recorded, less the static
  scene (terrain meshes, obstacles, vehicle), which is ``static_kib`` per file [KiB].
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from env_step import (
    ACTION_SEED,
    Progress,
    fixed_scene,
    make_actions,
)

import scate_gym
from scate_gym.io import atomic_write_json
from scate_gym.lidar import LIDAR_PRESETS
from scate_gym.provenance import package_version, run_header
from scate_gym.recording import EpisodeRecorder, RecorderConfig, require_rerun
from scate_gym.vehicle import load_vehicle

ENV_ID = "ScaTE-OffRoad-v0"
MODES = ("plain", "record")


def fake_debug(info: dict[str, Any], num_rays: int, rng: np.random.Generator) -> dict[str, Any]:
    """An SMPPI-sized debug dict around the vehicle (world frame)."""
    xy = np.asarray(info["position_m"])[:2]
    rollouts = xy + np.cumsum(rng.normal(0.0, 0.2, (256, 30, 2)), axis=1)
    return {
        "point_scores": rng.random(num_rays),
        "costmap": {"values": rng.random((40, 40)), "origin_m": xy - 10.0, "cell_size_m": 0.5},
        "rollouts": rollouts,
        "rollout_costs": rng.random(256),
        "plan": rollouts[0],
        "costs": {"uncertainty": 0.5, "stabilizing": 0.25},
    }


class Runner:
    """Steps one env through ``actions`` a chunk at a time; records to ``out_dir`` when given.

    Accumulates the wall time [s] and the process CPU time [s] (every thread: PyBullet's ray
    casting threads and the recorder's background writer included) of the step loop, the time in
    the recorder's calls, and per-episode open/close times.
    """

    def __init__(
        self,
        env: gym.Env,
        actions: np.ndarray,
        seed: int,
        out_dir: Path | None,
        config: RecorderConfig,
        with_debug: bool,
    ) -> None:
        self.env, self.actions, self.seed = env, actions, seed
        self.out_dir, self.config, self.with_debug = out_dir, config, with_debug
        base = env.unwrapped
        self.num_rays = base.lidar_config.num_rays if base.lidar_config is not None else 0
        self.rng = np.random.default_rng(seed)
        self.k = 0
        self.episode = 0
        self.t = {"step_s": 0.0, "cpu_s": 0.0, "log_s": 0.0, "open_s": 0.0, "close_s": 0.0}
        self.files: list[Path] = []
        self.obs, self.info = env.reset(seed=seed)
        self.recorder = self._start()

    @property
    def done(self) -> bool:
        return self.k >= len(self.actions)

    def _start(self) -> EpisodeRecorder | None:
        if self.out_dir is None:
            return None
        t0 = time.perf_counter()
        base = self.env.unwrapped
        path = self.out_dir / f"ep{self.episode:03d}.rrd"
        rec = EpisodeRecorder(path, base.terrain, base.vehicle, config=self.config)
        rec.log_reset(self.obs, self.info)
        self.t["open_s"] += time.perf_counter() - t0
        return rec

    def _finish(self) -> None:
        if self.recorder is not None:
            t0 = time.perf_counter()
            self.files.append(self.recorder.close())
            self.t["close_s"] += time.perf_counter() - t0
            self.recorder = None

    def advance(self, n: int) -> None:
        """Take the next ``n`` actions (fewer at the end); resets (untimed) on episode end."""
        t, rec = self.t, self.recorder
        for action in self.actions[self.k : self.k + n]:
            debug = fake_debug(self.info, self.num_rays, self.rng) if self.with_debug else None
            c0 = time.process_time()
            t0 = time.perf_counter()
            if rec is not None:
                rec.log_agent(action=action, agent_debug=debug)
            t1 = time.perf_counter()
            self.obs, reward, terminated, truncated, self.info = self.env.step(action)
            t2 = time.perf_counter()
            if rec is not None:
                rec.log_step(self.obs, self.info, reward=reward)
            t3 = time.perf_counter()
            t["cpu_s"] += time.process_time() - c0
            t["step_s"] += t3 - t0
            t["log_s"] += (t1 - t0) + (t3 - t2)
            self.k += 1
            if terminated or truncated:
                self._finish()
                self.episode += 1
                self.obs, self.info = self.env.reset(seed=self.seed + 1000 * self.episode)
                rec = self.recorder = self._start()
        if self.done:
            self._finish()

    def result(self) -> dict[str, Any]:
        return {
            **self.t,
            "episodes": self.episode + 1,
            "bytes": sum(f.stat().st_size for f in self.files),
        }


def static_bytes(env: gym.Env, out_dir: Path, config: RecorderConfig) -> int:
    """Size of a file holding the static scene only (terrain, obstacles, vehicle) [bytes]."""
    env.reset(seed=ACTION_SEED)
    base = env.unwrapped
    path = out_dir / "static.rrd"
    EpisodeRecorder(path, base.terrain, base.vehicle, config=config).close()
    return path.stat().st_size


def format_table(r: dict[str, Any]) -> str:
    headers = (
        "lidar",
        "steps",
        "plain ms",
        "record ms",
        "log ms",
        "overhead",
        "CPU",
        "all-in",
        "KiB/step",
        "static KiB",
    )
    row = (
        r["lidar"],
        str(r["steps"]),
        f"{r['plain_ms']:.1f}",
        f"{r['record_ms']:.1f}",
        f"{r['log_ms']:.2f}",
        f"{r['overhead_pct']:+.1f} %",
        f"{r['cpu_overhead_pct']:+.1f} %",
        f"{r['all_in_pct']:+.1f} %",
        f"{r['kib_per_step']:.1f}",
        f"{r['static_kib']:.0f}",
    )
    widths = [max(len(h), len(c)) for h, c in zip(headers, row, strict=True)]

    def line(cells: tuple[str, ...]) -> str:
        return "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        )

    return "\n".join([line(headers), "  ".join("-" * w for w in widths), line(row)])


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=200, help="timed control steps per repeat")
    parser.add_argument("--repeats", type=int, default=1, help="repeats; figures are medians")
    parser.add_argument("--scene", default="scenario_1", help="shipped scene name or TOML path")
    parser.add_argument("--vehicle", default="compact_car", help="vehicle name or TOML path")
    parser.add_argument(
        "--lidar", default="hdl32", help=f"LiDAR preset, one of {sorted(LIDAR_PRESETS)}"
    )
    parser.add_argument(
        "--chunk", type=int, default=10, help="steps per turn; the two modes alternate turns"
    )
    parser.add_argument("--with-debug", action="store_true", help="also log an SMPPI debug dict")
    default = RecorderConfig()
    parser.add_argument(
        "--lidar-max-points",
        type=int,
        default=default.lidar_max_points,
        help="RecorderConfig.lidar_max_points; 0 = every point",
    )
    parser.add_argument("--lidar-every-k", type=int, default=default.lidar_every_k)
    parser.add_argument("--terrain-cell-m", type=float, default=default.terrain_cell_m)
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this file")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    if args.chunk < 1:
        parser.error(f"--chunk must be >= 1, got {args.chunk}")
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    if args.lidar not in LIDAR_PRESETS:
        parser.error(f"unknown --lidar {args.lidar!r}; valid presets are {sorted(LIDAR_PRESETS)}")
    try:
        load_vehicle(args.vehicle)
        args.scene_spec, args.terrain, args.scene_arg = fixed_scene(args.scene)
        args.config = RecorderConfig(
            lidar_max_points=args.lidar_max_points or None,
            lidar_every_k=args.lidar_every_k,
            terrain_cell_m=args.terrain_cell_m,
        )
    except ValueError as e:
        parser.error(str(e))
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    require_rerun()
    actions = make_actions(args.steps)
    # No time limit inside the run: episodes end only by the vehicle's doing.
    time_limit_s = args.steps / 10.0 + 10.0
    envs = {
        mode: gym.make(
            ENV_ID,
            vehicle=args.vehicle,
            scene=args.scene_arg,
            lidar=args.lidar,
            time_limit_s=time_limit_s,
        )
        for mode in MODES
    }
    samples: dict[str, list[dict[str, Any]]] = {m: [] for m in MODES}
    progress = Progress(args.repeats)
    try:
        with tempfile.TemporaryDirectory(prefix="scate_record_") as tmp:
            out = Path(tmp)
            for env in envs.values():
                env.reset(seed=ACTION_SEED)  # build the worlds untimed
            static = static_bytes(envs["record"], out, args.config)
            for r in range(args.repeats):
                rec_dir = out / f"r{r}"
                rec_dir.mkdir()
                runners = {
                    mode: Runner(
                        envs[mode],
                        actions,
                        ACTION_SEED + r,
                        rec_dir if mode == "record" else None,
                        args.config,
                        args.with_debug,
                    )
                    for mode in MODES
                }
                chunk = 0
                while not runners["plain"].done:
                    for mode in MODES if chunk % 2 == 0 else MODES[::-1]:
                        runners[mode].advance(args.chunk)
                    chunk += 1
                for mode in MODES:
                    samples[mode].append(runners[mode].result())
                progress.tick(f"repeat {r + 1}/{args.repeats}")
    finally:
        for env in envs.values():
            env.close()
    n = args.steps
    plain, record = samples["plain"], samples["record"]
    ratios = [b["step_s"] / a["step_s"] for a, b in zip(plain, record, strict=True)]
    cpu_ratios = [b["cpu_s"] / a["cpu_s"] for a, b in zip(plain, record, strict=True)]
    all_in = [
        (b["step_s"] + b["open_s"] + b["close_s"]) / a["step_s"]
        for a, b in zip(plain, record, strict=True)
    ]
    result = {
        "lidar": args.lidar,
        "lidar_rays": LIDAR_PRESETS[args.lidar].num_rays,
        "steps": n,
        "plain_ms": 1e3 * statistics.median(s["step_s"] for s in plain) / n,
        "record_ms": 1e3 * statistics.median(s["step_s"] for s in record) / n,
        "log_ms": 1e3 * statistics.median(s["log_s"] for s in record) / n,
        "overhead_pct": 100.0 * (statistics.median(ratios) - 1.0),
        "all_in_pct": 100.0 * (statistics.median(all_in) - 1.0),
        "cpu_overhead_pct": 100.0 * (statistics.median(cpu_ratios) - 1.0),
        "open_s": statistics.median(s["open_s"] for s in record),
        "close_s": statistics.median(s["close_s"] for s in record),
        "episodes": [s["episodes"] for s in record],
        "file_bytes": statistics.median(s["bytes"] for s in record),
        "kib_per_step": statistics.median(
            (s["bytes"] - s["episodes"] * static) / 1024 / n for s in record
        ),
        "static_kib": static / 1024,
        "per_repeat": samples,
    }
    print(
        f"\nScaTE-Gym {scate_gym.__version__}, rerun-sdk {package_version('rerun-sdk')}, "
        f"{args.vehicle} on {args.scene}, {n} steps x {args.repeats} repeats (medians)"
        f"{', with SMPPI debug' if args.with_debug else ''}"
    )
    print(format_table(result))
    print(
        "overhead = recorded / plain step-loop wall time - 1; CPU = the same for process CPU "
        "time;\nall-in adds opening (static scene) and closing the files; log ms = time in the "
        "recorder's calls per step; KiB/step excludes the static scene"
    )
    if args.json is not None:
        data = {
            **run_header(argv, ("rerun-sdk", "pybullet")),
            "config": {
                "env_id": ENV_ID,
                "steps": n,
                "repeats": args.repeats,
                "scene": args.scene,
                "vehicle": args.vehicle,
                "lidar": args.lidar,
                "with_debug": args.with_debug,
                "recorder": {
                    "lidar_max_points": args.config.lidar_max_points,
                    "lidar_every_k": args.config.lidar_every_k,
                    "terrain_cell_m": args.config.terrain_cell_m,
                },
                "action_seed": ACTION_SEED,
                "time_limit_s": time_limit_s,
                "chunk": args.chunk,
            },
            "results": result,
        }
        atomic_write_json(args.json, data)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
