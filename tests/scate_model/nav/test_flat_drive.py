"""Every SMPPI method drives to a goal 30 m ahead on flat open ground with the shipped compact
car checkpoint: no cost term holds a vehicle at its start where nothing is in the way (the
``no_classification`` ablation used to stand still, its Stabilizing priced above its goal
gain). One method runs in the fast tier, the others are ``slow``."""

from __future__ import annotations

from collections.abc import Iterator

import gymnasium as gym
import numpy as np
import pytest

import scate_gym  # noqa: F401 - registers the environments
from scate_gym.episode import load_agent, run_episode_log
from scate_gym.methods import METHODS
from scate_gym.terrain import Pose2D
from scate_gym.vehicle import load_vehicle
from tests.conftest import make_terrain

FAST = {"smppi": {"num_samples": 256}, "perception_every": 4}
"""A quarter of the default samples and half the scans (the network's pass over a scan is most
of the time): the test asks whether the cost lets the vehicle go, not how well it plans."""


@pytest.fixture(scope="module")
def flat_env() -> Iterator[gym.Env]:
    terrain = make_terrain(
        size_m=(60.0, 24.0), start=Pose2D(-20.0, 0.0, 0.0), goal=Pose2D(10.0, 0.0, 0.0)
    )
    env = gym.make("ScaTE-OffRoad-v0", vehicle="compact_car", scene=terrain, lidar="hdl32")
    yield env
    env.close()


def _drive(env: gym.Env, method: str) -> tuple[str, float, dict[str, int]]:
    spec = METHODS[method]
    agent = load_agent(spec.agent, load_vehicle("compact_car"), seed=0, **{**spec.kwargs, **FAST})
    log = run_episode_log(env, agent, 0, max_steps=150)
    pos = np.asarray(log.positions_m)
    return log.outcome, float(pos[-1, 0] - pos[0, 0]), agent.recovery


def _check(env: gym.Env, method: str) -> None:
    outcome, ahead, recovery = _drive(env, method)
    assert outcome == "success", (method, outcome, ahead, recovery)
    assert ahead > 27.0  # the goal region starts 28 m ahead
    assert recovery["backoffs"] == 0, recovery  # nothing to recover from on flat ground


def test_no_classification_drives_to_a_goal_on_flat_ground(flat_env: gym.Env) -> None:
    _check(flat_env, "no_classification")


@pytest.mark.slow
@pytest.mark.parametrize(
    "method", ["scate", "no_regression", "wheel_impact", "scate_nav", "oracle", "geometric"]
)
def test_every_smppi_method_drives_to_a_goal_on_flat_ground(flat_env: gym.Env, method: str) -> None:
    _check(flat_env, method)
