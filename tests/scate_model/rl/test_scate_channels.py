"""ScaTE cost channels of ``rl_ppo_scate``: frames, perception rate, reset, the real checkpoint."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import scate_gym  # noqa: F401 - registers the environments
from scate_gym.observations import BevConfig, BevEncoder, BevObservation
from scate_gym.vehicle import load_vehicle
from scate_model.rl.scate_channels import CHANNELS, ScateChannels, scate_channels
from tests.scate_model.nav.test_costmap import HeightPredictor

BEV = BevConfig(cells=(16, 16), cell_size_m=1.0, behind_m=4.0)
"""12 m ahead, 4 m behind, 8 m to each side."""
CAR = load_vehicle("compact_car")


def _cloud(obstacle_x_m: float) -> np.ndarray:
    """World points on a 0.25 m grid over [-20, 20]^2 at z = 0, raised to z = 1 (scored 0 by
    the fake predictor) where x > ``obstacle_x_m``."""
    g = np.arange(-20.0, 20.0, 0.25) + 0.125
    x, y = np.meshgrid(g, g, indexing="ij")
    z = np.where(x > obstacle_x_m, 1.0, 0.0)
    return np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1).astype(np.float32)


def _step(hook, points: np.ndarray, xy=(0.0, 0.0), yaw: float = 0.0, speed: float = 0.0):
    obs = {"mask": np.ones(len(points), np.int8)}
    info = {
        "position_m": np.array([xy[0], xy[1], 0.0]),
        "rpy_rad": np.array([0.0, 0.0, yaw]),
        "body_velocity_mps": np.array([speed, 0.0, 0.0]),
        "lidar_points_world": points,
    }
    return hook(obs, info)


def _hook(**kwargs) -> ScateChannels:
    return ScateChannels(
        BEV, CAR, predictor=HeightPredictor(static_n=CAR.static_wheel_load_n), **kwargs
    )


def test_channels_are_the_map_read_in_the_heading_frame() -> None:
    centres = BevEncoder(BEV).cell_centers_m()
    hook = _hook()
    out = _step(hook, _cloud(obstacle_x_m=5.0))
    assert out.shape == (len(CHANNELS), 16, 16) and out.dtype == np.float32
    score, known, force = out
    assert known.all()  # the cloud covers the whole grid
    ahead = centres[..., 0] > 5.5  # cell centres clear of the 0.25 m inflation
    clear = centres[..., 0] < 4.5
    assert (score[ahead] == 0).all() and (score[clear] == 1).all()
    # fake force = static load * (1 + z): 1 / 4 on flat ground, 2 / 4 on the raised part
    np.testing.assert_allclose(force[clear], 0.25, atol=1e-6)
    np.testing.assert_allclose(force[ahead], 0.5, atol=1e-6)

    # Facing +y (yaw 90 deg) the obstacle at world x > 5 lies to the vehicle's right.
    hook.reset()
    score = _step(hook, _cloud(obstacle_x_m=5.0), yaw=math.pi / 2)[0]
    right = centres[..., 1] < -5.5
    left = centres[..., 1] > -4.5
    assert (score[right] == 0).all() and (score[left] == 1).all()


def test_perception_runs_every_n_steps_and_the_map_keeps_what_it_saw() -> None:
    hook = _hook(perception_every=3)
    first = _step(hook, _cloud(obstacle_x_m=100.0))  # all flat: traversable
    assert (first[0] == 1).all()
    wall = _cloud(obstacle_x_m=5.0)
    for _ in range(2):  # steps 1 and 2: no perception, the map is unchanged
        np.testing.assert_array_equal(_step(hook, wall)[0], first[0])
    assert (_step(hook, wall)[0] == 0).any()  # step 3 perceives
    # An empty scan changes nothing: the map keeps what it has seen.
    kept = _step(hook, wall)
    for _ in range(3):
        np.testing.assert_array_equal(_step(hook, np.zeros((0, 3), np.float32)), kept)


def test_reset_forgets_the_map_and_the_force_follows_speed() -> None:
    hook = _hook()
    _step(hook, _cloud(obstacle_x_m=5.0))
    hook.reset()
    # After a reset a scan that covers only the strip x in [-2, 2] leaves the rest unknown.
    pts = _cloud(obstacle_x_m=100.0)
    strip = pts[np.abs(pts[:, 0]) < 2.0]
    score, known, force = _step(hook, strip)
    centres = BevEncoder(BEV).cell_centers_m()
    far = np.abs(centres[..., 0]) > 3.0
    assert not known[far].any() and (score[far] == 0).all() and (force[far] == 0).all()
    assert known[np.abs(centres[..., 0]) < 1.0].all()
    # The fake head's force grows with speed (1 + 0.1 |v|) on raised cells only.
    slow = _hook()
    fast = _hook()
    cloud = _cloud(obstacle_x_m=-100.0)  # all raised: z = 1
    f_slow = _step(slow, cloud, speed=0.0)[2]
    f_fast = _step(fast, cloud, speed=5.0)[2]
    np.testing.assert_allclose(f_slow, 0.5, atol=1e-6)
    np.testing.assert_allclose(f_fast, (1 + 1.5) / 4, atol=1e-6)


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="need the vehicle"):
        ScateChannels(BEV, None, predictor=HeightPredictor())
    with pytest.raises(ValueError, match="predictor is for 'suv'"):
        ScateChannels(BEV, CAR, predictor=HeightPredictor(vehicle="suv"))
    with pytest.raises(ValueError, match="perception_every"):
        _hook(perception_every=0)
    hook = _hook()
    with pytest.raises(ValueError, match="position_m"):
        hook({"mask": np.ones(1)}, {})
    with pytest.raises(ValueError, match="lidar_points_world"):
        hook({"mask": np.ones(1)}, {"position_m": np.zeros(3), "rpy_rad": np.zeros(3)})
    # diverged physics (NaN pose): zeros, never NaN
    out = _step(_hook(), _cloud(5.0), xy=(float("nan"), 0.0))
    assert np.isfinite(out).all() and not out.any()


def test_shipped_checkpoint_fills_the_channels_on_the_env_and_resets_with_it() -> None:
    """The factory ``rl_ppo_scate`` trains with, on the real env and the shipped checkpoint:
    every env reset starts an empty map (``BevObservation`` calls the hook's ``reset``)."""
    hook, names = scate_channels(BEV, CAR)
    assert names == CHANNELS
    env = BevObservation(
        gym.make("ScaTE-OffRoad-v0", vehicle="compact_car", scene="scenario_1", lidar="hdl32"),
        BEV,
        extra_channels=hook,
        extra_channel_names=names,
    )
    try:
        obs, _ = env.reset(seed=0)
        first = obs["bev"][-3:].copy()
        known = first[1] > 0
        assert known.mean() > 0.3, "the first scan should cover a good part of the grid"
        score = first[0][known]
        assert score.min() < score.max(), "the model should not score every cell alike"
        assert (first[0][~known] == 0).all() and (first[2][~known] == 0).all()
        for _ in range(6):
            obs, *_ = env.step(np.array([0.5, 0.0], np.float32))
        assert hook._steps == 7
        obs, _ = env.reset(seed=0)
        assert hook._steps == 1
        np.testing.assert_array_equal(obs["bev"][-3:], first)  # same seed, fresh map
    finally:
        env.close()


def test_terrain_cache_answers_a_revisited_terrain_without_the_network() -> None:
    """Training sets the terrain: a second episode over the cells a first one predicted skips
    the network and gives the same channels; without ``set_terrain`` (the benchmark) every
    perception runs the network."""
    hook = _hook(perception_every=1)
    cloud = _cloud(obstacle_x_m=5.0)
    hook.set_terrain(7)
    first = _step(hook, cloud)
    assert (hook.forward_passes, hook.cached_perceptions) == (1, 0)
    hook.reset()
    again = _step(hook, cloud)
    assert (hook.forward_passes, hook.cached_perceptions) == (1, 1)
    np.testing.assert_allclose(again, first, atol=1e-6)
    hook.set_terrain(8)  # another terrain: its own cache
    hook.reset()
    _step(hook, cloud)
    assert hook.forward_passes == 2
    hook.set_terrain(None)
    for _ in range(2):
        hook.reset()
        _step(hook, cloud)
    assert (hook.forward_passes, hook.cached_perceptions) == (4, 1)


def test_perception_rate_must_be_a_multiple_of_the_scan_rate() -> None:
    with pytest.raises(ValueError, match=r"perception_every \(5\) must be a multiple"):
        ScateChannels(
            BevConfig(cells=(16, 16), cell_size_m=1.0, behind_m=4.0, scan_every=2),
            CAR,
            predictor=HeightPredictor(static_n=CAR.static_wheel_load_n),
        )
