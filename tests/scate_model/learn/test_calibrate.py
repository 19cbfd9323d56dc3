"""Label-free operating points: the positives' score quantiles, Otsu's threshold and the
``score_midpoint = "otsu"`` radius."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from scate_model.learn.calibrate import (
    add_score_quantiles,
    main,
    otsu_threshold,
    set_otsu_midpoint,
    tile_scores,
)
from scate_model.learn.checkpoint import load_checkpoint, save_checkpoint
from scate_model.learn.data import TrainingData
from scate_model.learn.predictor import PredictionError, Predictor
from scate_model.learn.train import train
from tests.scate_model.conftest import (
    TINY_MODEL,
    synthetic_cloud,
    tiny_config,
    write_synthetic_dataset,
)


def test_otsu_threshold_falls_between_two_groups() -> None:
    rng = np.random.default_rng(0)
    low, high = rng.normal(0.15, 0.04, 2000), rng.normal(0.75, 0.05, 6000)
    t = otsu_threshold(np.clip(np.concatenate([low, high]), 0, 1))
    assert (low < t).mean() > 0.99 and (high >= t).mean() > 0.99
    # a bin edge, and the split of a two-valued sample lies between the values
    assert t * 256 == pytest.approx(round(t * 256))
    assert 0.2 < otsu_threshold(np.array([0.2] * 10 + [0.9] * 30 + [np.nan])) <= 0.9
    with pytest.raises(ValueError, match="one histogram bin"):
        otsu_threshold(np.full(50, 0.4))
    with pytest.raises(ValueError, match="finite"):
        otsu_threshold(np.array([np.nan]))


def _train(data: TrainingData, method: str = "scate", **kwargs):
    """A tiny training run from generator seed 0 (no progress bar)."""
    config = tiny_config(method, **kwargs)
    return train(config, data, generator=torch.Generator().manual_seed(0), progress=False)


def _scores(ckpt, data: TrainingData) -> np.ndarray:
    pred = Predictor(ckpt)
    return np.concatenate([tile_scores(pred, data, i) for i in range(len(data.tiles))])


def test_otsu_midpoint_puts_half_at_otsu_and_rewriting_equals_training(
    synthetic_dataset: Path, tmp_path: Path
) -> None:
    data = TrainingData(synthetic_dataset)
    plain = _train(data, steps=4)
    otsu_model = dataclasses.replace(TINY_MODEL, score_midpoint="otsu")
    trained = _train(data, steps=4, model=otsu_model)
    # the same weights, another radius: a monotone change of the score
    assert all(torch.equal(plain.model[k], trained.model[k]) for k in plain.model if k != "radius2")
    before, after = _scores(plain, data), _scores(trained, data)
    t = otsu_threshold(before)  # the synthetic dataset has fewer tiles than the 8 sampled
    assert (np.diff(after[np.argsort(before)]) >= -1e-6).all()  # same order, up to rounding
    assert float(trained.model["radius2"]) != pytest.approx(float(plain.model["radius2"]))
    near = np.abs(before - t) > 1e-3  # points not on the threshold itself
    assert np.array_equal((before >= t)[near], (after >= 0.5)[near])
    # rewriting the plain checkpoint gives the checkpoint trained with the option
    path = tmp_path / "plain.pt"
    save_checkpoint(path, plain)
    assert main(["--data", str(synthetic_dataset), "--otsu-midpoint", str(path)]) == 0
    rewritten = load_checkpoint(path)
    assert rewritten.config == trained.config
    assert all(torch.equal(rewritten.model[k], trained.model[k]) for k in trained.model)
    assert rewritten.meta["positive_score_quantiles"] == trained.meta["positive_score_quantiles"]
    with pytest.raises(ValueError, match="already has score_midpoint 'otsu'"):
        set_otsu_midpoint(path, data)


def test_otsu_midpoint_is_refused_where_it_means_nothing(
    synthetic_dataset: Path, tmp_path: Path
) -> None:
    otsu_model = dataclasses.replace(TINY_MODEL, score_midpoint="otsu")
    for method in ("soft_svdd", "nnpu"):
        with pytest.raises(ValueError, match="'otsu' is for scate and svdd"):
            tiny_config(method, model=otsu_model)
    with pytest.raises(ValueError, match="needs score = 'radius'"):
        dataclasses.replace(TINY_MODEL, score_midpoint="otsu", score="cosine")
    data = TrainingData(synthetic_dataset)
    nnpu = _train(data, "nnpu", steps=2)
    path = tmp_path / "nnpu.pt"
    save_checkpoint(path, nnpu)
    with pytest.raises(ValueError, match="scate or svdd checkpoint"):
        set_otsu_midpoint(path, data)


def test_calibration_stores_positive_score_quantiles_and_keeps_the_weights(
    synthetic_dataset: Path, tmp_path: Path
) -> None:
    data = TrainingData(synthetic_dataset)
    ck = _train(data, steps=3)
    q = np.asarray(ck.meta["positive_score_quantiles"])
    assert q.shape == (101,) and (np.diff(q) >= 0).all() and 0 <= q[0] and q[-1] <= 1
    # the quantiles are those of the positives' scores, the whole tile through the network
    pred = Predictor(ck)
    tile = data.tiles[0]
    scores = pred.score(pred.features(tile.points - tile.points.mean(axis=0))).numpy()
    assert q[20] == pytest.approx(np.quantile(scores[tile.positive], 0.2), abs=1e-6)
    assert pred.positive_score_quantile(0.2) == pytest.approx(q[20])
    assert pred.positive_score_quantile(0.205) == pytest.approx(0.5 * (q[20] + q[21]))
    with pytest.raises(PredictionError, match=r"fraction must be in \[0, 1\]"):
        pred.positive_score_quantile(1.5)
    # an old checkpoint without them: the error gives the command; calibrating adds them
    # and leaves config and weights bitwise as they were
    meta = {k: v for k, v in ck.meta.items() if not k.startswith("positive_score_quantiles")}
    path = tmp_path / "old.pt"
    save_checkpoint(path, dataclasses.replace(ck, meta=meta))
    with pytest.raises(PredictionError, match=r"python -m scate_model\.learn\.calibrate --data"):
        Predictor.from_checkpoint(path).positive_score_quantile(0.2)
    assert main(["--data", str(synthetic_dataset), str(path)]) == 0
    again = load_checkpoint(path)
    assert np.allclose(again.meta["positive_score_quantiles"], q)
    assert again.config == ck.config
    assert all(torch.equal(again.model[k], ck.model[k]) for k in ck.model)
    other = write_synthetic_dataset(tmp_path / "car", synthetic_cloud(), vehicle="compact_car")
    with pytest.raises(ValueError, match="of vehicle 'compact_car', the checkpoint of 'suv'"):
        add_score_quantiles(path, TrainingData(other))
