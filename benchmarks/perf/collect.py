"""PU data collection throughput: simulated seconds per wall second and LiDAR points per second.

Run (with the package installed)::

    python benchmarks/perf/collect.py [--scene train] [--vehicles compact_car,suv,offroad_6x6] \
        [--lidar os128] [--duration-s 20] [--json FILE]

Per vehicle, one collection run (world build, explorer driving, scans fused at 2 Hz) on the
scene; the world build is timed apart. Points per second counts LiDAR returns fused into the map
per wall second. The peer in the same run is the physics-and-explorer rate with scans disabled
(``scan_hz`` is set so low that no scan is taken after the first), which shows what the sensor
costs.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import scate_gym
from scate_gym.collect.runner import RunConfig, collect_run
from scate_gym.io import atomic_write_json
from scate_gym.lidar import make_lidar_config
from scate_gym.provenance import run_header
from scate_gym.terrain import generate, load_scene
from scate_gym.vehicle import load_vehicle


def measure(vehicle: str, scene: str, lidar: str, duration_s: float, scan_hz: float) -> dict:
    spec = load_scene(scene)
    terrain = generate(spec, spec.layout_seed if spec.layout_seed is not None else 0)
    config = RunConfig(duration_s=duration_s, scan_hz=scan_hz)
    t0 = time.perf_counter()
    run = collect_run(
        terrain,
        load_vehicle(vehicle),
        make_lidar_config(lidar),
        config,
        np.random.SeedSequence([0, 0]),
        start_at_scene_start=True,
    )
    wall = time.perf_counter() - t0
    return {
        "wall_s": wall,
        "sim_s": run.sim_time_s,
        "sim_per_wall": run.sim_time_s / wall,
        "fused_points": int(run.voxels.counts.sum()),
        "points_per_s": float(run.voxels.counts.sum()) / wall,
        "voxels": len(run.voxels),
        "events": run.events,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="train")
    ap.add_argument("--vehicles", default="compact_car,suv,offroad_6x6")
    ap.add_argument("--lidar", default="os128")
    ap.add_argument("--duration-s", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    results: dict[str, Any] = {}
    for vehicle in args.vehicles.split(","):
        with_scans = measure(vehicle, args.scene, args.lidar, args.duration_s, 2.0)
        no_scans = measure(vehicle, args.scene, args.lidar, args.duration_s, 1.0 / 3600.0)
        results[vehicle] = {
            "with_scans": with_scans,
            "physics_only": no_scans,
            "sensor_share": 1.0 - no_scans["wall_s"] / with_scans["wall_s"]
            if with_scans["wall_s"] > no_scans["wall_s"]
            else 0.0,
        }
    print(f"scate-gym {scate_gym.__version__}, scene {args.scene}, LiDAR {args.lidar} at 2 Hz, "
          f"{args.duration_s:.0f} sim s per vehicle (world build included)")  # fmt: skip
    print(f"{'vehicle':<12} {'sim s/wall s':>12} {'points/s':>10} {'no-scan sim s/wall s':>21}")
    for vehicle, r in results.items():
        w, n = r["with_scans"], r["physics_only"]
        print(f"{vehicle:<12} {w['sim_per_wall']:>12.2f} {w['points_per_s']:>10.0f} "
              f"{n['sim_per_wall']:>21.2f}")  # fmt: skip
    if args.json:
        payload = {
            **run_header(sys.argv[1:] if argv is None else argv),
            "config": vars(args) | {"json": str(args.json)},
            "results": results,
        }
        atomic_write_json(args.json, payload)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
