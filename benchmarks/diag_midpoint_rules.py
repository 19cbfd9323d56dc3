"""Label-free rules for a checkpoint's traversable threshold, tried on a labelled dataset.

    python benchmarks/diag_midpoint_rules.py CKPT TRAIN_DATA DATA [--tiles 8] [--threads 1]

Each rule picks a threshold ``t`` on the checkpoint's current score without reading a label:
the score 0.5 itself; Otsu's threshold (``scate_model.learn.calibrate.otsu_threshold``) of the
scores, or of their logit, of every point of ``--tiles`` whole tiles of ``TRAIN_DATA`` (the
tiles :func:`scate_model.learn.calibrate.sample_tiles` draws, as ``score_midpoint = "otsu"`` uses);
and the 1, 2, 5 and 10 % quantiles of the training positives' scores (the checkpoint's
``positive_score_quantiles``). For each it prints ``t`` and the paper's mean TPR on ``DATA``
(an eval or val dataset) at ``t``, then the best single threshold on ``DATA``, which reads the
labels: a bound, not a rule. Session 12 chose ``score_midpoint = "otsu"`` with this on ``val``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from scate_model.learn.calibrate import otsu_threshold, sampled_tile_scores
from scate_model.learn.data import TrainingData
from scate_model.learn.evaluate import evaluate
from scate_model.learn.predictor import Predictor

sys.path.insert(0, str(Path(__file__).resolve().parent))
from diag_class_scores import balanced_accuracy


def _logit(s: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    s = np.clip(s, eps, 1.0 - eps)
    return np.log(s / (1.0 - s))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("ckpt")
    p.add_argument("train_data")
    p.add_argument("data")
    p.add_argument("--tiles", type=int, default=8)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    torch.set_num_threads(args.threads)
    pred = Predictor.from_checkpoint(args.ckpt)
    per_tile, tiles = sampled_tile_scores(
        pred.checkpoint, TrainingData(args.train_data), max_tiles=args.tiles
    )
    train_scores = np.concatenate(per_tile)
    result, cloud = evaluate(pred, TrainingData(args.data))
    lt = _logit(train_scores)
    logit_t = otsu_threshold(lt, value_range=(float(lt.min()), float(lt.max())))
    rules = {
        "0.5": 0.5,
        "Otsu, training tiles' scores": otsu_threshold(train_scores),
        "Otsu, their logit": float(1.0 / (1.0 + np.exp(-logit_t))),
    }
    q = pred.meta.get("positive_score_quantiles")
    if q is not None:
        for k in (1, 2, 5, 10):
            rules[f"{100 - k} % of the training positives"] = float(q[k])
    rates = balanced_accuracy(cloud.score, cloud.semantic, np.array(list(rules.values())))
    print(f"{pred.vehicle} {pred.method} on {args.data} (AUROC {result.auroc:.4f}); training")
    print(f"tiles {tiles} of {args.train_data}, {len(train_scores)} points\n")
    print("| rule | threshold | mean TPR |\n| --- | --- | --- |")
    for (name, t), r in zip(rules.items(), rates, strict=True):
        print(f"| {name} | {t:.4f} | {r:.4f} |")
    grid = np.linspace(0.0, 1.0, 1001)
    ba = balanced_accuracy(cloud.score, cloud.semantic, grid)
    print(f"| best on this data (reads the labels) | {grid[ba.argmax()]:.3f} | {ba.max():.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
