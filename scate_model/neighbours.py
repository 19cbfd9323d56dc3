"""Neighbour, sub-sampling and upsampling indices for RandLA-Net, from a scipy KD-tree.

The official RandLA-Net precomputes these in its data pipeline; so does this module, on the CPU
in numpy, for one cloud at a time (:func:`build_levels`), and stacks clouds of equal size into a
batch (:func:`collate`).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

from scate_model.randlanet import Levels

__all__ = ["NUM_INPUT_FEATURES", "CloudLevels", "build_levels", "collate", "input_features"]

NUM_INPUT_FEATURES = 3
"""Input features per point: height above the lowest of its K neighbours, height relative to
their mean, and their height spread (std) [m]."""


class CloudLevels:
    """Indices of one cloud (numpy int64), see :class:`scate_model.randlanet.Levels`."""

    def __init__(self, xyz, neighbours, pool, upsample, features) -> None:
        self.xyz = xyz
        self.neighbours = neighbours
        self.pool = pool
        self.upsample = upsample
        self.features = features


def input_features(xyz: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """(N, 3) float32 features from (N, 3) points [m] and (N, K) neighbour indices."""
    z = xyz[:, 2]
    zn = z[neighbours]
    return np.stack([z - zn.min(axis=1), z - zn.mean(axis=1), zn.std(axis=1)], axis=1).astype(
        np.float32
    )


def min_points(num_levels: int, sub_ratio: int, k: int) -> int:
    """The fewest points a cloud needs so that every level keeps at least ``k`` points."""
    return k * sub_ratio**num_levels


def build_levels(
    xyz: np.ndarray,
    *,
    num_levels: int,
    sub_ratio: int,
    k: int,
    rng: np.random.Generator,
    workers: int = 1,
) -> CloudLevels:
    """Multi-level indices of one cloud.

    Args:
        xyz: (N, 3) float32 points [m], any frame.
        num_levels: encoder levels L; level ``l + 1`` keeps ``N_l // sub_ratio`` random points.
        sub_ratio: sub-sampling ratio per level.
        k: neighbours per point.
        rng: draws the random sub-sampling.
        workers: KD-tree query threads.

    Raises:
        ValueError: fewer than :func:`min_points` points, or non-finite coordinates.
    """
    xyz = np.asarray(xyz, dtype=np.float32)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {xyz.shape}")
    need = min_points(num_levels, sub_ratio, k)
    if len(xyz) < need:
        raise ValueError(
            f"a cloud of {len(xyz)} points is too small for this network: it needs at least "
            f"{need} (k={k} neighbours at each of {num_levels} levels, sub-sampling 1/{sub_ratio})"
        )
    if not np.isfinite(xyz).all():
        raise ValueError("points contain NaN or inf")
    levels_xyz, neighbours, pool, upsample = [], [], [], []
    current = xyz
    tree = cKDTree(current)
    for _ in range(num_levels):
        _, nbr = tree.query(current, k=k, workers=workers)
        nbr = nbr.astype(np.int64)
        keep = rng.permutation(len(current))[: len(current) // sub_ratio]
        sub = current[keep]
        sub_tree = cKDTree(sub)  # also the next level's neighbour tree
        _, up = sub_tree.query(current, k=1, workers=workers)
        levels_xyz.append(current)
        neighbours.append(nbr)
        pool.append(nbr[keep])
        upsample.append(up.astype(np.int64))
        current, tree = sub, sub_tree
    features = input_features(xyz, neighbours[0])
    return CloudLevels(levels_xyz, neighbours, pool, upsample, features)


def collate(clouds: list[CloudLevels]) -> Levels:
    """Stack clouds of equal point count into one batch of torch tensors."""
    sizes = {len(c.xyz[0]) for c in clouds}
    if len(sizes) != 1:
        raise ValueError(f"clouds in a batch must have the same point count, got {sorted(sizes)}")

    def stack(get) -> list[torch.Tensor]:
        n = len(get(clouds[0]))
        return [torch.from_numpy(np.stack([get(c)[i] for c in clouds])) for i in range(n)]

    return Levels(
        xyz=stack(lambda c: c.xyz),
        neighbours=stack(lambda c: c.neighbours),
        pool=stack(lambda c: c.pool),
        upsample=stack(lambda c: c.upsample),
        features=torch.from_numpy(np.stack([c.features for c in clouds])),
    )
