"""Where a checkpoint's normal scores fall, per semantic class, on a labelled dataset.

    python benchmarks/diag_class_scores.py CKPT DATA [--percentiles 5 25 50 75 95] [--scene eval]

Scores every core point of ``DATA`` (an eval or val dataset) as ``scate-eval`` does and prints,
per semantic class, the point count and score percentiles, then the paper's mean TPR
(balanced accuracy) at 0.5 and at the best single threshold on this data. The best threshold
reads the labels: it is an upper bound for any re-thresholding of this checkpoint, not a
result (Table I uses 0.5).
"""

from __future__ import annotations

import argparse
import itertools
import sys

import numpy as np
import torch

from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Terrain, generate, load_scene
from scate_model.learn.data import TrainingData
from scate_model.learn.evaluate import NEGATIVE_CLASSES, POSITIVE_CLASSES, evaluate
from scate_model.learn.predictor import Predictor


def balanced_accuracy(
    score: np.ndarray, semantic: np.ndarray, thresholds: np.ndarray
) -> np.ndarray:
    """(T,) mean of the terrain rate (score >= t) and the obstacle rate (score < t) for each
    threshold ``t`` of ``thresholds`` (T,), on scores (N,) with semantic classes (N,)."""
    pos = np.sort(score[np.isin(semantic, [int(c) for c in POSITIVE_CLASSES])])
    neg = np.sort(score[np.isin(semantic, [int(c) for c in NEGATIVE_CLASSES])])
    if len(pos) == 0 or len(neg) == 0:
        raise ValueError(f"need terrain and obstacle points, got {len(pos)} and {len(neg)}")
    trav = 1.0 - np.searchsorted(pos, thresholds, side="left") / len(pos)
    non = np.searchsorted(neg, thresholds, side="left") / len(neg)
    return 0.5 * (trav + non)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("ckpt")
    p.add_argument("data")
    p.add_argument("--percentiles", type=float, nargs="+", default=[5, 25, 50, 75, 95])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--scene", help="scene of DATA: adds the obstacle rates by height")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    torch.set_num_threads(args.threads)
    pred = Predictor.from_checkpoint(args.ckpt)
    result, cloud = evaluate(pred, TrainingData(args.data))
    pct = " | ".join(f"p{q:g}" for q in args.percentiles)
    print(f"{pred.vehicle} {pred.method} on {args.data}: AUROC {result.auroc:.4f}\n")
    print(f"| class | points | {pct} |")
    print("| --- | --- |" + " --- |" * len(args.percentiles))
    for c in (*POSITIVE_CLASSES, *NEGATIVE_CLASSES):
        s = cloud.score[cloud.semantic == int(c)]
        if len(s):
            row = " | ".join(f"{v:.3f}" for v in np.percentile(s, args.percentiles))
            print(f"| {SemanticClass(c).name} | {len(s)} | {row} |")
    grid = np.linspace(0.0, 1.0, 1001)
    ba = balanced_accuracy(cloud.score, cloud.semantic, grid)
    best = int(ba.argmax())
    print(f"\nmean TPR at 0.5: {result.mean_tpr:.4f}")
    print(f"best on this data: {ba[best]:.4f} at {grid[best]:.3f}")
    if args.scene:
        obstacle_rates_by_height(cloud.xyz, cloud.score, cloud.semantic, args.scene)
    return 0


def scene_terrain(scene: str) -> Terrain:
    """The terrain of a fixed-layout scene (a shipped name or a scene TOML), as the env builds
    it: generated from its ``layout_seed`` (0 for a procedural scene)."""
    spec = load_scene(scene)
    return generate(spec, spec.layout_seed if spec.layout_seed is not None else 0)


def height_above_ground(terrain: Terrain, xyz: np.ndarray) -> np.ndarray:
    """(N,) height [m] of (N, 3) points [m] in the scene's frame above ``terrain``'s ground."""
    return xyz[:, 2] - terrain.height_at(xyz[:, 0].astype(float), xyz[:, 1].astype(float))


def obstacle_rates_by_height(
    xyz: np.ndarray, score: np.ndarray, semantic: np.ndarray, scene: str
) -> None:
    """Print, per obstacle class and bin of height above the true ground [m] of ``scene``
    (points (N, 3) in the scene's frame, up to the dataset's SLAM drift), the point count and
    the share scored >= 0.5; then how many obstacle points score >= 0.5 and the share of those
    less than 0.3 m above the ground."""
    height = height_above_ground(scene_terrain(scene), xyz)
    edges = [-np.inf, 0.1, 0.3, 0.6, 1.0, 2.0, 4.0, np.inf]
    names = ["< 0.1", "0.1-0.3", "0.3-0.6", "0.6-1", "1-2", "2-4", ">= 4"]
    print("\nobstacle points scored traversable, by height above the ground [m] (count, share):\n")
    print("| class | " + " | ".join(names) + " |")
    print("| --- |" + " --- |" * len(names))
    for c in NEGATIVE_CLASSES:
        sel = semantic == int(c)
        cells = []
        for lo, hi in itertools.pairwise(edges):
            b = sel & (height >= lo) & (height < hi)
            cells.append(f"{int(b.sum())}, {(score[b] >= 0.5).mean():.2f}" if b.any() else "")
        print(f"| {SemanticClass(c).name} | " + " | ".join(cells) + " |")
    missed = np.isin(semantic, [int(c) for c in NEGATIVE_CLASSES]) & (score >= 0.5)
    if missed.any():
        print(
            f"\n{int(missed.sum())} obstacle points scored traversable, "
            f"{(height[missed] < 0.3).mean():.3f} of them less than 0.3 m above the ground"
        )


if __name__ == "__main__":
    raise SystemExit(main())
