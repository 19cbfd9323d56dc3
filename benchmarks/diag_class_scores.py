"""Where a checkpoint's normal scores fall, per semantic class, on a labelled dataset.

    python benchmarks/diag_class_scores.py CKPT DATA [--percentiles 5 25 50 75 95]

Scores every core point of ``DATA`` (an eval or val dataset) as ``scate-eval`` does and prints,
per semantic class, the point count and score percentiles, then the paper's mean TPR
(balanced accuracy) at 0.5 and at the best single threshold on this data. The best threshold
reads the labels: it is an upper bound for any re-thresholding of this checkpoint, not a
result (Table I uses 0.5).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from scate_gym.semantics import SemanticClass
from scate_model.data import TrainingData
from scate_model.evaluate import NEGATIVE_CLASSES, POSITIVE_CLASSES, evaluate
from scate_model.predictor import Predictor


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
    at_half = balanced_accuracy(cloud.score, cloud.semantic, np.array([0.5]))[0]
    print(f"\nmean TPR at 0.5: {at_half:.4f}")
    print(f"best on this data: {ba[best]:.4f} at {grid[best]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
