"""``scate_model.rl``: a short vectorised PPO run, resume, save/load, and refused policies."""

from __future__ import annotations

import csv
import io
import json
import shutil
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

import scate_gym  # noqa: F401 - registers the environments
from scate_gym.env import OUTCOMES
from scate_gym.observations import BevEncoder
from scate_gym.provenance import sha256_file
from scate_gym.vehicle import load_vehicle
from scate_model.rl.agent import PolicyMismatchError, RLAgent, UnsafePolicyError, policy_file
from scate_model.rl.cli import main as cli_main
from scate_model.rl.features import BevExtractor
from scate_model.rl.train import (
    _build_model,
    make_env,
    make_train_config,
    save_policy,
    slim_policy,
    train,
)

SMALL = {
    "vehicle": "compact_car",
    "scenes": ["scenario_1"],
    "lidar": "tiny",
    "n_envs": 2,
    "n_steps": 64,
    "batch_size": 64,
    "n_epochs": 2,
    "eval_episodes": 1,
    "eval_every_steps": 128,
    "checkpoint_every_steps": 128,
    "time_limit_s": 4.0,
}


def quarter_channel(bev, vehicle):
    """An extra-channel factory (by import string): one channel of 0.25 everywhere. Like the
    ScaTE channels it needs the vehicle (an agent loaded without one gets the manifest's)."""
    assert vehicle is not None and vehicle.name == "compact_car", vehicle
    h, w = bev.cells

    def hook(obs, info):
        return np.full((1, h, w), 0.25, np.float32)

    return hook, ("quarter",)


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 256-step PPO run on 2 SubprocVecEnv workers (forkserver)."""
    out = tmp_path_factory.mktemp("rl") / "ppo"
    config = make_train_config(SMALL, steps=256, vec_env="subproc")
    path = train(config, seed=3, out=out, progress=False)
    assert path == out / "policy.zip"
    return out


@pytest.fixture(scope="module")
def untrained_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A compact-car policy folder as a finished run writes it, without a PPO step: enough for
    the checks that read a policy folder, in the fast tier."""
    out = tmp_path_factory.mktemp("rl") / "untrained"
    config = make_train_config(SMALL, steps=64, n_envs=1, vec_env="dummy")
    venv = DummyVecEnv([lambda: make_env(config, "scenario_1")])
    try:
        model = _build_model(config, venv, seed=0)
    finally:
        venv.close()
    save_policy(model, out, config=config, seed=0)
    return out


def _raw_observations(n: int = 12) -> list[tuple[dict, dict]]:
    env = gym.make("ScaTE-OffRoad-v0", scene="scenario_1", lidar="tiny")
    rng = np.random.default_rng(0)
    try:
        obs, info = env.reset(seed=5)
        out = [(obs, info)]
        for _ in range(n - 1):
            obs, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            out.append((obs, info))
            if terminated or truncated:
                obs, info = env.reset()
    finally:
        env.close()
    return out


@pytest.mark.slow
def test_training_run_writes_every_artefact(run_dir: Path) -> None:
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["status"] == "done" and manifest["timesteps"] >= 256
    assert manifest["seed"] == 3 and manifest["vehicle"]["name"] == "compact_car"
    assert manifest["obs_layout"]["bev"]["shape"] == [4, 64, 64]
    assert manifest["env"]["train_reset_seeds"]["env1"]["first_seed"] == 4
    assert manifest["versions"]["stable_baselines3"]
    for name in ("policy.zip", "checkpoints/last.zip", "learning_curve.png"):
        assert (run_dir / name).stat().st_size > 0
    evals = _rows(run_dir / "eval.csv")
    assert [int(r["timesteps"]) for r in evals] == [128, 256]
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 for r in evals)
    train_rows = _rows(run_dir / "train.csv")
    assert train_rows, "4 s episodes: some must have ended in 128 steps per env"
    assert {r["outcome"] for r in train_rows} <= set(OUTCOMES)


@pytest.mark.slow
def test_resume_continues_from_the_checkpoint(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "resumed"
    shutil.copytree(run_dir, out)
    before = len(_rows(out / "train.csv"))
    config = make_train_config(SMALL, steps=384, vec_env="dummy")  # vec_env may change
    train(config, seed=3, out=out, progress=False)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "done" and manifest["timesteps"] == 384
    steps = [int(r["timesteps"]) for r in _rows(out / "train.csv")]
    assert len(steps) >= before and steps == sorted(steps)
    assert [int(r["timesteps"]) for r in _rows(out / "eval.csv")] == [128, 256, 384]
    with pytest.raises(ValueError, match=r"differs in: vehicle"):
        train(make_train_config(SMALL, steps=384, vehicle="suv"), seed=3, out=out)
    with pytest.raises(ValueError, match=r"seed: saved 3, wanted 4"):
        train(make_train_config(SMALL, steps=384), seed=4, out=out)


@pytest.mark.slow
def test_save_load_round_trip_gives_the_same_actions(tmp_path: Path) -> None:
    config = make_train_config(SMALL, steps=64, n_envs=1, vec_env="dummy")
    venv = DummyVecEnv([lambda: make_env(config, "scenario_1")])
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a few tiny batches: more threads only wait on busy cores
    try:
        model = _build_model(config, venv, seed=0)
        model.learn(64)
    finally:
        venv.close()
        torch.set_num_threads(threads)
    assert isinstance(model.policy.features_extractor, BevExtractor)
    save_policy(model, tmp_path, config=config, seed=0)
    in_memory = RLAgent.from_model(model, BevEncoder(config.bev))
    loaded = RLAgent(tmp_path, vehicle=load_vehicle("compact_car"))
    actions = []
    for obs, info in _raw_observations():
        a, b = in_memory.act(obs, info), loaded.act(obs, info)
        assert a.dtype == np.float32 and a.shape == (2,) and np.isfinite(a).all()
        np.testing.assert_array_equal(a, b)
        actions.append(a)
    assert np.ptp(np.array(actions), axis=0).max() > 0  # the actions depend on the observation

    # The shipped file holds no optimizer moments; the model in memory keeps them.
    assert len(model.policy.optimizer.state) > 0
    with zipfile.ZipFile(tmp_path / "policy.zip") as archive:
        saved = torch.load(io.BytesIO(archive.read("policy.optimizer.pth")), weights_only=True)
    assert saved["state"] == {} and saved["param_groups"]
    full = tmp_path / "full"
    full.mkdir()
    model.save(full / "policy.zip")
    shutil.copy(tmp_path / "manifest.json", full / "manifest.json")
    size = (full / "policy.zip").stat().st_size
    assert (tmp_path / "policy.zip").stat().st_size < 0.6 * size
    slim_policy(full)  # a policy saved with its moments, slimmed after the fact
    assert (full / "policy.zip").stat().st_size < 0.6 * size
    again = RLAgent(full, vehicle=load_vehicle("compact_car"))
    for (obs, info), a in zip(_raw_observations(), actions, strict=True):
        np.testing.assert_array_equal(again.act(obs, info), a)


def test_policy_for_another_vehicle_or_layout_is_refused(
    untrained_policy: Path, tmp_path: Path
) -> None:
    run_dir = untrained_policy
    with pytest.raises(PolicyMismatchError, match=r"vehicle 'compact_car', asked to drive 'suv'"):
        RLAgent(run_dir, vehicle=load_vehicle("suv"))
    with pytest.raises(PolicyMismatchError, match=r"bev\.shape: saved \[4, 64, 64\]"):
        RLAgent(run_dir, bev={"cells": [32, 32]})
    with pytest.raises(PolicyMismatchError, match=r"extra BEV channels \[\], got \['cost'\]"):
        RLAgent(run_dir, extra_channels=lambda o, i: None, extra_channel_names=["cost"])
    edited = tmp_path / "edited"
    shutil.copytree(run_dir, edited)
    manifest = json.loads((edited / "manifest.json").read_text())
    manifest["obs_layout"]["bev"]["channels"] = ["max_height", "seen", "density", "min_height"]
    (edited / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(PolicyMismatchError, match=r"bev\.channels: saved"):
        RLAgent(edited)
    agent = RLAgent.for_vehicle(load_vehicle("compact_car"), policy=run_dir)
    obs, info = _raw_observations(1)[0]
    assert np.isfinite(agent.act(obs, info)).all()


def test_cli_eval_reports_rates_and_rejects_a_mismatch(
    untrained_policy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir = untrained_policy
    args = ["eval", "--policy", str(run_dir), "--scenes", "scenario_1", "--no-progress"]
    assert cli_main([*args, "--vehicle", "suv"]) == 2
    assert "trained for vehicle 'compact_car'" in capsys.readouterr().err
    result = tmp_path / "eval.json"
    more = ["--episodes", "2", "--time-limit-s", "3", "--json", str(result)]
    assert cli_main([*args, "--vehicle", "compact_car", *more]) == 0
    data = json.loads(result.read_text())
    (row,) = data["results"]
    assert data["policy_sha256"] == sha256_file(policy_file(run_dir)) and "git_commit" in data
    assert row["episodes"] == 2 and sum(row["outcomes"].values()) == 2
    assert row["seeds"] == [0, 1]
    assert "success" in capsys.readouterr().out


def test_bad_train_config_is_rejected(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="valid keys"):
        make_train_config({"stepz": 10})
    with pytest.raises(ValueError, match="unknown vehicle"):
        train(make_train_config(SMALL, vehicle="tank"), seed=0, out=tmp_path / "x")
    assert not (tmp_path / "x").exists()
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not a scate-rl run"):
        train(make_train_config(SMALL), seed=0, out=tmp_path / "other")
    assert (tmp_path / "other" / "notes.txt").read_text() == "mine"


def test_one_update_in_process_writes_a_finished_run_and_a_rerun_keeps_it(tmp_path: Path) -> None:
    """The training loop in the fast tier: one PPO update on one in-process env."""
    config = make_train_config(
        SMALL,
        steps=32,
        n_envs=1,
        n_steps=32,
        batch_size=32,
        n_epochs=1,
        vec_env="dummy",
        eval_every_steps=10_000,
        checkpoint_every_steps=10_000,
    )
    out = tmp_path / "run"
    path = train(config, seed=1, out=out, progress=False)
    manifest = json.loads((out / "manifest.json").read_text())
    assert path == out / "policy.zip" and path.is_file()
    assert manifest["status"] == "done" and manifest["timesteps"] >= 32
    header = (out / "train.csv").read_text().splitlines()[0]
    assert header == "timesteps,env,scene,episode_return,episode_steps,outcome,wall_s"
    lines: list[str] = []
    before = path.stat().st_mtime_ns
    assert train(config, seed=1, out=out, progress=False, log=lines.append) == path
    assert path.stat().st_mtime_ns == before and "already trained" in " ".join(lines)
    with pytest.raises(ValueError):  # another seed into the same folder: refused, kept
        train(make_train_config(SMALL, steps=32, n_envs=1, vec_env="dummy"), seed=2, out=out)
    assert path.stat().st_mtime_ns == before


def test_extra_channel_factory_trains_saves_and_reloads(tmp_path: Path) -> None:
    spec = "tests.scate_model.rl.test_rl:quarter_channel"
    config = make_train_config(
        SMALL, steps=32, n_envs=1, n_steps=32, batch_size=32, extra_channels=spec
    )
    env = make_env(config, "scenario_1")
    venv = DummyVecEnv([lambda: env])
    try:
        obs, _ = env.reset(seed=0)
        assert obs["bev"].shape == (5, 64, 64) and (obs["bev"][4] == 64).all()
        model = _build_model(config, venv, seed=0)
    finally:
        venv.close()
    save_policy(model, tmp_path, config=config, seed=0)
    with pytest.raises(UnsafePolicyError, match="not one of"):  # a factory it does not ship
        RLAgent(tmp_path)
    agent = RLAgent(tmp_path, trust_factory=True)  # rebuilds the hook from its import string
    assert agent.encoder.channel_names[-1] == "quarter"
    raw, info = _raw_observations(1)[0]
    assert np.isfinite(agent.act(raw, info)).all()
    with pytest.raises(PolicyMismatchError, match=r"extra BEV channels \['quarter'\], got \['x'\]"):
        RLAgent(tmp_path, extra_channels=lambda o, i: None, extra_channel_names=["x"])
    with pytest.raises(ValueError, match="cannot load extra_channels"):
        make_env(make_train_config(SMALL, extra_channels="tests.nowhere:f"), "scenario_1")


def test_cli_train_takes_the_config_file_unless_a_flag_overrides(
    tmp_path: Path, monkeypatch
) -> None:
    """`scate-rl train --config F` keeps F's fields (steps, n_envs, algo, scenes) unless a flag
    is given: flag defaults must not override the file."""
    import scate_model.rl.train as rl_train

    seen = {}

    def fake_train(config, **kwargs):
        seen["config"] = config
        return tmp_path / "policy.zip"

    monkeypatch.setattr(rl_train, "train", fake_train)
    cfg = tmp_path / "c.toml"
    cfg.write_text('steps = 123\nn_envs = 2\nscenes = ["scenario_2"]\n')
    assert cli_main(["train", "--config", str(cfg), "--vehicle", "suv", "--out", "x"]) == 0
    config = seen["config"]
    assert (config.steps, config.n_envs, config.scenes, config.algo) == (
        123, 2, ("scenario_2",), "ppo"
    )  # fmt: skip
    assert cli_main(["train", "--config", str(cfg), "--vehicle", "suv", "--out", "x",
                     "--n-envs", "1", "--steps", "7"]) == 0  # fmt: skip
    assert (seen["config"].steps, seen["config"].n_envs) == (7, 1)
    assert cli_main(["train", "--vehicle", "suv", "--out", "x"]) == 2  # no steps anywhere
