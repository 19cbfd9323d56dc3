"""Share of terrain among the unlabeled points of training crops: the class prior nnPU assumes.

nnPU's ``class_prior`` (the paper: 0.5) is the share of positives among the unlabeled points.
This draws training crops exactly as ``scate-train`` does for a config and counts, with the
ground-truth semantic classes (labels the training never reads), how many unlabeled crop points
are terrain, and how many crop points are labelled positives:

    python benchmarks/diag_crop_prior.py DATA [DATA ...] [--config TOML] [--batches 40]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from scate_model.learn.config import TrainConfig, load_train_config
from scate_model.learn.data import TrainingData
from scate_model.learn.evaluate import POSITIVE_CLASSES
from scate_model.learn.train import draw_crops


def crop_shares(data: TrainingData, config: TrainConfig, batches: int, seed: int = 0):
    """(terrain share of the unlabeled crop points, labelled share of all crop points) over
    ``batches`` training batches."""
    terrain = [int(c) for c in POSITIVE_CLASSES]
    rng = np.random.default_rng(seed)
    n_terrain = n_unlabeled = n_positive = 0
    for _ in range(batches):
        for crop in draw_crops(data, config, rng):
            unlabeled = ~crop.positive
            n_terrain += int(np.isin(crop.semantic[unlabeled], terrain).sum())
            n_unlabeled += int(unlabeled.sum())
            n_positive += int(crop.positive.sum())
    return n_terrain / n_unlabeled, n_positive / (n_unlabeled + n_positive)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data", nargs="+", help="scate-collect training dataset folders")
    p.add_argument("--config", default="benchmarks/configs/model/nnpu.toml")
    p.add_argument("--batches", type=int, default=40)
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    config = load_train_config(args.config)
    print("| data | terrain share of unlabeled crop points | labelled share of crop points |")
    print("| --- | --- | --- |")
    for folder in args.data:
        data = TrainingData(folder, config.regression_target)
        terrain, labelled = crop_shares(data, config, args.batches)
        print(f"| {folder} | {terrain:.3f} | {labelled:.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
