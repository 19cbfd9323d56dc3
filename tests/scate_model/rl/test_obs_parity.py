"""The policy sees the same observation in training (the fast env: LiDAR every ``scan_every``
steps, terrain pool) as in the benchmark (:class:`RLAgent` on an env that scans every step)."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import scate_gym  # noqa: F401 - registers the environments
from scate_gym.vehicle import load_vehicle
from scate_model.rl.agent import PolicyMismatchError, RLAgent
from scate_model.rl.config import ENV_ID
from scate_model.rl.envs import env_kwargs
from scate_model.rl.train import _build_model, make_env, make_train_config, save_policy

CONFIG = {
    "vehicle": "compact_car",
    "scenes": ["scenario_1"],
    "lidar": "tiny",
    "n_envs": 1,
    "n_steps": 16,
    "batch_size": 16,
    "bev": {"scan_every": 3},
}


@pytest.fixture(scope="module")
def policy(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("rl") / "scan3"
    config = make_train_config(CONFIG)
    venv = DummyVecEnv([lambda: make_env(config, "scenario_1")])
    try:
        model = _build_model(config, venv, seed=0)
    finally:
        venv.close()
    save_policy(model, out, config=config, seed=0)
    return out, config


def test_benchmark_agent_sees_the_training_observation(policy: tuple[Path, object]) -> None:
    folder, config = policy
    train_env = make_env(config, "scenario_1")  # lidar_every = 3
    kwargs = {**env_kwargs(config, "scenario_1", "train", jitter=True), "lidar_every": 1}
    bench_env = gym.make(ENV_ID, **kwargs)  # what scate-bench gives the agent: a scan a step
    agent = RLAgent(folder, vehicle=load_vehicle("compact_car"))
    rng = np.random.default_rng(2)
    try:
        seen, _ = train_env.reset(seed=8)
        obs, info = bench_env.reset(seed=8)
        agent.reset()
        for step in range(10):
            mine = agent.observe(obs, info)
            assert mine.keys() == seen.keys()
            for key in seen:
                np.testing.assert_array_equal(mine[key], seen[key], err_msg=f"{key} {step}")
            assert info["lidar_fresh"]
            action = np.array([0.9, rng.uniform(-1, 1)], np.float32)
            seen, *_ = train_env.step(action)
            obs, _, _, _, info = bench_env.step(action)
        assert seen["bev"][-1].any(), "the grid holds LiDAR returns"
    finally:
        train_env.close()
        bench_env.close()


def test_policy_with_another_scan_rate_is_refused(policy: tuple[Path, object]) -> None:
    folder, config = policy
    bev = {**config.bev.as_dict(), "scan_every": 1}
    with pytest.raises(PolicyMismatchError, match=r"config\.scan_every: saved 3"):
        RLAgent(folder, bev=bev)
