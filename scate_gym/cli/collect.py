"""``scate-collect``: self-supervised PU data collection, and dataset statistics.

Examples::

    scate-collect --vehicle suv --scene train --out data/suv_train
    scate-collect --vehicle suv --scene random --terrain-seeds 0-199 --split train \
        --runs 1 --out data/train_random/suv      # 200 train-split terrains, one run each
    scate-collect --vehicle suv --scene random --terrain-seeds 1000000-1000004 --split test \
        --runs 3 --seed 1 --out data/test_random/suv   # unseen terrains, for scate-eval
    scate-collect stats data/suv_train            # counts, forces, and data/suv_train/birds_eye.png

A collection holds the lock of ``--out`` while it writes (:mod:`scate_gym.lock`): a second one
into the same folder exits 2 at once, naming the holder's pid and command.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from gymnasium.error import DependencyNotInstalled

from scate_gym.collect.dataset import DatasetError, PUDataset
from scate_gym.collect.pipeline import CollectConfig, collect
from scate_gym.collect.runner import RunConfig
from scate_gym.collect.stats import dataset_stats, format_stats, plot_birds_eye
from scate_gym.collect.terrains import SPLITS, parse_seeds
from scate_gym.lock import folder_lock

__all__ = ["main"]


def _collect_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="scate-collect",
        description="Drive a vehicle over a scene and write a positive-unlabeled dataset "
        "(resumable: rerun with the same arguments). 'scate-collect stats DIR' summarises one.",
    )
    ap.add_argument("--vehicle", required=True, help="vehicle name or TOML path")
    ap.add_argument("--scene", required=True, help="scene name or TOML path")
    ap.add_argument("--out", required=True, type=Path, help="dataset folder")
    ap.add_argument(
        "--terrain-seeds",
        metavar="SEEDS",
        help="terrains of a procedural scene: integers and inclusive ranges, e.g. 0-99,200 "
        "(needs --split)",
    )
    ap.add_argument(
        "--split",
        choices=SPLITS,
        help="the split --terrain-seeds lie in: train, val (the last tenth of the scene's train "
        "seeds) or test (never for training)",
    )
    ap.add_argument("--runs", type=int, default=8, help="independent runs per terrain (8)")
    ap.add_argument("--run-duration-s", type=float, default=60.0, help="sim seconds per run")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lidar", default="os128", help="LiDAR preset (default os128)")
    ap.add_argument(
        "--no-safe-positives",
        action="store_true",
        help="every wheel contact is a positive, also those around a chassis strike (the rule "
        "of datasets made before the safe-positives rule; needed to resume one)",
    )
    ap.add_argument(
        "--unsafe-window-s",
        type=float,
        default=1.0,
        help="contacts this long before and after a chassis strike are not positives (1.0 s)",
    )
    ap.add_argument(
        "--strand-reset-s",
        type=float,
        default=5.0,
        help="a vehicle stranded this long (chassis on the ground, below 0.3 m/s) is put down "
        "at a random free pose (5.0 s); 0: never (the rule of datasets made before it; needed "
        "to resume one)",
    )
    ap.add_argument("--scan-hz", type=float, default=2.0, help="scans fused per sim second")
    ap.add_argument("--voxel-m", type=float, default=0.1, help="voxel size of the fused map")
    ap.add_argument("--drift-m", type=float, default=0.0,
                    help="SLAM-like translation drift, std after 1 m driven [m]")  # fmt: skip
    ap.add_argument("--drift-deg", type=float, default=0.0,
                    help="SLAM-like heading drift, std after 1 m driven [deg]")  # fmt: skip
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument(
        "--record",
        metavar="PATH.rrd",
        help='record the first run collected to a Rerun file (pip install "scate-gym[viz]")',
    )
    return ap


def _stats_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="scate-collect stats", description="Dataset statistics")
    ap.add_argument("folder", type=Path)
    ap.add_argument("--png", type=Path, help="bird's-eye PNG (default FOLDER/birds_eye.png)")
    ap.add_argument("--json", type=Path, help="also write the statistics as JSON")
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        if argv[:1] == ["stats"]:
            args = _stats_parser().parse_args(argv[1:])
            data = PUDataset(args.folder)
            stats = dataset_stats(data)
            print(format_stats(stats))
            png = args.png or args.folder / "birds_eye.png"
            plot_birds_eye(data, png)
            print(f"wrote {png}")
            if args.json:
                args.json.write_text(json.dumps(stats, indent=2))
            return 0
        args = _collect_parser().parse_args(argv)
        config = CollectConfig(
            vehicle=args.vehicle,
            scene=args.scene,
            seed=args.seed,
            runs=args.runs,
            terrain_seeds=None if args.terrain_seeds is None else parse_seeds(args.terrain_seeds),
            split=args.split,
            lidar=args.lidar,
            safe_positives=not args.no_safe_positives,
            unsafe_window_s=args.unsafe_window_s,
            run=RunConfig(
                duration_s=args.run_duration_s,
                scan_hz=args.scan_hz,
                voxel_m=args.voxel_m,
                drift_m_per_sqrt_m=args.drift_m,
                drift_deg_per_sqrt_m=args.drift_deg,
                strand_reset_s=None if args.strand_reset_s == 0 else args.strand_reset_s,
            ),
        )
        if args.record is not None:
            if not args.record.endswith(".rrd"):
                raise ValueError(f"--record needs a .rrd path, got {args.record!r}")
            from scate_gym.recording import require_rerun

            require_rerun()
        with folder_lock(args.out, command="scate-collect " + shlex.join(argv)):
            manifest = collect(config, args.out, progress=not args.quiet, record=args.record)
    except (ValueError, DatasetError, DependencyNotInstalled) as exc:
        print(f"scate-collect: error: {exc}", file=sys.stderr)
        return 2
    c = manifest["counts"]
    terrains = manifest["scene"].get("terrain_seeds")
    n = len(terrains or [])
    where = f" ({n} {manifest['scene']['split']} terrain{'s' * (n != 1)})" if n else ""
    print(
        f"{args.out}{where}: {c['points']} points, {c['positives']} positive "
        f"({100 * c['positives'] / max(c['points'], 1):.2f} %), {len(manifest['tiles'])} tiles, "
        f"{c['sim_time_s']:.0f} sim s, episode ends: {c['events'] or 'none'}"
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
