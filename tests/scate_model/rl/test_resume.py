"""Exact resume of ``scate-rl train`` (PPO) and the replayable training env.

A run of K steps straight and a run of K/2 steps resumed to K give the same weights, the same
optimiser state and the same training-episode rows: the checkpoint holds the model, the global
RNG states and every env's replay record, on a random-layout scene with a terrain pool and a
held LiDAR scan (``bev.scan_every``), episodes short enough that envs reset mid-rollout.
"""

from __future__ import annotations

import csv
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from scate_model.rl.agent import read_policy_weights
from scate_model.rl.envs import make_env
from scate_model.rl.train import LAST_STATE, make_train_config, train

SCENE = """\
size_m = [20.0, 20.0]
cell_size_m = 0.2
goal_radius_m = 1.5
train_seeds = [0, 1000]
test_seeds = [1000, 1100]

[endpoints]
distance_m = [10.0, 14.0]
margin_m = 2.0
yaw_jitter_deg = 20.0

[base]
amplitude_m = 0.2
wavelengths_m = [10.0, 5.0]

[[bump_groups]]
count = 4

[[rock_groups]]
count = 3
"""


@pytest.fixture(scope="module")
def small_config(tmp_path_factory: pytest.TempPathFactory) -> dict:
    scene = tmp_path_factory.mktemp("scene") / "small.toml"
    scene.write_text(SCENE)
    return {
        "vehicle": "compact_car",
        "scenes": [str(scene)],
        "lidar": "tiny",
        "n_envs": 2,
        "vec_env": "dummy",
        "n_steps": 32,
        "batch_size": 32,
        "n_epochs": 2,
        "eval_every_steps": 0,
        "eval_episodes": 1,
        "checkpoint_every_steps": 64,
        "time_limit_s": 1.5,
        "terrain_pool": 2,
        "terrain_refresh_episodes": 2,
        "bev": {"cells": [16, 16], "behind_m": 2.0, "scan_every": 2},
    }


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def _optimizer(path: Path) -> dict:
    with zipfile.ZipFile(path) as archive:
        raw = archive.read("policy.optimizer.pth")
    return torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)


def _assert_same_tree(a: object, b: object) -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys()
        for k in a:
            _assert_same_tree(a[k], b[k])
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _assert_same_tree(x, y)
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b)
    else:
        assert a == b


@pytest.mark.slow
def test_resumed_run_equals_the_straight_run_bit_for_bit(
    small_config: dict, tmp_path: Path
) -> None:
    steps = 256  # 4 rollouts of 2 x 32 steps; the split at 128 is a rollout boundary
    straight = tmp_path / "straight"
    train(make_train_config(small_config, steps=steps), seed=5, out=straight, progress=False)
    split = tmp_path / "split"
    train(make_train_config(small_config, steps=steps // 2), seed=5, out=split, progress=False)
    state = json.loads((split / LAST_STATE).read_text())
    assert state["timesteps"] == steps // 2
    assert any(env["actions"] for env in state["envs"]), "checkpoint mid-episode: a replay"
    train(make_train_config(small_config, steps=steps), seed=5, out=split, progress=False)

    a, b = read_policy_weights(straight / "policy.zip"), read_policy_weights(split / "policy.zip")
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    _assert_same_tree(
        _optimizer(straight / "checkpoints" / "last.zip"),
        _optimizer(split / "checkpoints" / "last.zip"),
    )
    rows = _rows(straight / "train.csv")
    assert len(rows) >= 4, "1.5 s episodes: several ended in 128 steps per env"
    assert rows == _rows(split / "train.csv")
    # a checkpoint of the second half replays as well (no drift across two resumes)
    assert json.loads((split / LAST_STATE).read_text()) == json.loads(
        (straight / LAST_STATE).read_text()
    )


def test_replayed_env_continues_like_the_original(small_config: dict) -> None:
    config = make_train_config(small_config)
    env, twin = make_env(config, config.scenes[0]), make_env(config, config.scenes[0])
    rng = np.random.default_rng(0)
    try:
        obs, _ = env.reset(seed=11)
        terrains = set()
        for _ in range(47):  # 1.5 s episodes: resets, pool fills and refreshes
            obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            if terminated or truncated:
                terrains.add(env.unwrapped.terrain.seed)
                obs, _ = env.reset()
        assert len(terrains) >= 2
        state = json.loads(json.dumps(env.get_state()))  # what a checkpoint stores
        replayed = twin.restore(state)
        for key in obs:
            np.testing.assert_array_equal(replayed[key], obs[key])
        assert twin.unwrapped.terrain.seed == env.unwrapped.terrain.seed
        for _ in range(10):
            action = rng.uniform(-1, 1, 2).astype(np.float32)
            x, y = env.step(action), twin.step(action)
            for key in x[0]:
                np.testing.assert_array_equal(x[0][key], y[0][key])
            assert x[1:4] == y[1:4]
            if x[2] or x[3]:
                env.reset()
                twin.reset()
    finally:
        env.close()
        twin.close()


def test_terrain_pool_draws_train_seeds_and_refreshes(small_config: dict) -> None:
    config = make_train_config(small_config, terrain_pool=2, terrain_refresh_episodes=3)
    env = make_env(config, config.scenes[0])
    try:
        pool = env.env.env.env  # Replayable > _SlimInfo > BevObservation > TerrainPool
        seeds = []
        for k in range(8):
            env.reset(seed=21 if k == 0 else None)
            seeds.append(env.unwrapped.terrain.seed)
            assert sorted(env.unwrapped.cached_terrain_seeds) == sorted(pool.seeds)
        lo, hi = env.unwrapped.scene_spec.train_seeds
        assert all(lo <= s < hi for s in seeds)
        # episodes 0, 1 fill the pool; 3 and 6 bring a new terrain; the others reuse the pool
        assert len(set(seeds[:2])) == 2 and set(seeds[2:3]) <= set(seeds[:2])
        assert seeds[3] not in seeds[:3] and seeds[6] not in seeds[:6]
        assert len(set(seeds)) == 4
    finally:
        env.close()
