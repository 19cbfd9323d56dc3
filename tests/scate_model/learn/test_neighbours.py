"""Input features of the data pipeline: the height above the local ground."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from scate_model.learn.config import ModelConfig
from scate_model.learn.model import ScaTENet
from scate_model.learn.neighbours import collate, ground_height, input_features, levels_for
from tests.scate_model.conftest import TINY_MODEL


def _ground_with_crown() -> tuple[np.ndarray, np.ndarray]:
    """A 10 m x 10 m ground tilted 0.1 m per m in x, and a 1 m disc of 'crown' points 4 m
    above it at (0, 0). Returns the points (N, 3) and the crown mask (N,)."""
    g = np.arange(-5.0, 5.0, 0.1)
    x, y = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    ground = np.c_[x, y, 0.1 * x]
    near = x**2 + y**2 <= 1.0
    crown = ground[near] + [0.0, 0.0, 4.0]
    pts = np.concatenate([ground, crown]).astype(np.float32)
    return pts, np.r_[np.zeros(len(ground), bool), np.ones(len(crown), bool)]


def test_ground_height_reads_a_crown_above_the_ground_and_the_ground_near_zero() -> None:
    pts, crown = _ground_with_crown()
    h = ground_height(pts, 1.0)
    assert h.shape == (len(pts),) and h.dtype == np.float32
    assert (h >= 0).all()
    # the lowest point of a 3 x 3 block of 1 m cells is at most 2 m away in x: 0.2 m lower
    assert h[~crown].max() <= 0.2 + 1e-5
    assert np.all((h[crown] >= 4.0 - 1e-5) & (h[crown] <= 4.2 + 1e-5))


def test_ground_height_is_translation_invariant() -> None:
    # random (x, y), so that no point sits on a cell boundary where rounding could move it
    rng = np.random.default_rng(0)
    xy = rng.uniform(-5.0, 5.0, size=(5000, 2))
    pts = np.c_[xy, 0.1 * xy[:, 0] + rng.uniform(0.0, 2.0, size=5000)]
    shifted = pts + np.array([123.45, -67.8, 9.0])
    np.testing.assert_allclose(ground_height(shifted, 1.0), ground_height(pts, 1.0), atol=1e-5)


def test_ground_height_rejects_a_bad_cell_or_a_vast_grid() -> None:
    pts, _ = _ground_with_crown()
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="cell_m"):
            ground_height(pts, bad)
    far = np.concatenate([pts, [[1e6, 1e6, 0.0]]]).astype(np.float32)
    with pytest.raises(ValueError, match="cells"):
        ground_height(far, 0.1)


def test_the_fourth_feature_is_opt_in_and_the_network_takes_it() -> None:
    pts, _ = _ground_with_crown()
    nbr = np.zeros((len(pts), 2), dtype=np.int64)
    assert input_features(pts, nbr).shape == (len(pts), 3)
    f4 = input_features(pts, nbr, ground_cell_m=1.0)
    assert f4.shape == (len(pts), 4)
    np.testing.assert_array_equal(f4[:, 3], ground_height(pts, 1.0))
    with pytest.raises(ValueError, match="ground_cell_m"):
        ModelConfig(ground_cell_m=-0.5)
    model = dataclasses.replace(TINY_MODEL, ground_cell_m=1.0)
    assert TINY_MODEL.num_input_features == 3 and model.num_input_features == 4
    levels = levels_for(pts, model, rng=np.random.default_rng(0))
    assert levels.features.shape == (len(pts), 4)
    net = ScaTENet(model, num_wheels=4, method="scate").eval()
    with torch.no_grad():
        x = net.features(collate([levels]))
    assert x.shape == (1, len(pts), model.feature_dim) and torch.isfinite(x).all()
