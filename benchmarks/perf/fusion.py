"""What the navigator's fused local map costs and changes: single scans against fused ones.

Run (with the package installed)::

    python benchmarks/perf/fusion.py [--vehicles compact_car,offroad_6x6] [--scene scenario_1] \
        [--scans 1,4,8,16] [--json FILE]

Per vehicle, the env (hdl32, the benchmark's LiDAR) drives straight from the scene's start at
throttle 0.4 for ``--steps`` control steps; every 5th step (2 Hz, the learned navigator's map
rate) its scan goes into one :class:`~scate_model.nav.fusion.ScanFusion` per window size of
``--scans``. At the steps of ``--at`` the vehicle's shipped ScaTE checkpoint (or ``--ckpt``)
encodes each fused cloud; printed are its points, the encode wall time over the single scan's
(the peer in the same run) and, per semantic class, the share of points scored below the map
threshold the navigator uses (the score 99 % of the vehicle's training contacts reach). One
thread.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import scate_gym
from scate_gym.io import atomic_write_json
from scate_gym.provenance import run_header, sha256_file
from scate_gym.semantics import SemanticClass
from scate_model.learn.shipped import default_checkpoint
from scate_model.nav.agents import DEFAULT_CONTACT_SHARE, FUSED_PERCEPTION_EVERY, load_predictor
from scate_model.nav.fusion import FusionConfig, ScanFusion

CLASSES = (SemanticClass.GROUND, SemanticClass.BUMP, SemanticClass.ROUGH, SemanticClass.SLOPE)


def measure(
    vehicle: str, scene: str, ckpt: Path, scans: list[int], steps: int, at: list[int]
) -> dict[str, Any]:
    pred = load_predictor(ckpt, vehicle)
    threshold = float(pred.positive_score_quantile(1.0 - DEFAULT_CONTACT_SHARE))
    env = gym.make("ScaTE-OffRoad-v0", vehicle=vehicle, scene=scene, lidar="hdl32")
    try:
        obs, info = env.reset(seed=0)
        terrain = env.unwrapped.terrain
        fusions = {k: ScanFusion(FusionConfig(scans=k)) for k in scans}
        rows: list[dict[str, Any]] = []
        for step in range(steps + 1):
            if step % FUSED_PERCEPTION_EVERY == 0:
                pts = np.asarray(info["lidar_points_world"], np.float32)
                pts = pts[np.asarray(obs["mask"], bool)]
                clouds = {k: f.add(pts, info["position_m"][:2]) for k, f in fusions.items()}
                if step in at:
                    rows += [
                        _score(pred, terrain, k, c, threshold, step) for k, c in clouds.items()
                    ]
            obs, _, terminated, truncated, info = env.step(np.array([0.4, 0.0], np.float32))
            if terminated or truncated:
                break
    finally:
        env.close()
    for r in rows:
        single = next(x for x in rows if x["step"] == r["step"] and x["scans"] == scans[0])
        r["encode_over_single"] = r["encode_s"] / single["encode_s"]
    return {"checkpoint": str(ckpt), "checkpoint_sha256": sha256_file(ckpt),
            "threshold": threshold, "rows": rows}  # fmt: skip


def _score(pred, terrain, scans: int, cloud: np.ndarray, threshold: float, step: int) -> dict:
    t0 = time.perf_counter()
    score = np.asarray(pred.encode(cloud)[1])
    wall = time.perf_counter() - t0
    cls = terrain.class_at(cloud[:, 0], cloud[:, 1])
    blocked = {
        c.name.lower(): float((score[cls == c] < threshold).mean()) if (cls == c).any() else None
        for c in CLASSES
    }
    return {"step": step, "scans": scans, "points": len(cloud), "encode_s": wall,
            "blocked": blocked}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", default="compact_car,offroad_6x6")
    ap.add_argument("--scene", default="scenario_1")
    ap.add_argument("--ckpt", type=Path, help="checkpoint (one vehicle; default: shipped scate)")
    ap.add_argument("--scans", default="1,4,8,16", help="window sizes, the first the peer")
    ap.add_argument("--steps", type=int, default=60, help="control steps driven (10 Hz)")
    ap.add_argument("--at", default="10,60", help="steps at which the clouds are scored")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    vehicles = args.vehicles.split(",")
    if args.ckpt is not None and len(vehicles) != 1:
        ap.error("--ckpt needs exactly one --vehicles")
    scans = [int(k) for k in args.scans.split(",")]
    at = [int(k) for k in args.at.split(",")]
    bad = [k for k in at if k % FUSED_PERCEPTION_EVERY]
    if bad:
        ap.error(f"--at steps must be multiples of {FUSED_PERCEPTION_EVERY}, got {bad}")
    results: dict[str, Any] = {}
    for v in vehicles:
        ckpt = args.ckpt or default_checkpoint(v, "scate")
        results[v] = measure(v, args.scene, ckpt, scans, args.steps, at)
    print(f"scate-gym {scate_gym.__version__}, {args.scene}, hdl32, one thread; share of points "
          "below the map threshold")  # fmt: skip
    print(f"{'vehicle':<12} {'step':>4} {'scans':>5} {'points':>7} {'encode x':>8} "
          + " ".join(f"{c.name.lower():>7}" for c in CLASSES))  # fmt: skip
    for v, r in results.items():
        for row in r["rows"]:
            shares = " ".join(
                f"{row['blocked'][c.name.lower()]:>7.3f}"
                if row["blocked"][c.name.lower()] is not None
                else f"{'-':>7}"
                for c in CLASSES
            )
            print(f"{v:<12} {row['step']:>4} {row['scans']:>5} {row['points']:>7} "
                  f"{row['encode_over_single']:>8.2f} {shares}")  # fmt: skip
    if args.json:
        payload = {
            **run_header(sys.argv[1:] if argv is None else argv),
            "config": vars(args) | {"json": str(args.json), "ckpt": str(args.ckpt)},
            "results": results,
        }
        atomic_write_json(args.json, payload)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
