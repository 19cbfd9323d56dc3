"""Predictor options that change how the network runs, not what it computes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from scate_model.learn.data import TrainingData
from scate_model.learn.predictor import Predictor
from scate_model.learn.train import train
from tests.scate_model.conftest import tiny_config


@pytest.mark.slow  # torch.compile's first compile dominates; the eager path runs in fast tests
def test_compiled_backbone_gives_the_eager_features_for_clouds_of_any_size(
    synthetic_dataset: Path,
) -> None:
    data = TrainingData(synthetic_dataset)
    ck = train(
        tiny_config(steps=2), data, generator=torch.Generator().manual_seed(0), progress=False
    )
    eager, compiled = Predictor(ck), Predictor(ck, compile=True)
    assert compiled.compiled and not eager.compiled
    pts = data.tiles[0].points
    # two point counts: dynamic shapes, the second cloud must not be run with the first's sizes
    for n in (3000, 4321):
        cloud = pts[np.random.default_rng(n).permutation(len(pts))[:n]]
        fe, se = eager.encode(cloud)
        fc, sc = compiled.encode(cloud)
        assert fc.shape == fe.shape == (n, ck.config.model.feature_dim)
        torch.testing.assert_close(fc, fe, rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(sc, se, rtol=1e-4, atol=1e-5)
