"""``ScaTE-OffRoad-v0``: checkers, determinism, outcomes and bad input."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import scate_gym
from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Obstacle, Pose2D
from scate_gym.vehicle import load_vehicle
from tests.conftest import grid, make_terrain

NOISY_LIDAR = {"channels": 4, "horizontal_resolution": 32, "range_noise_std_m": 0.02}


@pytest.mark.parametrize("env_id", sorted(scate_gym.ENV_IDS))
def test_checkers_pass_for_every_id(env_id: str) -> None:
    env = gym.make(env_id, scene="scenario_1", lidar="tiny")
    try:
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=False)
    finally:
        env.close()
    expected = scate_gym.ENV_IDS[env_id].get("vehicle", "compact_car")
    assert env.unwrapped.vehicle.name == expected


@pytest.mark.slow
def test_checkers_pass_on_random_terrain() -> None:
    env = gym.make("ScaTE-OffRoad-v0", lidar="tiny")
    try:
        gym_check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


def _rollout(seed: int, steps: int = 200, **kwargs) -> list[dict[str, np.ndarray]]:
    env = gym.make("ScaTE-OffRoad-v0", lidar=NOISY_LIDAR, **kwargs)
    actions = np.random.default_rng(123).uniform(-1.0, 1.0, (steps, 2)).astype(np.float32)
    actions[:, 0] = np.abs(actions[:, 0])
    try:
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in actions:
            obs, _, terminated, truncated, _ = env.step(a)
            out.append(obs)
            assert env.observation_space.contains(obs)
            assert all(np.isfinite(v).all() for v in obs.values())
            if terminated or truncated:
                obs, _ = env.reset()
                out.append(obs)
    finally:
        env.close()
    return out


@pytest.mark.slow
def test_same_seed_same_observations_bitwise() -> None:
    a, b = _rollout(7), _rollout(7)
    assert len(a) == len(b) >= 201
    for oa, ob in zip(a, b, strict=True):
        for key in oa:
            np.testing.assert_array_equal(oa[key], ob[key])


def test_different_seed_different_terrain() -> None:
    envs = [gym.make("ScaTE-OffRoad-v0", lidar=None) for _ in range(2)]
    try:
        envs[0].reset(seed=1)
        envs[1].reset(seed=2)
        t0, t1 = (e.unwrapped.terrain for e in envs)
        assert t0.seed != t1.seed
        assert not np.array_equal(t0.heights_m, t1.heights_m)
    finally:
        for e in envs:
            e.close()


def test_terrain_seed_option_respects_the_split() -> None:
    env = gym.make("ScaTE-OffRoad-v0", lidar=None, split="test")
    try:
        env.reset(seed=0, options={"terrain_seed": 1_000_005})
        assert env.unwrapped.terrain.seed == 1_000_005
        with pytest.raises(ValueError, match="seed"):
            env.reset(seed=0, options={"terrain_seed": 5})
        with pytest.raises(ValueError, match=r"unknown reset option.*terrain_seed"):
            env.reset(options={"weather": "rain"})
    finally:
        env.close()


def test_bad_actions() -> None:
    env = gym.make("ScaTE-OffRoad-v0", scene="scenario_1", lidar=None)
    try:
        env.reset(seed=0)
        for bad in ([math.nan, 0.0], [0.0, math.inf]):
            with pytest.raises(ValueError, match="finite"):
                env.step(np.array(bad))
        with pytest.raises(ValueError, match=r"shape \(2,\)"):
            env.step(np.zeros(3))
    finally:
        env.close()


def test_out_of_range_actions_are_clipped() -> None:
    results = []
    for action in ([5.0, -3.0], [1.0, -1.0]):
        env = gym.make("ScaTE-OffRoad-v0", scene="scenario_1", lidar=None)
        env.reset(seed=0)
        for _ in range(20):
            obs, *_ = env.unwrapped.step(np.array(action))
        results.append(obs["state"])
        env.close()
    np.testing.assert_array_equal(results[0], results[1])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"vehicel": "suv"}, r"unknown key.*vehicel.*valid keys.*vehicle"),
        ({"vehicle": "tank"}, r"unknown vehicle 'tank'.*compact_car"),
        ({"scene": "moon"}, r"moon.*scenario_1"),
        ({"lidar": "velodyne"}, r"unknown lidar preset.*os128"),
        ({"split": "validation"}, r"split.*'train', 'test'"),
        ({"reward": {"sucess": 1.0}}, r"unknown key.*sucess"),
    ],
)
def test_bad_config_is_named(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        gym.make("ScaTE-OffRoad-v0", **kwargs)


def _drive(env: gym.Env, throttle: float, steps: int = 400) -> dict:
    env.reset(seed=0)
    info = {}
    for _ in range(steps):
        _, reward, terminated, truncated, info = env.step(np.array([throttle, 0.0]))
        assert reward == pytest.approx(sum(info["reward_terms"].values()))
        if terminated or truncated:
            assert terminated != truncated
            return info
    raise AssertionError(f"episode did not end, last outcome {info.get('outcome')}")


def _twisted_slope(final_deg: float) -> np.ndarray:
    """Side slope along x whose angle ramps from 0 (x < -4 m) to ``final_deg`` (x > 4 m)."""
    x, y = grid((40.0, 16.0))
    angle = np.radians(final_deg) * np.clip((x + 4.0) / 8.0, 0.0, 1.0)
    return np.tan(angle) * y


@pytest.mark.parametrize("vehicle", ["compact_car", "suv", "offroad_6x6"])
def test_slope_beyond_tipping_angle_rolls_over(vehicle: str) -> None:
    tip = load_vehicle(vehicle).static_tipping_angle_deg
    terrain = make_terrain(_twisted_slope(tip + 10.0), start=Pose2D(-12.0, 0.0, 0.0))
    env = gym.make("ScaTE-OffRoad-v0", vehicle=vehicle, scene=terrain, lidar=None)
    try:
        info = _drive(env, 0.4)
    finally:
        env.close()
    assert info["outcome"] == "rollover"
    assert info["position_m"][0] < 12.0


def test_slope_below_tipping_angle_is_driven() -> None:
    tip = load_vehicle("suv").static_tipping_angle_deg
    terrain = make_terrain(_twisted_slope(tip - 20.0), start=Pose2D(-12.0, 0.0, 0.0))
    env = gym.make("ScaTE-OffRoad-v0", vehicle="suv", scene=terrain, lidar=None)
    try:
        env.reset(seed=0)
        for _ in range(60):
            _, _, terminated, truncated, info = env.step(np.array([0.4, 0.0]))
            assert not terminated and not truncated, info["outcome"]
    finally:
        env.close()
    assert info["position_m"][0] > 0.0
    assert math.degrees(abs(info["rpy_rad"][0])) > tip - 30.0


def test_driving_into_a_tree_is_a_collision() -> None:
    tree = Obstacle("cylinder", int(SemanticClass.TREE), (0.0, 0.0, 3.0), (0.3, 0.3, 6.0))
    terrain = make_terrain(obstacles=(tree,))
    env = gym.make("ScaTE-OffRoad-v0", vehicle="suv", scene=terrain, lidar="tiny")
    try:
        info = _drive(env, 0.6)
    finally:
        env.close()
    assert info["outcome"] == "collision"
    assert info["collision_class"] == SemanticClass.TREE
    assert info["reward_terms"]["collision"] < 0


def test_reaching_the_goal_is_a_success() -> None:
    terrain = make_terrain(start=Pose2D(-10.0, 0.0, 0.0), goal=Pose2D(5.0, 0.0, 0.0))
    env = gym.make("ScaTE-OffRoad-v0", scene=terrain, lidar=None)
    try:
        info = _drive(env, 0.6)
    finally:
        env.close()
    assert info["outcome"] == "success"
    assert info["distance_to_goal_m"] <= terrain.goal_radius_m


def test_leaving_the_map_is_out_of_bounds() -> None:
    terrain = make_terrain(start=Pose2D(0.0, 0.0, math.pi / 2), goal=Pose2D(15.0, 0.0, 0.0))
    env = gym.make("ScaTE-OffRoad-v0", scene=terrain, lidar=None)
    try:
        info = _drive(env, 0.8)
    finally:
        env.close()
    assert info["outcome"] == "out_of_bounds"


def test_standing_still_is_stuck_and_a_short_limit_times_out() -> None:
    env = gym.make("ScaTE-OffRoad-v0", scene=make_terrain(), lidar=None, stuck_time_s=2.0)
    try:
        info = _drive(env, 0.0)
        assert info["outcome"] == "stuck"
    finally:
        env.close()
    env = gym.make("ScaTE-OffRoad-v0", scene=make_terrain(), lidar=None, time_limit_s=1.5)
    try:
        info = _drive(env, 0.5)
        assert info["outcome"] == "timeout"
    finally:
        env.close()


def test_physics_blow_up_ends_the_episode_without_nan() -> None:
    env = gym.make("ScaTE-OffRoad-v0", scene="scenario_1", lidar="tiny")
    try:
        obs0, _ = env.reset(seed=0)
        world = env.unwrapped.world
        real_step = world.step

        def exploding(action: np.ndarray):
            state = real_step(action)
            bad = state.linear_velocity_mps * np.nan
            return dataclasses.replace(state, linear_velocity_mps=bad)

        world.step = exploding
        obs, reward, terminated, truncated, info = env.step(np.array([0.5, 0.0]))
    finally:
        env.close()
    assert info["outcome"] == "physics_diverged"
    assert terminated and not truncated
    assert np.isfinite(reward)
    for key in obs:
        assert np.isfinite(obs[key]).all()
        np.testing.assert_array_equal(obs[key], obs0[key])


def _open_clients() -> int:
    return sum(p.isConnected(physicsClientId=i) for i in range(256))


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * 4096 / 2**20


@pytest.mark.slow
def test_resets_do_not_leak_clients_or_memory() -> None:
    before = _open_clients()
    env = gym.make("ScaTE-OffRoad-v0", lidar="tiny")
    spec = env.unwrapped.scene_spec
    endpoints = dataclasses.replace(spec.endpoints, distance_m=(12.0, 14.0), margin_m=3.0)
    small = dataclasses.replace(spec, size_m=(24.0, 24.0), endpoints=endpoints)
    env.close()
    env = gym.make("ScaTE-OffRoad-v0", scene=small, lidar="tiny")
    try:
        for seed in range(4):
            env.reset(seed=seed)
        rss = _rss_mb()
        for seed in range(4, 24):
            env.reset(seed=seed)
            env.step(np.array([0.5, 0.0]))
        growth = _rss_mb() - rss
        assert _open_clients() == before + 1
    finally:
        env.close()
    assert _open_clients() == before
    assert growth < 40.0, f"RSS grew by {growth:.1f} MB over 20 terrain rebuilds"


def _small_random_scene():
    spec = scate_gym.terrain.load_scene("random")
    endpoints = dataclasses.replace(spec.endpoints, distance_m=(12.0, 14.0), margin_m=3.0)
    return dataclasses.replace(spec, size_m=(24.0, 24.0), endpoints=endpoints)


def test_world_cache_reuses_built_worlds_and_evicts_the_least_recent() -> None:
    env = gym.make("ScaTE-OffRoad-v0", scene=_small_random_scene(), lidar=None, world_cache=2)
    base = env.unwrapped
    try:
        env.reset(seed=0, options={"terrain_seed": 11})
        w11 = base.world
        env.reset(options={"terrain_seed": 12})
        w12 = base.world
        env.reset(options={"terrain_seed": 11})
        assert base.world is w11 and base.terrain.seed == 11  # no rebuild
        assert base.cached_terrain_seeds == [12, 11]
        env.reset(options={"terrain_seed": 13})  # evicts 12, the least recently used
        assert base.cached_terrain_seeds == [11, 13]
        with pytest.raises(p.error):
            w12.client.getNumBodies()  # its PyBullet client is closed
        base.release_world(11)
        assert base.cached_terrain_seeds == [13]
    finally:
        env.close()
    assert base.cached_terrain_seeds == []


def test_held_scan_between_lidar_steps_and_scans_independent_of_the_rate() -> None:
    """``lidar_every = 3``: steps 1, 2 re-express the reset's scan in the current chassis
    frame; the scan at step 3 equals that of an env scanning every step (noise keyed by step)."""
    lidar = {**dataclasses.asdict(scate_gym.lidar.LIDAR_PRESETS["tiny"]), "range_noise_std_m": 0.05}
    envs = [
        gym.make("ScaTE-OffRoad-v0", scene="scenario_1", lidar=lidar, lidar_every=k) for k in (3, 1)
    ]
    try:
        (slow, info), (fast, _) = (e.reset(seed=4) for e in envs)
        np.testing.assert_array_equal(slow["points"], fast["points"])
        held = info["lidar_points_world"].copy()
        for step in range(1, 7):
            action = np.array([0.8, 0.3])
            (slow, _, _, _, info), (fast, _, _, _, fast_info) = (e.step(action) for e in envs)
            assert info["lidar_fresh"] == (step % 3 == 0) and fast_info["lidar_fresh"]
            if step % 3 == 0:
                np.testing.assert_array_equal(slow["points"], fast["points"])
                np.testing.assert_array_equal(
                    info["lidar_points_world"], fast_info["lidar_points_world"]
                )
                held = info["lidar_points_world"].copy()
                continue
            np.testing.assert_array_equal(info["lidar_points_world"], held)
            hit = slow["mask"].astype(bool)
            # the held scan in the current chassis frame: back to the world with the pose
            rot = scate_gym.rotation.rpy_matrix(*info["rpy_rad"])
            back = slow["points"][hit].astype(np.float64) @ rot.T + info["position_m"]
            np.testing.assert_allclose(back, held[hit], atol=1e-4)
            assert not np.array_equal(slow["points"], fast["points"])  # the vehicle moved
    finally:
        for e in envs:
            e.close()
