"""Obstacle points of a collected dataset by class and by height above the true ground.

    python benchmarks/diag_data_obstacles.py DATA SCENE

Counts the core points of ``DATA`` (a ``scate-collect`` folder) per obstacle class (tree,
bush, pillar, rock), with the ground-truth semantic classes, and how many of them lie less than
0.3 m above the true ground of ``SCENE`` (a shipped scene name or a scene TOML: the scene the
data was collected on, e.g. ``git show <rev>:terrains/train.toml > old.toml`` for an older
layout). Labels the training never reads; a description of the data, not a result.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from scate_gym.collect.dataset import PUDataset
from scate_gym.semantics import SemanticClass
from scate_model.learn.evaluate import NEGATIVE_CLASSES

sys.path.insert(0, str(Path(__file__).resolve().parent))
from diag_class_scores import height_above_ground, scene_terrain

LOW_M = 0.3
"""Height above the true ground [m] below which an obstacle point counts as low."""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data")
    p.add_argument("scene")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    terrain = scene_terrain(args.scene)
    dataset = PUDataset(args.data)
    xyz, semantic = [], []
    for i in range(len(dataset.tiles)):
        arrays = dataset.load_tile(i)
        core = arrays["core"]
        xyz.append(arrays["points"][core])
        semantic.append(dataset.load_semantic(i)[core])
    xyz, semantic = np.concatenate(xyz), np.concatenate(semantic)
    height = height_above_ground(terrain, xyz)
    obstacle = np.isin(semantic, [int(c) for c in NEGATIVE_CLASSES])
    low = obstacle & (height < LOW_M)
    print(f"{args.data} on {terrain.name}: {len(xyz)} core points, {obstacle.mean():.3f} obstacles")
    print(f"\n| class | points | share of obstacle points | below {LOW_M} m |")
    print("| --- | --- | --- | --- |")
    for c in NEGATIVE_CLASSES:
        sel = semantic == int(c)
        print(
            f"| {SemanticClass(c).name} | {int(sel.sum())} | {sel.sum() / obstacle.sum():.3f} "
            f"| {int((sel & low).sum())} |"
        )
    print(
        f"| all | {int(obstacle.sum())} | 1.000 | {int(low.sum())} "
        f"({low.sum() / obstacle.sum():.3f} of obstacle points) |"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
