"""Fixtures for model tests: a synthetic PU dataset (no physics) and a tiny network."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from scate_gym.collect.dataset import SCHEMA_VERSION, write_manifest, write_tile
from scate_gym.semantics import SemanticClass
from scate_gym.vehicle import load_vehicle
from scate_model.learn.config import ModelConfig, TrainConfig

TINY_MODEL = ModelConfig(
    widths=(8, 16, 32),
    k_neighbours=8,
    feature_dim=16,
    embed_dim=8,
    # the paper's single-view ScaTE, three input features (ModelConfig's defaults are the
    # shipped two-view recipe): valid for every method, and what the tests were written for
    temperature=0.05,
    code_temperature=0.0,
    assignment="hard",
    views=1,
    centre_prototype=False,
    ground_cell_m=0.0,
    ground_squash_m=0.0,
    geometry_bias=False,
    score_midpoint="positives",
)
"""Three levels, 8 neighbours: clouds need 8 * 4**3 = 512 points."""


def tiny_config_toml(steps: int = 3) -> str:
    """A training config file's text: ``steps`` steps of 2 crops of 1024 points, the
    :data:`TINY_MODEL` network (every field that differs from ModelConfig's defaults)."""
    default = ModelConfig()
    lines = [f"steps = {steps}", "batch_size = 2", "crop_points = 1024", "[model]"]
    for f in dataclasses.fields(ModelConfig):
        value = getattr(TINY_MODEL, f.name)
        if value != getattr(default, f.name):
            text = json.dumps(list(value) if isinstance(value, tuple) else value)
            lines.append(f"{f.name} = {text}")
    return "\n".join(lines) + "\n"


def tiny_config(method: str = "scate", **kwargs) -> TrainConfig:
    base = dict(method=method, steps=20, batch_size=2, crop_points=1024, model=TINY_MODEL)
    base.update(kwargs)
    return TrainConfig(**base)


def synthetic_cloud(seed: int = 0, size_m: float = 16.0) -> dict[str, np.ndarray]:
    """A 0.1 m grid of wavy ground with a driven strip along y = 0 (positive, labelled with a
    force that grows with a bump at x = 2) and cylinders of 'tree' points standing off it."""
    rng = np.random.default_rng(seed)
    g = np.arange(-size_m / 2, size_m / 2, 0.1)
    x, y = np.meshgrid(g, g, indexing="ij")
    x, y = x.ravel(), y.ravel()
    bump = 0.25 * np.exp(-((x - 2.0) ** 2 + y**2) / 0.5)
    z = 0.05 * np.sin(0.7 * x) + bump
    ground = np.c_[x, y, z]
    sem = np.full(len(ground), int(SemanticClass.GROUND), dtype=np.int8)
    trees = []
    for cx, cy in ((-4.0, 4.0), (3.0, -5.0), (5.0, 4.5), (-5.0, -4.0), (0.0, 6.0)):
        h = np.arange(0.0, 3.0, 0.1)
        a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        hh, aa = np.meshgrid(h, a, indexing="ij")
        r = 0.3
        trees.append(np.c_[cx + r * np.cos(aa.ravel()), cy + r * np.sin(aa.ravel()), hh.ravel()])
    trees = np.concatenate(trees)
    points = np.concatenate([ground, trees]).astype(np.float32)
    points += rng.normal(0, 0.005, points.shape).astype(np.float32)
    semantic = np.concatenate([sem, np.full(len(trees), int(SemanticClass.TREE), np.int8)])
    n, w = len(points), 4
    on_track = (np.abs(points[:, 1]) < 0.6) & (semantic == int(SemanticClass.GROUND))
    labels = {k: np.full((n, w), np.nan, np.float32) for k in LABEL_KEYS}
    for wheel in range(w):
        side = np.abs(points[:, 1] - (0.3 if wheel % 2 == 0 else -0.3)) < 0.3
        m = on_track & side
        base = 3000.0 * (1.0 + 4.0 * np.exp(-((points[m, 0] - 2.0) ** 2) / 0.5))
        labels["force_peak_n"][m, wheel] = base
        labels["force_mean_n"][m, wheel] = 0.8 * base
        labels["imu_peak_z_mps2"][m, wheel] = 10.0
        labels["speed_mps"][m, wheel] = 3.0
        labels["heading_rad"][m, wheel] = 0.0
    positive = np.isfinite(labels["force_peak_n"]).any(axis=1)
    track_xy = np.c_[np.arange(-7.0, 7.0, 0.2), np.zeros(70)].astype(np.float32)
    return {
        "points": points,
        "core": np.ones(n, bool),
        "positive": positive,
        "track_xy": track_xy,
        "semantic": semantic,
        **labels,
    }


LABEL_KEYS = ("force_mean_n", "force_peak_n", "imu_peak_z_mps2", "speed_mps", "heading_rad")


def write_synthetic_dataset(folder: Path, cloud: dict[str, np.ndarray], vehicle: str = "suv"):
    """Write ``cloud`` as a one-tile dataset in the scate-collect layout."""
    return write_synthetic_tiles(folder, [cloud], vehicle)


def write_synthetic_tiles(folder: Path, clouds: list[dict[str, np.ndarray]], vehicle: str = "suv"):
    """Write ``clouds`` as the tiles ``tile_+00i_+000`` of one dataset, in that order."""
    spec = load_vehicle(vehicle)
    tiles = []
    for i, cloud in enumerate(clouds):
        arrays = {k: v for k, v in cloud.items() if k != "semantic"}
        file, sha, sem_file, sem_sha = write_tile(
            folder, f"tile_+{i:03d}_+000", arrays, cloud["semantic"]
        )
        tiles.append(
            {
                "file": file,
                "sha256": sha,
                "semantic_file": sem_file,
                "semantic_sha256": sem_sha,
                "core_bounds_m": [-8.0, 8.0, -8.0, 8.0],
                "margin_m": 0.0,
                "points": len(cloud["points"]),
                "positives": int(cloud["positive"].sum()),
            }
        )
    manifest = {
        "schema_version": SCHEMA_VERSION,
        "package_version": "test",
        "config": {"vehicle": vehicle, "scene": "synthetic", "run": {"voxel_m": 0.1}},
        "vehicle": json.loads(json.dumps(dataclasses.asdict(spec))),
        "tiles": tiles,
    }
    write_manifest(folder, manifest)
    return folder


@pytest.fixture(scope="session")
def synthetic_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_dataset(tmp_path_factory.mktemp("synthetic"), synthetic_cloud())


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """Small tensors: one torch thread avoids OpenMP spinning on a shared machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
