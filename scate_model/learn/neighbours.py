"""Neighbour, sub-sampling and upsampling indices for RandLA-Net, from a scipy KD-tree.

The official RandLA-Net precomputes these in its data pipeline; so does this module, on the CPU
in numpy, for one cloud at a time (:func:`build_levels`), and stacks clouds of equal size into a
batch (:func:`collate`).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.ndimage import minimum_filter
from scipy.spatial import cKDTree

from scate_model.learn.config import ModelConfig
from scate_model.learn.randlanet import Levels

__all__ = [
    "CloudLevels",
    "build_levels",
    "collate",
    "ground_height",
    "input_features",
    "levels_for",
]


class CloudLevels:
    """Indices of one cloud (numpy int64), see :class:`scate_model.learn.randlanet.Levels`."""

    def __init__(self, xyz, neighbours, pool, upsample, features) -> None:
        self.xyz = xyz
        self.neighbours = neighbours
        self.pool = pool
        self.upsample = upsample
        self.features = features


def ground_height(xyz: np.ndarray, cell_m: float) -> np.ndarray:
    """(N,) height [m] of each point of (N, 3) points [m] above the lowest point of the 3 x 3
    block of ``cell_m`` grid cells around its own (cells in x, y from the cloud's minimum
    corner), so above the lowest point within at least ``cell_m`` horizontally. Translation
    invariant up to the grid's alignment; >= 0."""
    if not cell_m > 0:
        raise ValueError(f"cell_m must be > 0 [m], got {cell_m}")
    xy = xyz[:, :2].astype(np.float64)
    ij = np.floor((xy - xy.min(axis=0)) / cell_m).astype(np.int64)
    shape = ij.max(axis=0) + 1
    if shape[0] * shape[1] > 50_000_000:
        raise ValueError(
            f"the cloud spans {shape[0]} x {shape[1]} cells of {cell_m} m: at most 5e7 cells "
            "(crop it, or use a larger ground_cell_m)"
        )
    flat = ij[:, 0] * shape[1] + ij[:, 1]
    lowest = np.full(int(shape[0] * shape[1]), np.inf)
    np.minimum.at(lowest, flat, xyz[:, 2].astype(np.float64))
    block = minimum_filter(lowest.reshape(shape), size=3, mode="constant", cval=np.inf)
    return (xyz[:, 2] - block[ij[:, 0], ij[:, 1]]).astype(np.float32)


def input_features(
    xyz: np.ndarray,
    neighbours: np.ndarray,
    ground_cell_m: float = 0.0,
    ground_squash_m: float = 0.0,
) -> np.ndarray:
    """(N, F) float32 features from (N, 3) points [m] and (N, K) neighbour indices: F = 3, or
    4 with the height above the local ground (:func:`ground_height`) when ``ground_cell_m > 0``,
    as ``tanh(h / ground_squash_m)`` when ``ground_squash_m > 0``."""
    z = xyz[:, 2]
    zn = z[neighbours]
    cols = [z - zn.min(axis=1), z - zn.mean(axis=1), zn.std(axis=1)]
    if ground_cell_m > 0:
        h = ground_height(xyz, ground_cell_m)
        cols.append(np.tanh(h / ground_squash_m) if ground_squash_m > 0 else h)
    return np.stack(cols, axis=1).astype(np.float32)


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
    ground_cell_m: float = 0.0,
    ground_squash_m: float = 0.0,
) -> CloudLevels:
    """Multi-level indices of one cloud.

    Args:
        xyz: (N, 3) float32 points [m], any frame.
        num_levels: encoder levels L; level ``l + 1`` keeps ``N_l // sub_ratio`` random points.
        sub_ratio: sub-sampling ratio per level.
        k: neighbours per point.
        rng: draws the random sub-sampling.
        workers: KD-tree query threads.
        ground_cell_m: > 0 adds the height above the local ground to the input features
            (:func:`input_features`, ``ModelConfig.ground_cell_m``).
        ground_squash_m: > 0 feeds that height as ``tanh(h / ground_squash_m)``.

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
    features = input_features(xyz, neighbours[0], ground_cell_m, ground_squash_m)
    return CloudLevels(levels_xyz, neighbours, pool, upsample, features)


def levels_for(
    xyz: np.ndarray, model: ModelConfig, *, rng: np.random.Generator, workers: int = 1
) -> CloudLevels:
    """:func:`build_levels` of (N, 3) points [m] with ``model``'s levels, sub-sampling ratio,
    neighbour count and input features."""
    return build_levels(
        xyz,
        num_levels=len(model.widths),
        sub_ratio=model.sub_ratio,
        k=model.k_neighbours,
        rng=rng,
        workers=workers,
        ground_cell_m=model.ground_cell_m,
        ground_squash_m=model.ground_squash_m,
    )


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
