"""Where a checkpoint's terrain misses lie: terrain points scored traversable by ground slope.

    python benchmarks/diag_terrain_slopes.py CKPT DATA SCENE [--threads 1] [--step-m 0.15]

Scores every core point of ``DATA`` (an eval or val dataset of ``SCENE``) as ``scate-eval``
does and prints, per terrain class and bin of the true ground slope under the point [deg]
(central differences of ``SCENE``'s heightfield over +-``--step-m``, 0.15 m by default; half a
wheelbase gives the grade under the vehicle, as ``scate_gym.limits`` measures its climb limit),
the point count and the share scored >= 0.5; then the same over all terrain points. Reads the
ground-truth classes: a diagnostic, not a result.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np
import torch

from scate_gym.semantics import SemanticClass
from scate_model.learn.data import TrainingData
from scate_model.learn.evaluate import POSITIVE_CLASSES, evaluate
from scate_model.learn.predictor import Predictor

sys.path.insert(0, str(Path(__file__).resolve().parent))
from diag_class_scores import scene_terrain

EDGES_DEG = (0, 5, 10, 15, 20, 25, 30, 40, 90)


def ground_slope_deg(terrain, x: np.ndarray, y: np.ndarray, step_m: float = 0.15) -> np.ndarray:
    """(N,) slope [deg] of ``terrain``'s heightfield at (N,) points x, y [m] (scene frame)."""
    gx = (terrain.height_at(x + step_m, y) - terrain.height_at(x - step_m, y)) / (2 * step_m)
    gy = (terrain.height_at(x, y + step_m) - terrain.height_at(x, y - step_m)) / (2 * step_m)
    return np.degrees(np.arctan(np.hypot(gx, gy)))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("ckpt")
    p.add_argument("data")
    p.add_argument("scene")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--step-m", type=float, default=0.15, help="half the slope baseline [m]")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    if not args.step_m > 0:
        p.error(f"--step-m must be > 0 [m], got {args.step_m}")
    torch.set_num_threads(args.threads)
    pred = Predictor.from_checkpoint(args.ckpt)
    result, cloud = evaluate(pred, TrainingData(args.data))
    terrain = scene_terrain(args.scene)
    xy = cloud.xyz[:, :2].astype(np.float64)
    slope = ground_slope_deg(terrain, xy[:, 0], xy[:, 1], args.step_m)
    bins = list(itertools.pairwise(EDGES_DEG))
    print(f"{pred.vehicle} {pred.method} on {args.data}: AUROC {result.auroc:.4f}, ", end="")
    print(f"mean TPR {result.mean_tpr:.4f}\n")
    print(
        f"terrain points scored traversable, by ground slope over +-{args.step_m} m [deg] "
        "(count, share):\n"
    )
    print("| class | " + " | ".join(f"{a}-{b}" for a, b in bins) + " |")
    print("| --- |" + " --- |" * len(bins))
    terrain_pts = np.isin(cloud.semantic, [int(c) for c in POSITIVE_CLASSES])
    for c in (*POSITIVE_CLASSES, None):
        sel = terrain_pts if c is None else cloud.semantic == int(c)
        cells = []
        for a, b in bins:
            m = sel & (slope >= a) & (slope < b)
            cells.append(f"{int(m.sum())}, {(cloud.score[m] >= 0.5).mean():.2f}" if m.any() else "")
        name = "all terrain" if c is None else SemanticClass(c).name
        print(f"| {name} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
