"""``scate_gym.observations``: BEV grid geometry, channels, the extra-channel hook, bad input."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import scate_gym  # noqa: F401 - registers the environments
from scate_gym.observations import (
    VECTOR_FIELDS,
    BevEncoder,
    BevObservation,
    layout_diff,
    make_bev_config,
)
from scate_gym.rotation import level_rotation
from tests.conftest import grid, make_terrain

LO, HI = -3.0, 3.0


def _raw_obs(points: np.ndarray, *, mask=None, roll=0.0, pitch=0.0, goal=(10.0, 0.0)) -> dict:
    """A raw env observation holding ``points`` (chassis frame) padded to 16 rows."""
    pts = np.zeros((16, 3), np.float32)
    pts[: len(points)] = points
    m = np.zeros(16, np.int8)
    m[: len(points)] = 1 if mask is None else mask
    state = np.zeros(12, np.float32)
    state[6], state[7] = roll, pitch
    return {"points": pts, "mask": m, "state": state, "goal": np.asarray(goal, np.float32)}


def _height_code(z: float) -> int:
    return int(1 + round((z - LO) / (HI - LO) * 254))


def _decode(code: np.ndarray) -> np.ndarray:
    return LO + (code.astype(np.float64) - 1.0) / 254.0 * (HI - LO)


def test_known_point_lands_in_its_cell_forward_up_left_left() -> None:
    enc = BevEncoder()  # 64 x 64 at 0.5 m, 8 m behind: x in [-8, 24), y in [-16, 16)
    channel = {name: k for k, name in enumerate(enc.channel_names)}
    ahead = [10.2, 3.1, 0.5]  # row floor((24 - 10.2) / 0.5) = 27, col floor((16 - 3.1) / 0.5) = 25
    far_ahead_right = [20.1, -5.0, -0.5]  # row 7, col 42
    bev = enc(_raw_obs(np.array([ahead, far_ahead_right])))["bev"]
    seen = np.argwhere(bev[channel["seen"]] > 0).tolist()
    assert sorted(seen) == [[7, 42], [27, 25]]
    assert bev[channel["max_height"], 27, 25] == _height_code(0.5)
    assert bev[channel["min_height"], 7, 42] == _height_code(-0.5)
    assert bev[channel["height_spread"], 27, 25] == 0
    # farther ahead = smaller row (forward is up), farther right = larger column.
    row, col = enc.cell_of(np.array([10.2, 20.1, -7.9, 30.0]), np.array([3.1, -5.0, 0.0, 0.0]))
    assert row.tolist() == [27, 7, 63, -1] and col.tolist() == [25, 42, 32, -1]
    centers = enc.cell_centers_m()
    assert centers.shape == (64, 64, 2)
    np.testing.assert_allclose(centers[27, 25], [10.25, 3.25])


def test_cell_statistics_masked_and_bad_points() -> None:
    enc = BevEncoder({"channels": ["max_height", "min_height", "height_spread", "density"]})
    pts = np.array(
        [
            [1.1, 0.1, -1.0],
            [1.2, 0.2, 0.4],
            [1.3, 0.3, 9.0],  # above the height range: clipped to 3 m
            [1.4, 0.4, 2.0],  # masked out
            [np.nan, 0.0, 0.0],  # not finite: dropped
            [100.0, 0.0, 0.0],  # outside the grid
        ]
    )
    bev = enc(_raw_obs(pts, mask=[1, 1, 1, 0, 1, 1]))["bev"]
    r, c = (int(v[0]) for v in enc.cell_of(np.array([1.2]), np.array([0.2])))
    assert bev[0, r, c] == _height_code(3.0)
    assert bev[1, r, c] == _height_code(-1.0)
    assert bev[2, r, c] == 255  # spread 4 m saturates spread_max_m = 2 m
    assert bev[3, r, c] == round(3 / 8 * 255)
    assert np.count_nonzero(bev[3]) == 1


def test_levelling_undoes_roll_and_pitch() -> None:
    """Flat ground 1.5 m below the sensor, seen from a rolled and pitched chassis."""
    xs, ys = np.meshgrid(np.arange(-6.0, 20.0, 0.5) + 0.25, np.arange(-10.0, 10.0, 0.5) + 0.25)
    heading = np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, -1.5)])
    roll, pitch = 0.15, -0.2
    chassis = heading @ level_rotation(roll, pitch)  # rows times R = R^T p: heading -> chassis
    obs = _raw_obs(np.zeros((0, 3)), roll=roll, pitch=pitch)
    obs["points"] = chassis.astype(np.float32)
    obs["mask"] = np.ones(len(chassis), np.int8)
    levelled = BevEncoder({"channels": ["max_height"]})(obs)["bev"][0]
    tilted = BevEncoder({"channels": ["max_height"], "level": False})(obs)["bev"][0]
    assert np.abs(_decode(levelled[levelled > 0]) + 1.5).max() < 0.05
    assert np.ptp(_decode(tilted[tilted > 0])) > 1.0


def test_levelling_matches_the_env_roll_pitch_convention() -> None:
    """On a 0.2 slope rising along +x the levelled grid rises 0.2 m per m ahead; the
    chassis-frame grid (tilted with the vehicle) is nearly flat."""
    size = (40.0, 20.0)
    x, _ = grid(size)
    env = gym.make(
        "ScaTE-OffRoad-v0",
        scene=make_terrain(0.2 * x, size_m=size),
        lidar={"channels": 16, "horizontal_resolution": 90, "vertical_fov_deg": [-40.0, 0.0]},
    )
    try:
        obs, info = env.reset(seed=0)
    finally:
        env.close()
    assert info["rpy_rad"][1] < -0.15  # nose up on the slope: negative pitch in PyBullet
    slopes = {}
    for level in (True, False):
        enc = BevEncoder({"channels": ["max_height"], "level": level})
        code = enc(obs)["bev"][0]
        centers = enc.cell_centers_m()[code > 0]
        z = _decode(code[code > 0])
        slopes[level] = np.polyfit(centers[:, 0], z, 1)[0]
    assert slopes[True] == pytest.approx(0.2, abs=0.03)
    assert abs(slopes[False]) < 0.05


def test_vector_scaling_goal_bearing_and_never_nan() -> None:
    enc = BevEncoder()
    vec = enc(_raw_obs(np.zeros((0, 3)), goal=(0.0, 20.0)))["vector"]
    f = {name: float(vec[k]) for k, name in enumerate(VECTOR_FIELDS)}
    assert (f["goal_cos"], f["goal_sin"]) == pytest.approx((0.0, 1.0))
    assert f["goal_distance"] == pytest.approx(20.0 / 50.0)
    assert f["goal_near"] == pytest.approx(1.0)
    bad = _raw_obs(np.array([[np.inf, 1.0, 1.0]]), goal=(np.nan, np.inf))
    bad["state"][:] = np.nan
    out = enc(bad)
    assert enc.observation_space.contains(out)
    assert np.isfinite(out["vector"]).all() and not out["bev"].any()
    at_goal = enc(_raw_obs(np.zeros((0, 3)), goal=(0.0, 0.0)))["vector"]
    assert at_goal[VECTOR_FIELDS.index("goal_cos")] == 1.0


def test_wrapped_env_passes_sb3_check_env_and_stays_in_space() -> None:
    env = BevObservation(gym.make("ScaTE-OffRoad-v0", scene="scenario_1", lidar="tiny"))
    try:
        sb3_check_env(env, warn=True)
        obs, _ = env.reset(seed=3)
        assert obs["bev"].shape == (4, 64, 64) and obs["bev"].dtype == np.uint8
        assert (obs["bev"][3] > 0).sum() > 50  # the LiDAR sees the ground around the car
        for _ in range(5):
            obs, *_ = env.step(np.array([0.5, 0.2], np.float32))
            assert env.observation_space.contains(obs)
    finally:
        env.close()


def test_extra_channel_hook() -> None:
    calls = []

    def hook(obs, info):
        calls.append(info.get("tag"))
        out = np.full((2, 64, 64), 0.5, np.float32)
        out[1, 0, 0] = np.nan
        out[1, 0, 1] = 7.0
        return out

    enc = BevEncoder(extra_channels=hook, extra_channel_names=("cost", "risk"))
    assert enc.channel_names[-2:] == ("cost", "risk")
    bev = enc(_raw_obs(np.zeros((0, 3))), {"tag": 1})["bev"]
    assert bev.shape == (6, 64, 64) and calls == [1]
    assert bev[4, 5, 5] == 128 and bev[5, 0, 0] == 0 and bev[5, 0, 1] == 255
    assert enc.layout()["bev"]["extra_channels"] == ["cost", "risk"]
    wrong = BevEncoder(extra_channels=lambda o, i: np.zeros((1, 32, 32)), extra_channel_names=["c"])
    with pytest.raises(ValueError, match=r"expected \(1, 64, 64\)"):
        wrong(_raw_obs(np.zeros((0, 3))))
    with pytest.raises(ValueError, match="go together"):
        BevEncoder(extra_channel_names=["cost"])
    with pytest.raises(ValueError, match="repeated"):
        BevEncoder(extra_channels=hook, extra_channel_names=["seen", "x"])


def test_bad_config_and_env_without_lidar() -> None:
    with pytest.raises(ValueError, match="valid keys"):
        make_bev_config({"cell_size": 0.5})
    with pytest.raises(ValueError, match="unknown channel"):
        make_bev_config({"channels": ["height"]})
    with pytest.raises(ValueError, match="behind_m"):
        make_bev_config({"behind_m": 40.0})
    env = gym.make("ScaTE-OffRoad-v0", scene="scenario_1", lidar=None)
    with pytest.raises(ValueError, match="lidar=None"):
        BevObservation(env)
    env.close()


def test_layout_diff_names_the_differences() -> None:
    a = BevEncoder().layout()
    b = BevEncoder({"cells": [32, 48], "cell_size_m": 1.0}).layout()
    diff = layout_diff(a, b)
    assert any(d.startswith("bev.shape:") for d in diff)
    assert any(d.startswith("config.cells:") for d in diff)
    assert layout_diff(a, BevEncoder().layout()) == []
    assert math.isclose(b["config"]["cell_size_m"], 1.0)
