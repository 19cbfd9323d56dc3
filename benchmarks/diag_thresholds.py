"""Eval-scene TPRs of a checkpoint at the thresholds ``SMPPIAgent(contact_share=s)`` would use.

    python benchmarks/diag_thresholds.py CKPT EVAL_DATA [SHARE ...]

For each share ``s`` (default 0.95 0.9 0.8): the threshold (the score that a share ``s`` of
the training positives reach, from the checkpoint's stored quantiles, ``scate_model.learn.calibrate``)
and, on every core point of the eval dataset as ``scate-eval`` scores it, the fraction of
terrain points at or above it and of obstacle points below it.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import torch

from scate_model.learn.checkpoint import load_checkpoint
from scate_model.learn.data import TrainingData
from scate_model.learn.evaluate import NEGATIVE_CLASSES, POSITIVE_CLASSES, evaluate
from scate_model.learn.predictor import Predictor


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    pred = Predictor(load_checkpoint(argv[0]))
    shares = [float(a) for a in argv[2:]] or [0.95, 0.9, 0.8]
    result, cloud = evaluate(pred, TrainingData(argv[1]))
    terrain = np.isin(cloud.semantic, [int(c) for c in POSITIVE_CLASSES])
    obstacle = np.isin(cloud.semantic, [int(c) for c in NEGATIVE_CLASSES])
    print(json.dumps({"checkpoint": argv[0], "auroc": round(result.auroc, 4)}))
    for share in shares:
        t = pred.positive_score_quantile(1.0 - share)
        row = {
            "contact_share": share,
            "threshold": round(t, 3),
            "terrain_tpr": round(float((cloud.score[terrain] >= t).mean()), 3),
            "obstacle_tpr": round(float((cloud.score[obstacle] < t).mean()), 3),
        }
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
