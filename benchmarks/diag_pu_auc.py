"""Is the label-free PU-AUC a usable stopping rule? Print it next to the true AUROC.

    python benchmarks/diag_pu_auc.py DATA TILES CKPT [CKPT ...]

For each checkpoint, ``TILES`` tiles of the training dataset ``DATA`` (drawn with seed 0 among
those with positives, as ``scate_model.learn.calibrate`` draws them) are run through the network
whole, and on their core points it prints

- ``pu_auc``: AUROC of the normal score between the positives (wheel contacts) and the
  unlabeled points: needs no class label, so a trainer could select checkpoints on it;
- ``train_pn_auc``: AUROC between terrain and obstacle points by the simulator's classes (what
  Table I measures, here on the training scene).

Under the "selected completely at random" assumption of PU learning, PU-AUC is an increasing
affine function of the true AUROC; here the positives are the driven track, not a random sample
of the terrain, so the script measures how well the two agree.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import torch

from scate_model.learn.calibrate import sample_tiles, tile_scores
from scate_model.learn.checkpoint import load_checkpoint
from scate_model.learn.data import TrainingData
from scate_model.learn.evaluate import NEGATIVE_CLASSES, POSITIVE_CLASSES, auroc
from scate_model.learn.predictor import Predictor


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    data = TrainingData(argv[0])
    for path in argv[2:]:
        pred = Predictor(load_checkpoint(path))
        scores, positive, semantic = [], [], []
        for i in sample_tiles(data, pred.min_points, int(argv[1])):
            core = data.dataset.load_tile(i)["core"]
            scores.append(tile_scores(pred, data, i)[core])
            positive.append(data.tiles[i].positive[core])
            semantic.append(data.tiles[i].semantic[core])
        s, p, sem = (np.concatenate(a) for a in (scores, positive, semantic))
        terrain = np.isin(sem, [int(c) for c in POSITIVE_CLASSES])
        known = terrain | np.isin(sem, [int(c) for c in NEGATIVE_CLASSES])
        row = {
            "checkpoint": path,
            "pu_auc": round(auroc(s, p), 4),
            "train_pn_auc": round(auroc(s[known], terrain[known]), 4),
            "positive_share": round(float(p.mean()), 4),
        }
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
