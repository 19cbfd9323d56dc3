"""Label-free calibration of a checkpoint's traversability threshold from the vehicle's own
wheel contacts.

The classifier's 0.5 is where the training made it (for scate and svdd: the sphere holding 95 %
of the training positives' embeddings, ``ModelConfig.radius_quantile``). A navigator may want
another operating point, e.g. "traversable where the score is at least that of 80 % of the
cells this vehicle has driven over". That needs the distribution of the normal score over the
training positives, which this module measures and stores in the checkpoint's metadata:

- ``positive_score_quantiles``: 101 floats, the 0, 1, ..., 100 % quantiles of the normal score
  of the training dataset's positive points (the points a wheel touched), each tile run through
  the network whole, as :func:`scate_model.learn.evaluate.evaluate` runs the eval tiles;
- ``positive_score_quantiles_data``: the dataset folder, its manifest hash and the tiles used.

No semantic label is read. The weights are not touched: a calibrated checkpoint scores every
point exactly as before. :meth:`scate_model.learn.predictor.Predictor.positive_score_quantile` reads
the quantiles; ``SMPPIAgent(contact_share=...)`` turns them into the cost map's threshold.

Command line (rewrites each checkpoint in place, atomically)::

    python -m scate_model.learn.calibrate --data data/train/VEHICLE CKPT [CKPT ...]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scate_model.learn.checkpoint import Checkpoint, load_checkpoint, manifest_hash, save_checkpoint
from scate_model.learn.data import TrainingData
from scate_model.learn.predictor import Predictor

__all__ = [
    "QUANTILE_LEVELS",
    "add_score_quantiles",
    "main",
    "otsu_radius2",
    "otsu_threshold",
    "positive_score_quantiles",
    "sample_tiles",
    "sampled_tile_scores",
    "score_quantile_meta",
    "set_otsu_midpoint",
    "tile_scores",
]

QUANTILE_LEVELS = np.linspace(0.0, 1.0, 101)
"""The levels (fractions) at which ``positive_score_quantiles`` are stored."""


def sample_tiles(data: TrainingData, min_points: int, max_tiles: int, seed: int = 0) -> list[int]:
    """Sorted indices of up to ``max_tiles`` tiles of ``data`` that hold positives and at least
    ``min_points`` points, drawn without replacement with ``seed``.

    Raises:
        ValueError: ``max_tiles < 1``, or no such tile.
    """
    if max_tiles < 1:
        raise ValueError(f"max_tiles must be >= 1, got {max_tiles}")
    candidates = [
        i for i, t in enumerate(data.tiles) if t.positive.any() and len(t.points) >= min_points
    ]
    if not candidates:
        raise ValueError(f"dataset {data.folder} has no tile with positives large enough")
    rng = np.random.default_rng(seed)
    size = min(max_tiles, len(candidates))
    return sorted(int(i) for i in rng.choice(candidates, size=size, replace=False))


def tile_scores(predictor: Predictor, data: TrainingData, index: int) -> np.ndarray:
    """(N,) normal score of every point of tile ``index``, the tile run through the network
    whole (centred), as :func:`scate_model.learn.evaluate.evaluate` runs the eval tiles."""
    points = data.tiles[index].points
    return predictor.score(predictor.features(points - points.mean(axis=0))).cpu().numpy()


def sampled_tile_scores(
    checkpoint: Checkpoint, data: TrainingData, *, max_tiles: int = 8, seed: int = 0
) -> tuple[list[np.ndarray], list[int]]:
    """:func:`tile_scores` of each tile :func:`sample_tiles` draws from the checkpoint's own
    training data, and those tile indices.

    Raises:
        ValueError: the dataset is for another vehicle than the checkpoint, ``max_tiles < 1``,
            or no tile with positives.
    """
    if data.vehicle_name != checkpoint.vehicle:
        raise ValueError(
            f"dataset {data.folder} is of vehicle {data.vehicle_name!r}, the checkpoint of "
            f"{checkpoint.vehicle!r}: calibrate on the vehicle's own training data"
        )
    predictor = Predictor(checkpoint)
    chosen = sample_tiles(data, predictor.min_points, max_tiles, seed)
    return [tile_scores(predictor, data, i) for i in chosen], chosen


def positive_score_quantiles(
    checkpoint: Checkpoint, data: TrainingData, *, max_tiles: int = 8, seed: int = 0
) -> tuple[np.ndarray, list[int]]:
    """(101,) quantiles of the normal score over the positives of the tiles
    :func:`sample_tiles` draws, and those tile indices.

    Raises:
        ValueError: as :func:`sampled_tile_scores`.
    """
    scores, chosen = sampled_tile_scores(checkpoint, data, max_tiles=max_tiles, seed=seed)
    pos = [s[data.tiles[i].positive] for s, i in zip(scores, chosen, strict=True)]
    return np.quantile(np.concatenate(pos), QUANTILE_LEVELS), chosen


def score_quantile_meta(
    checkpoint: Checkpoint, data: TrainingData, *, max_tiles: int = 8, seed: int = 0
) -> dict[str, Any]:
    """The two metadata entries (module docstring) for ``checkpoint`` on ``data``."""
    q, tiles = positive_score_quantiles(checkpoint, data, max_tiles=max_tiles, seed=seed)
    return {
        "positive_score_quantiles": [float(v) for v in q],
        "positive_score_quantiles_data": {
            "folder": str(data.folder),
            "manifest_sha256": manifest_hash(data.manifest),
            "tiles": tiles,
        },
    }


def otsu_threshold(
    values: np.ndarray, bins: int = 256, value_range: tuple[float, float] = (0.0, 1.0)
) -> float:
    """Otsu's threshold of ``values`` (N,): the upper edge of the histogram bin (``bins`` equal
    bins over ``value_range``) that maximises the between-group variance of the two groups
    below and above it.

    Raises:
        ValueError: no finite value, or all of them in one bin.
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        raise ValueError("otsu_threshold needs at least one finite value")
    hist, edges = np.histogram(v, bins=bins, range=value_range)
    w = hist / hist.sum()
    centres = 0.5 * (edges[1:] + edges[:-1])
    w0 = np.cumsum(w)[:-1]
    m0 = np.cumsum(w * centres)[:-1]
    mean = float((w * centres).sum())
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mean * w0 - m0) ** 2 / (w0 * (1.0 - w0))
    between = np.where((w0 > 0) & (w0 < 1), between, -np.inf)
    if not np.isfinite(between).any():
        raise ValueError("otsu_threshold: all values fall in one histogram bin")
    return float(edges[1:-1][int(np.argmax(between))])


def otsu_radius2(
    checkpoint: Checkpoint, data: TrainingData, *, max_tiles: int = 8, seed: int = 0
) -> tuple[float, float]:
    """The squared radius R^2 that puts the score 0.5 at Otsu's threshold ``t`` of the
    checkpoint's scores over every point (labelled or not) of the :func:`sample_tiles`
    tiles, each run whole; returns ``(R^2, t)``. With ``score = 2 ** (-d2 / R2)``, the score
    ``t`` sits at ``d2 = -log2(t) R2``, which becomes the new R^2. No semantic label is read.

    Raises:
        ValueError: a checkpoint whose score is not the ``"radius"`` one, Otsu's threshold at
            0 or 1 (one group of scores only), or as :func:`sampled_tile_scores`.
    """
    if checkpoint.method not in ("scate", "svdd") or checkpoint.config.model.score != "radius":
        raise ValueError(
            f"otsu_radius2 rescales the radius of a scate or svdd checkpoint with score "
            f"'radius', got {checkpoint.method!r} with {checkpoint.config.model.score!r}"
        )
    scores, _ = sampled_tile_scores(checkpoint, data, max_tiles=max_tiles, seed=seed)
    t = otsu_threshold(np.concatenate(scores))
    if not 0.0 < t < 1.0:
        raise ValueError(f"Otsu's threshold of the training scores is {t}: one group only")
    r2 = float(checkpoint.model["radius2"]) * -float(np.log2(t))
    return r2, t


def set_otsu_midpoint(
    path: str | Path, data: TrainingData, *, max_tiles: int = 8, seed: int = 0
) -> tuple[float, float]:
    """Rewrite the checkpoint at ``path`` (atomically) as ``score_midpoint = "otsu"``: its
    config says so, ``radius2`` is :func:`otsu_radius2`'s and the score quantiles are measured
    again. Weights are untouched, so the result is the checkpoint ``scate-train`` writes with
    that config (the midpoint is set after the last step). Returns ``(R^2, t)``.

    Raises:
        ValueError: the checkpoint is already ``"otsu"`` (its radius would be rescaled twice),
            or :func:`otsu_radius2`'s errors.
    """
    ckpt = load_checkpoint(path)
    if ckpt.config.model.score_midpoint == "otsu":
        raise ValueError(f"{path} already has score_midpoint 'otsu'")
    r2, t = otsu_radius2(ckpt, data, max_tiles=max_tiles, seed=seed)
    model_config = dataclasses.replace(ckpt.config.model, score_midpoint="otsu")
    config = ckpt.config.replace(model=model_config)
    state = {**ckpt.model, "radius2": torch.tensor(r2, dtype=ckpt.model["radius2"].dtype)}
    out = dataclasses.replace(ckpt, config=config, model=state)
    out.meta = {**out.meta, **score_quantile_meta(out, data, max_tiles=max_tiles, seed=seed)}
    save_checkpoint(path, out)
    return r2, t


def add_score_quantiles(
    path: str | Path, data: TrainingData, *, max_tiles: int = 8, seed: int = 0
) -> np.ndarray:
    """Measure :func:`positive_score_quantiles` for the checkpoint at ``path`` and write them
    into its metadata (atomically; weights, config and training state unchanged)."""
    ckpt = load_checkpoint(path)
    meta = {**ckpt.meta, **score_quantile_meta(ckpt, data, max_tiles=max_tiles, seed=seed)}
    save_checkpoint(path, Checkpoint(ckpt.config, meta, ckpt.model, ckpt.train_state))
    return np.asarray(meta["positive_score_quantiles"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m scate_model.learn.calibrate",
        description="Store the training positives' score quantiles in checkpoints (label-free).",
    )
    parser.add_argument("checkpoints", nargs="+", type=Path)
    parser.add_argument("--data", required=True, type=Path, help="the vehicle's training data")
    parser.add_argument("--tiles", type=int, default=8, help="tiles to score (default 8)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--otsu-midpoint",
        action="store_true",
        help="also set score_midpoint = 'otsu' (rescale R^2; scate and svdd checkpoints)",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    data = TrainingData(args.data)
    for path in args.checkpoints:
        if args.otsu_midpoint:
            r2, t = set_otsu_midpoint(path, data, max_tiles=args.tiles)
            print(f"{path}: Otsu threshold {t:.4f} of the training scores -> R^2 {r2:.6g}")
            continue
        q = add_score_quantiles(path, data, max_tiles=args.tiles)
        levels = " / ".join(f"{q[k]:.3f}" for k in (5, 20, 50))
        print(f"{path}: positives' score quantiles 5/20/50 % = {levels}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
