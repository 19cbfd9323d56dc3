"""Training crops from a PU dataset (``scate-collect`` output): the model's data pipeline.

:class:`TrainingData` loads every tile of a :class:`~scate_gym.collect.dataset.PUDataset` into
memory (a few million points at most), checks it (positives exist, labels are finite where
present) and draws crops: a centre on the driven path (a wheel contact sample of the tile), the
``crop_points`` points nearest to it in the horizontal plane, shifted so that the centre point is
the origin, rotated about z by a random angle and scaled by a random factor (the paper's
augmentation), with the RandLA-Net indices built by :func:`scate_model.learn.neighbours.levels_for`.

Labels per crop point: ``positive`` (N,) bool; ``target`` (N, W) float32, the regression label of
each wheel divided by the static wheel load, NaN where that wheel never touched; ``state`` (N, W,
3) float32, the vehicle state at that wheel's contact (speed / top speed, cos and sin of the
heading in the crop frame); ``semantic`` (N,) int8 (evaluation only).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from scate_gym.collect.dataset import PUDataset
from scate_gym.vehicle import GRAVITY_MPS2
from scate_model.learn.config import ModelConfig
from scate_model.learn.neighbours import CloudLevels, levels_for

__all__ = ["Crop", "DataError", "TrainingData", "check_trainable", "state_features"]


class DataError(ValueError):
    """A dataset cannot be used for training (message names what is wrong)."""


def check_trainable(manifest: dict[str, Any], folder: str | Path = "") -> None:
    """Raise :class:`DataError` if a dataset's terrains are of a procedural scene's ``test``
    split: test terrains are for evaluation only, never for training or model choice
    (:mod:`scate_gym.collect.terrains`)."""
    scene = manifest.get("scene", {})
    if scene.get("split") == "test":
        raise DataError(
            f"dataset {folder} holds test-split terrains of scene {scene.get('name')!r} "
            f"(seeds {scene.get('terrain_seeds', [])[:5]}...): test terrains are for scate-eval "
            "only; train on a --split train collection"
        )


def state_features(speed_mps: np.ndarray, heading_rad: np.ndarray, top_speed_mps: float):
    """(..., 3) float32 state for the regression head: speed / top speed, cos, sin of heading.

    ``heading_rad`` is the vehicle yaw in the frame of the points the features were computed
    from (world frame online; the rotated crop frame in training).
    """
    speed = np.asarray(speed_mps, dtype=np.float32) / np.float32(top_speed_mps)
    h = np.asarray(heading_rad, dtype=np.float32)
    return np.stack([speed, np.cos(h), np.sin(h)], axis=-1).astype(np.float32)


@dataclass
class Crop:
    """One augmented crop and its labels (see the module docstring for shapes)."""

    levels: CloudLevels
    positive: np.ndarray
    target: np.ndarray
    state: np.ndarray
    semantic: np.ndarray
    tile: int = -1
    """Index of the tile the crop was cut from."""
    index: np.ndarray | None = None
    """(N,) int64 indices of the crop's points in that tile."""


@dataclass
class _Tile:
    points: np.ndarray
    positive: np.ndarray
    target: np.ndarray
    speed: np.ndarray
    heading: np.ndarray
    track_xy: np.ndarray
    semantic: np.ndarray
    tree: cKDTree | None = None


class TrainingData:
    """All tiles of a dataset in memory, and the crops drawn from them.

    Args:
        folder: a finished ``scate-collect`` dataset.
        regression_target: ``"force_peak_n"`` or ``"force_mean_n"``.
        terrains: load the tiles of the dataset's first ``terrains`` terrains only (in
            collection order; how Table I grows with the training terrains), ``None``: all.

    Raises:
        DataError: ``terrains`` outside 1 to the dataset's terrain count; no positives, a
            positive without any finite label, non-finite points or an infinite label (the
            tile is named).
        scate_gym.collect.dataset.DatasetError: not a dataset, unfinished or corrupt.
    """

    def __init__(
        self,
        folder: str | Path,
        regression_target: str = "force_peak_n",
        terrains: int | None = None,
    ) -> None:
        self.dataset = PUDataset(folder)
        self.folder = Path(folder)
        self.manifest: dict[str, Any] = self.dataset.manifest
        # a dataset not made by scate-collect may record no scene: one unnamed terrain
        seeds = self.dataset.terrain_seeds if "scene" in self.manifest else []
        if terrains is not None and not 1 <= terrains <= len(seeds):
            raise DataError(
                f"terrains={terrains}: dataset {self.folder} holds {len(seeds)} terrain(s) "
                f"(seeds {seeds[:8]}{'...' if len(seeds) > 8 else ''}); give 1 to {len(seeds)}"
            )
        self.terrains: int | None = terrains
        """How many of the dataset's terrains are used (the first, in collection order), or
        ``None``: all."""
        self.terrain_seeds: list[int] = seeds if terrains is None else seeds[:terrains]
        """The terrain seeds of the tiles loaded."""
        self.tile_index: list[int] = []
        """Per loaded tile, its index in the dataset (``self.dataset.tiles``)."""
        vehicle = self.manifest["vehicle"]
        self.vehicle_name: str = vehicle["name"]
        self.num_wheels = self.dataset.num_wheels
        self.static_wheel_load_n = float(vehicle["mass_kg"]) * GRAVITY_MPS2 / self.num_wheels
        self.top_speed_mps = float(vehicle["top_speed_mps"])
        self.voxel_m = float(self.manifest["config"]["run"]["voxel_m"])
        self.regression_target = regression_target
        self.tiles: list[_Tile] = []
        keep = set(self.terrain_seeds)
        for i, entry in enumerate(self.dataset.tiles):
            if terrains is not None and self.dataset.tile_terrain_seed(i) not in keep:
                continue
            arrays = self.dataset.load_tile(i)
            tile = _Tile(
                points=arrays["points"],
                positive=arrays["positive"],
                target=arrays[regression_target] / np.float32(self.static_wheel_load_n),
                speed=arrays["speed_mps"],
                heading=arrays["heading_rad"],
                track_xy=arrays["track_xy"],
                semantic=self.dataset.load_semantic(i),
            )
            self._check(tile, entry["file"])
            self.tiles.append(tile)
            self.tile_index.append(i)
        weights = np.array([len(t.track_xy) for t in self.tiles], dtype=np.float64)
        if weights.sum() == 0 or not any(t.positive.any() for t in self.tiles):
            raise DataError(
                f"dataset {self.folder} has no positive points (no wheel contact was mapped); "
                "collect with longer or more runs"
            )
        self._tile_weights = weights / weights.sum()
        self._weights_by_size: dict[int, np.ndarray] = {}

    def _check(self, tile: _Tile, name: str) -> None:
        if not np.isfinite(tile.points).all():
            raise DataError(f"{self.folder}/tiles/{name}: points contain NaN or inf")
        for field_name, arr in (("label", tile.target), ("speed", tile.speed)):
            if np.isinf(arr).any():
                raise DataError(f"{self.folder}/tiles/{name}: infinite {field_name} values")
        labelled = np.isfinite(tile.target).any(axis=1)
        bad = tile.positive & ~labelled
        if bad.any():
            raise DataError(
                f"{self.folder}/tiles/{name}: {int(bad.sum())} positive points have NaN labels "
                f"for every wheel ({self.regression_target}); a positive needs at least one"
            )
        if (labelled & ~tile.positive).any():
            raise DataError(f"{self.folder}/tiles/{name}: labels on points not marked positive")
        mismatch = np.isfinite(tile.target) != np.isfinite(tile.heading)
        if mismatch.any():
            raise DataError(f"{self.folder}/tiles/{name}: a label without its vehicle state")

    @property
    def num_points(self) -> int:
        return sum(len(t.points) for t in self.tiles)

    @property
    def num_positive(self) -> int:
        return sum(int(t.positive.sum()) for t in self.tiles)

    def _crop_weights(self, crop_points: int) -> np.ndarray:
        """(T,) probability of drawing each tile for a crop of ``crop_points`` points: its
        share of the driven path, over the tiles with at least that many points (computed once
        per crop size). Where no small tile has a driven path, exactly ``_tile_weights``."""
        cached = self._weights_by_size.get(crop_points)
        if cached is not None:
            return cached
        weights = self._tile_weights
        small = np.array([len(t.points) < crop_points for t in self.tiles])
        if (weights[small] > 0).any():
            weights = np.where(small, 0.0, weights)
            if not weights.sum() > 0:
                driven = [i for i in range(len(self.tiles)) if self._tile_weights[i] > 0]
                largest = max(driven, key=lambda i: len(self.tiles[i].points))
                raise DataError(
                    f"no tile with a driven path has crop_points={crop_points} points: the "
                    f"largest of those, "
                    f"{self.dataset.tiles[self.tile_index[largest]]['file']}, has "
                    f"{len(self.tiles[largest].points)}"
                )
            weights = weights / weights.sum()
        self._weights_by_size[crop_points] = weights
        return weights

    def crop(
        self,
        rng: np.random.Generator,
        *,
        crop_points: int,
        model: ModelConfig,
        rotate: bool = True,
        scale_range: tuple[float, float] = (1.0, 1.0),
        centre_jitter_m: float = 0.0,
    ) -> Crop:
        """One random crop centred on the driven path (see the module docstring).

        ``centre_jitter_m`` moves the centre uniformly within that radius of the path sample, so
        that crops also hold what the vehicle drove *beside* (obstacles): the unlabeled points
        the classification learns from. ``model`` gives the RandLA-Net levels and input features
        (:func:`scate_model.learn.neighbours.levels_for`).

        The tile is drawn among those with at least ``crop_points`` points (a small tile at
        the map's edge is skipped; the weights of the others are as before, so a dataset
        without small tiles draws the same crops).

        Raises:
            DataError: no tile with a driven path has ``crop_points`` points.
        """
        weights = self._crop_weights(crop_points)
        index = int(rng.choice(len(self.tiles), p=weights))
        tile = self.tiles[index]
        if tile.tree is None:
            tile.tree = cKDTree(tile.points[:, :2])
        centre_xy = tile.track_xy[rng.integers(len(tile.track_xy))].astype(np.float64)
        if centre_jitter_m > 0:
            r = centre_jitter_m * np.sqrt(rng.uniform())
            a = rng.uniform(-np.pi, np.pi)
            centre_xy = centre_xy + r * np.array([np.cos(a), np.sin(a)])
        _, idx = tile.tree.query(centre_xy, k=crop_points)
        idx = np.sort(idx)
        pts = tile.points[idx].astype(np.float64)
        nearest = idx[np.argmin(np.linalg.norm(tile.points[idx, :2] - centre_xy, axis=1))]
        pts -= tile.points[nearest]
        angle = float(rng.uniform(-np.pi, np.pi)) if rotate else 0.0
        scale = float(rng.uniform(*scale_range))
        c, s = np.cos(angle), np.sin(angle)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        pts = (pts @ rot.T * scale).astype(np.float32)
        levels = levels_for(pts, model, rng=rng)
        heading = tile.heading[idx] + np.float32(angle)
        return Crop(
            levels=levels,
            positive=tile.positive[idx],
            target=tile.target[idx],
            state=np.nan_to_num(state_features(tile.speed[idx], heading, self.top_speed_mps)),
            semantic=tile.semantic[idx],
            tile=index,
            index=idx.astype(np.int64),
        )
