"""Data pipeline, network, training, checkpoints and their bad inputs, on a synthetic dataset."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from scate_model.learn.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from scate_model.learn.config import METHODS, TrainConfig, load_train_config
from scate_model.learn.data import DataError, TrainingData
from scate_model.learn.predictor import PredictionError, Predictor
from scate_model.learn.train import build_model, compute_losses, initial_centre, make_batch, train
from tests.scate_model.conftest import (
    LABEL_KEYS,
    TINY_MODEL,
    synthetic_cloud,
    tiny_config,
    write_synthetic_dataset,
    write_synthetic_tiles,
)


def _crops(data: TrainingData, config: TrainConfig, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return [
        data.crop(
            rng,
            crop_points=config.crop_points,
            model=config.model,
            rotate=True,
            scale_range=(0.9, 1.1),
        )
        for _ in range(n)
    ]


def test_crops_are_centred_fixed_size_and_labelled(synthetic_dataset: Path) -> None:
    data = TrainingData(synthetic_dataset)
    config = tiny_config()
    for crop in _crops(data, config, 3):
        xyz = crop.levels.xyz[0]
        assert xyz.shape == (1024, 3)
        assert np.linalg.norm(xyz[:, :2], axis=1).min() < 0.2  # centred on a track point
        assert [len(x) for x in crop.levels.xyz] == [1024, 256, 64]
        assert crop.levels.neighbours[0].shape == (1024, 8)
        assert crop.positive.any()
        # labels exactly where positive; state finite everywhere
        assert (np.isfinite(crop.target).any(axis=1) == crop.positive).all()
        assert np.isfinite(crop.state).all()
        # heading rotated with the points: cos^2 + sin^2 = 1
        labelled = np.isfinite(crop.target)
        assert np.allclose(np.linalg.norm(crop.state[labelled][:, 1:], axis=1), 1.0, atol=1e-5)


@pytest.mark.parametrize("method", METHODS)
def test_model_overfits_one_tiny_batch(synthetic_dataset: Path, method: str) -> None:
    data = TrainingData(synthetic_dataset)
    config = tiny_config(
        method, model=TINY_MODEL.__class__(**{**TINY_MODEL.__dict__, "dropout": 0.0})
    )
    batch = make_batch(_crops(data, config, 2))
    net = build_model(config, data.num_wheels, seed=0)
    opt = torch.optim.Adam(net.parameters(), lr=0.01)
    first = None
    for step in range(40):
        losses = compute_losses(net, config, batch, step)
        if first is None:
            first = {k: float(v.detach()) for k, v in losses.items()}
        opt.zero_grad()
        losses["total"].backward()
        opt.step()
    last = {k: float(v) for k, v in compute_losses(net, config, batch, 40).items()}
    assert last["reg"] < first["reg"] - 0.5
    assert last["total"] < first["total"]


def test_training_is_reproducible_and_checkpoint_round_trips(
    synthetic_dataset: Path, tmp_path: Path
):
    data = TrainingData(synthetic_dataset)
    config = tiny_config(steps=6, checkpoint_every=3)
    a = train(config, data, generator=torch.Generator().manual_seed(3), progress=False)
    b = train(config, data, generator=torch.Generator().manual_seed(3), progress=False)
    c = train(config, data, generator=torch.Generator().manual_seed(4), progress=False)
    assert all(torch.equal(a.model[k], b.model[k]) for k in a.model)
    assert not all(torch.equal(a.model[k], c.model[k]) for k in a.model)
    path = tmp_path / "model.pt"
    save_checkpoint(path, a)
    loaded = load_checkpoint(path, method="scate", vehicle="suv")
    assert loaded.config == a.config and loaded.meta == a.meta
    assert {"command", "versions", "git_commit", "machine"} <= loaded.meta.keys()
    assert loaded.meta["versions"]["torch"] == torch.__version__
    assert all(torch.equal(a.model[k], loaded.model[k]) for k in a.model)
    assert all(a.model[k].dtype == loaded.model[k].dtype for k in a.model)


@pytest.mark.parametrize("ema_decay", [0.0, 0.9])
def test_interrupted_training_resumes_to_the_same_weights(
    synthetic_dataset: Path, tmp_path: Path, ema_decay: float
):
    data = TrainingData(synthetic_dataset)
    config = tiny_config(steps=8, checkpoint_every=4).replace(ema_decay=ema_decay)
    full = train(
        config,
        data,
        generator=torch.Generator().manual_seed(5),
        out_dir=tmp_path / "a",
        progress=False,
    )
    # a run stopped after 4 steps (its last.pt at step 4), then resumed with the same arguments
    short = config.replace(steps=4)
    train(
        short,
        data,
        generator=torch.Generator().manual_seed(5),
        out_dir=tmp_path / "b",
        progress=False,
    )
    ck = load_checkpoint(tmp_path / "b" / "last.pt")
    save_checkpoint(
        tmp_path / "b" / "last.pt", ck.__class__(config, ck.meta, ck.model, ck.train_state)
    )
    resumed = train(
        config,
        data,
        generator=torch.Generator().manual_seed(5),
        out_dir=tmp_path / "b",
        progress=False,
    )
    assert all(torch.equal(full.model[k], resumed.model[k]) for k in full.model)
    if ema_decay:  # the checkpoint holds the average, not the last weights
        plain = train(
            config.replace(ema_decay=0.0),
            data,
            generator=torch.Generator().manual_seed(5),
            progress=False,
        )
        assert any(not torch.equal(plain.model[k], full.model[k]) for k in full.model)
    rows = (tmp_path / "b" / "losses.csv").read_text().splitlines()
    assert len(rows) == 1 + 8
    assert (tmp_path / "a" / "losses.png").stat().st_size > 1000
    # another config in the same folder is refused
    with pytest.raises(CheckpointError, match="another run"):
        train(
            config.replace(lr=0.5),
            data,
            generator=torch.Generator().manual_seed(5),
            out_dir=tmp_path / "b",
            progress=False,
        )


def test_checkpoint_of_other_method_vehicle_or_schema_is_refused(
    synthetic_dataset: Path, tmp_path: Path
):
    data = TrainingData(synthetic_dataset)
    ck = train(
        tiny_config(steps=1), data, generator=torch.Generator().manual_seed(0), progress=False
    )
    path = tmp_path / "m.pt"
    save_checkpoint(path, ck)
    with pytest.raises(CheckpointError, match="method 'scate', not 'nnpu'"):
        load_checkpoint(path, method="nnpu")
    with pytest.raises(CheckpointError, match="vehicle 'suv', not 'compact_car'"):
        Predictor.from_checkpoint(path, vehicle="compact_car")
    payload = torch.load(path, weights_only=True)
    payload["schema_version"] = 99
    torch.save(payload, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match="schema 99"):
        load_checkpoint(tmp_path / "old.pt")
    # a pickle that would run code is not loaded
    import pickle

    class Evil:
        def __reduce__(self):
            return (shutil.rmtree, (str(tmp_path / "victim"),))

    (tmp_path / "victim").mkdir()
    with open(tmp_path / "evil.pt", "wb") as fh:
        pickle.dump({"format": "scate-checkpoint", "x": Evil()}, fh)
    with pytest.raises(CheckpointError, match="weights_only"):
        load_checkpoint(tmp_path / "evil.pt")
    assert (tmp_path / "victim").exists()


def test_bad_datasets_are_named(tmp_path: Path) -> None:
    cloud = synthetic_cloud()
    no_pos = dict(cloud, positive=np.zeros_like(cloud["positive"]))
    for k in ("force_mean_n", "force_peak_n", "imu_peak_z_mps2", "speed_mps", "heading_rad"):
        no_pos[k] = np.full_like(cloud[k], np.nan)
    write_synthetic_dataset(tmp_path / "nopos", no_pos)
    with pytest.raises(DataError, match="no positive points"):
        TrainingData(tmp_path / "nopos")
    nan_label = dict(cloud, force_peak_n=np.full_like(cloud["force_peak_n"], np.nan))
    write_synthetic_dataset(tmp_path / "nan", nan_label)
    with pytest.raises(DataError, match="NaN labels for every wheel"):
        TrainingData(tmp_path / "nan")
    small = {k: (v[:300] if k != "track_xy" else v) for k, v in cloud.items()}
    write_synthetic_dataset(tmp_path / "small", small)
    data = TrainingData(tmp_path / "small")
    with pytest.raises(DataError, match="no tile with a driven path has crop_points=1024"):
        _crops(data, tiny_config(), 1)


def test_crops_skip_a_small_tile_beside_a_big_one(tmp_path: Path) -> None:
    """A tile with a driven path but fewer points than a crop is never drawn: beside a big
    tile, the crops are those of the big tile alone; and when no driven tile is big enough,
    the error names the largest driven tile, not a larger one without a path."""
    cloud = synthetic_cloud()
    near = (np.abs(cloud["points"][:, 0]) < 1.5) & (np.abs(cloud["points"][:, 1]) < 1.5)
    small = {k: (v if k == "track_xy" else v[near]) for k, v in cloud.items()}
    small["track_xy"] = cloud["track_xy"][np.abs(cloud["track_xy"][:, 0]) < 1.4]
    assert 300 < len(small["points"]) < 1024 and small["positive"].any()
    config = tiny_config()
    alone = TrainingData(write_synthetic_tiles(tmp_path / "alone", [cloud]))
    both = TrainingData(write_synthetic_tiles(tmp_path / "both", [cloud, small]))
    assert both.num_points == alone.num_points + len(small["points"])
    # 16 crops: the small tile holds 1/6 of the path, so without the skip seed 0 draws it
    for a, b in zip(_crops(alone, config, 16), _crops(both, config, 16), strict=True):
        assert b.tile == 0
        assert np.array_equal(a.index, b.index)
        assert np.array_equal(a.levels.xyz[0], b.levels.xyz[0])
    # a bigger tile without a driven path does not count as a candidate, nor in the message
    undriven = dict(cloud, track_xy=np.zeros((0, 2), np.float32))
    undriven["positive"] = np.zeros_like(cloud["positive"])
    for key in LABEL_KEYS:
        undriven[key] = np.full_like(cloud[key], np.nan)
    data = TrainingData(write_synthetic_tiles(tmp_path / "undriven", [undriven, small]))
    with pytest.raises(DataError, match=f"tile_\\+001_\\+000.npz, has {len(small['points'])}"):
        _crops(data, config, 1)


def test_config_rejects_typos_and_too_small_crops(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('method = "scate"\nstpes = 3\n')
    with pytest.raises(ValueError, match="stpes"):
        load_train_config(path)
    with pytest.raises(ValueError, match="below the 512 points"):
        tiny_config(crop_points=300)
    with pytest.raises(ValueError, match="method 'deep' is not one of"):
        tiny_config("deep")


def test_predictor_encodes_any_cloud_and_queries_the_head(synthetic_dataset: Path) -> None:
    data = TrainingData(synthetic_dataset)
    ck = train(
        tiny_config(steps=2), data, generator=torch.Generator().manual_seed(0), progress=False
    )
    pred = Predictor(ck)
    pts = data.tiles[0].points[:5000] + np.array([100.0, -50.0, 3.0], np.float32)
    feats, score = pred.encode(pts)
    assert feats.shape == (5000, TINY_MODEL.feature_dim) and score.shape == (5000,)
    assert torch.isfinite(feats).all() and ((score >= 0) & (score <= 1)).all()
    f2, _ = pred.encode(pts)
    assert torch.equal(feats, f2)
    mean, std = pred.wheel_force(
        feats[:10], torch.full((10,), 2.0), torch.zeros(10), torch.arange(10) % 4
    )
    assert mean.shape == (10,) and (std > 0).all()
    with pytest.raises(PredictionError, match="at least 512"):
        pred.encode(pts[:100])
    bad = pts.copy()
    bad[3, 1] = np.nan
    with pytest.raises(PredictionError, match="NaN"):
        pred.encode(bad)
    with pytest.raises(PredictionError, match="wheel indices"):
        pred.wheel_force(feats[:2], torch.ones(2), torch.zeros(2), torch.tensor([0, 7]))


def test_svdd_warmup_places_the_centre_only_after_it(synthetic_dataset: Path) -> None:
    data = TrainingData(synthetic_dataset)
    config = tiny_config(steps=6, svdd_warmup_steps=3)
    batch = make_batch(_crops(data, config, 2))
    net = build_model(config, data.num_wheels, seed=0)
    for step in range(3):
        losses = compute_losses(net, config, batch, step)
        assert float(losses["svdd"]) == 0.0 and float(losses["ce"]) > 0.0
        assert not bool(net.centre_set) and float(net.centre.abs().sum()) == 0.0
    losses = compute_losses(net, config, batch, 3)
    assert bool(net.centre_set) and abs(float(net.centre.norm()) - 1.0) < 1e-5
    assert float(losses["svdd"]) > 0.0
    with pytest.raises(ValueError, match="svdd_warmup_steps"):
        tiny_config(steps=6, svdd_warmup_steps=6)


def _init_seed(generator_seed: int) -> int:
    """The seed ``train`` builds its model from: the first draw of its generator."""
    generator = torch.Generator().manual_seed(generator_seed)
    return torch.randint(0, 2**62, (2,), generator=generator).tolist()[0]


def test_frozen_prototypes_stay_put_and_round_trip(synthetic_dataset: Path, tmp_path: Path):
    data = TrainingData(synthetic_dataset)
    model = dataclasses.replace(
        TINY_MODEL, centre_prototype=True, freeze_prototypes=True, views=2, assignment="soft"
    )
    config = tiny_config(steps=4, model=model)
    assert "prototypes" not in dict(build_model(config, data.num_wheels, 0).named_parameters())
    ck = train(config, data, generator=torch.Generator().manual_seed(0), progress=False)
    init = build_model(config, data.num_wheels, _init_seed(0)).state_dict()
    assert torch.equal(init["prototypes"], ck.model["prototypes"])  # never moved
    assert not torch.equal(init["classifier.0.weight"], ck.model["classifier.0.weight"])
    save_checkpoint(tmp_path / "f.pt", ck)
    loaded = load_checkpoint(tmp_path / "f.pt")
    net = build_model(loaded.config, data.num_wheels, seed=1)
    net.load_state_dict(loaded.model)
    assert torch.equal(net.prototypes, ck.model["prototypes"])


def test_prototype_freeze_steps_hold_the_prototypes_then_learn_them(synthetic_dataset: Path):
    data = TrainingData(synthetic_dataset)
    seed = _init_seed(0)
    for steps, moved in ((2, False), (4, True)):
        model = dataclasses.replace(TINY_MODEL, prototype_freeze_steps=2)
        config = tiny_config(steps=steps, model=model)
        ck = train(config, data, generator=torch.Generator().manual_seed(0), progress=False)
        init = build_model(config, data.num_wheels, seed).state_dict()["prototypes"]
        assert torch.equal(init, ck.model["prototypes"]) is not moved


def test_two_view_scate_sees_the_same_points_differently(synthetic_dataset: Path) -> None:
    from scate_model.learn.train import second_view

    data = TrainingData(synthetic_dataset)
    model = dataclasses.replace(TINY_MODEL, views=2, assignment="soft", code_temperature=0.05)
    config = tiny_config(steps=3, model=model)
    crops = _crops(data, config, 2)
    view = second_view(crops, config, np.random.default_rng(0))
    a, b = crops[0].levels.xyz[0], view.xyz[0][0].numpy()
    # same points, same order: rotated and scaled about the crop centre, so distances to the
    # centre keep their ranks and z only scales
    assert a.shape == b.shape
    ra, rb = np.linalg.norm(a[:, :2], axis=1), np.linalg.norm(b[:, :2], axis=1)
    assert np.corrcoef(ra, rb)[0, 1] > 0.999 and not np.allclose(a, b)
    ck = train(config, data, generator=torch.Generator().manual_seed(0), progress=False)
    assert all(torch.isfinite(v).all() for v in ck.model.values() if v.is_floating_point())


@pytest.mark.parametrize("method", ["svdd", "soft_svdd"])
def test_euclidean_svdd_embedding_has_no_trivial_constant(
    synthetic_dataset: Path, method: str
) -> None:
    """Ruff et al.'s network: no bias in the head, no normalisation, so a zero feature maps to
    zero and no weights map every point onto C_p; the unit default stays as it was."""
    data = TrainingData(synthetic_dataset)
    model = dataclasses.replace(TINY_MODEL, svdd_embedding="euclidean")
    net = build_model(tiny_config(method, model=model), data.num_wheels, seed=0)
    assert net.euclidean
    assert all(getattr(m, "bias", None) is None for m in net.classifier)
    x = torch.randn(50, TINY_MODEL.feature_dim)
    z = net.embed(x)
    assert not torch.allclose(z.norm(dim=-1), torch.ones(50), atol=1e-3)
    assert torch.equal(net.embed(torch.zeros(3, TINY_MODEL.feature_dim)), torch.zeros(3, 8))
    unit = build_model(tiny_config(method), data.num_wheels, seed=0)
    assert not unit.euclidean
    assert torch.allclose(unit.embed(x).norm(dim=-1), torch.ones(50), atol=1e-5)
    scate = build_model(tiny_config("scate", model=model), data.num_wheels, seed=0)
    assert not scate.euclidean  # the option is for the SVDD baselines only
    with pytest.raises(ValueError, match="svdd_embedding"):
        dataclasses.replace(TINY_MODEL, svdd_embedding="sphere")


def test_initial_centre_pushes_small_components_out() -> None:
    zp = torch.tensor([[0.05, -0.02, 0.5, -0.3], [0.03, -0.06, 0.7, -0.5]])
    c = initial_centre(zp, euclidean=True)
    assert torch.allclose(c, torch.tensor([0.1, -0.1, 0.6, -0.4]))
    u = initial_centre(zp, euclidean=False)
    assert torch.allclose(u, F.normalize(zp.mean(dim=0), dim=0))


@pytest.mark.parametrize("svdd_embedding", ["unit", "euclidean"])
def test_soft_svdd_radius_leaves_nu_of_the_positives_outside(
    synthetic_dataset: Path, svdd_embedding: str
) -> None:
    """After training, R is solved once more on the final network: about ``nu`` of fresh
    positives score below 0.5. (Before, R^2 kept its value from the last refresh during
    training, here the warm-up's 0, and every positive scored below 0.5.)"""
    data = TrainingData(synthetic_dataset)
    model = dataclasses.replace(TINY_MODEL, svdd_embedding=svdd_embedding)
    config = tiny_config("soft_svdd", steps=8, nu=0.3, model=model)
    ckpt = train(config, data, generator=torch.Generator().manual_seed(0), progress=False)
    net = build_model(config, data.num_wheels, seed=0)
    net.load_state_dict(ckpt.model)
    net.eval()
    batch = make_batch(_crops(data, config, 6, seed=5))
    with torch.no_grad():
        score = net.score(net.features(batch.levels))[batch.positive]
    outside = float((score < 0.5).float().mean())
    assert 0.15 < outside < 0.45, outside


def test_nnpu_logs_its_risk_while_it_ascends(synthetic_dataset: Path, monkeypatch) -> None:
    """Where the negative risk falls below -beta, nnPU back-propagates ``-gamma`` times it (a
    gradient-ascent step, a loss near 0.5 here), while ``cls`` (the ``losses.csv`` column
    that ranks ``--restarts``) is the non-negative risk estimate, near 0 for this separation."""
    data = TrainingData(synthetic_dataset)
    config = tiny_config("nnpu")
    batch = make_batch(_crops(data, config, 2))
    net = build_model(config, data.num_wheels, seed=0)
    pos = batch.positive
    # positives scored positive, unlabeled negative: R_u^- ~ 0 < pi R_p^- ~ pi
    monkeypatch.setattr(net, "embed", lambda x: torch.where(pos, 10.0, -10.0).to(x.dtype))
    losses = compute_losses(net, config, batch, 0)
    prior = config.class_prior
    negative = torch.sigmoid(torch.tensor(-10.0)) - prior * torch.sigmoid(torch.tensor(10.0))
    assert negative < -config.nnpu_beta
    risk = prior * torch.sigmoid(torch.tensor(-10.0))  # pi R_p^+ + max(0, negative)
    torch.testing.assert_close(losses["cls"], risk)
    ascent = losses["total"] - config.regression_weight * losses["reg"]
    torch.testing.assert_close(ascent, -config.nnpu_gamma * negative, rtol=1e-5, atol=1e-6)
