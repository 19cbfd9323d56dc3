"""Planner dynamics: bounds, batching, wheel layout, and agreement with the PyBullet world."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from scate_gym.terrain import Pose2D
from scate_gym.vehicle import load_vehicle
from scate_gym.world import World
from scate_model.nav.dynamics import NX, VehicleDynamics, state_from_info
from tests.conftest import make_terrain

VEHICLES = ("compact_car", "suv", "offroad_6x6")


def _run(dyn: VehicleDynamics, actions: np.ndarray, state: torch.Tensor) -> torch.Tensor:
    """States (T, nx) after each of ``actions (T, 2)`` from ``state (nx,)``."""
    out = []
    s = state[None]
    for a in actions:
        s = dyn(s, torch.as_tensor(a, dtype=torch.float32)[None])
        out.append(s[0])
    return torch.stack(out)


@pytest.mark.parametrize("name", VEHICLES)
def test_speed_and_steering_stay_within_the_spec_limits(name: str) -> None:
    dyn = VehicleDynamics(name)
    spec = dyn.spec
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.5, 1.5, (400, 2))  # outside the box too: clamped
    actions[:150, 0] = 1.0  # long full throttle: reaches top speed
    states = _run(dyn, actions, torch.zeros(NX))
    speed, steer = states[:, 3], states[:, 4]
    assert float(speed.max()) <= spec.top_speed_mps + 1e-5
    assert float(speed.max()) > 0.9 * spec.top_speed_mps
    assert float(speed.min()) >= -spec.reverse_speed_mps - 1e-5
    max_steer = math.radians(spec.max_steer_deg)
    assert float(steer.abs().max()) <= max_steer + 1e-6
    step = math.radians(spec.steer_rate_deg_s) * dyn.dt_s
    d_steer = torch.diff(torch.cat([torch.zeros(1), steer]))
    assert float(d_steer.abs().max()) <= step + 1e-6
    assert torch.isfinite(states).all()


def test_braking_stops_without_reversing_and_slow_negative_throttle_reverses() -> None:
    dyn = VehicleDynamics("suv")
    s = torch.tensor([0.0, 0.0, 0.0, 6.0, 0.0])
    states = _run(dyn, np.tile([-1.0, 0.0], (12, 1)), s)
    speed = torch.cat([s[3:4], states[:, 3]])
    braking = speed[:-1] > 0.5  # World: negative throttle brakes only above 0.5 m/s
    assert bool(braking[:5].all())
    assert bool((speed[1:][braking] >= 0.0).all())
    decel = (speed[:-1] - speed[1:])[braking & (speed[1:] > 0)] / dyn.dt_s
    assert float(decel.min()) > 0.9 * dyn.brake_accel_mps2
    # Standing still, a negative throttle reverses (as World._apply_drive does).
    rev = _run(dyn, np.tile([-1.0, 0.0], (30, 1)), torch.zeros(NX))
    assert float(rev[-1, 3]) < -0.5
    assert float(rev[-1, 0]) < 0.0


def test_batch_equals_one_by_one() -> None:
    dyn = VehicleDynamics("offroad_6x6")
    gen = torch.Generator().manual_seed(3)
    states = torch.randn(64, NX, generator=gen) * torch.tensor([10.0, 10.0, 3.0, 4.0, 0.3])
    actions = torch.rand(64, 2, generator=gen) * 2 - 1
    batched = dyn(states, actions)
    single = torch.stack([dyn(states[i : i + 1], actions[i : i + 1])[0] for i in range(64)])
    torch.testing.assert_close(batched, single)


def test_turning_follows_the_bicycle_and_turns_left_for_positive_steer() -> None:
    dyn = VehicleDynamics("compact_car")
    states = _run(dyn, np.tile([0.3, 1.0], (40, 1)), torch.tensor([0, 0, 0, 2.0, 0]))
    assert float(states[-1, 2]) > 0.5  # yaw grew: a left turn
    v, steer = states[-1, 3], states[-1, 4]
    expected = float(v * torch.tan(steer) / dyn.wheelbase_m)
    yaw_rate = float(states[-1, 2] - states[-2, 2]) / dyn.dt_s
    assert yaw_rate == pytest.approx(expected, rel=0.1)


@pytest.mark.parametrize("name", VEHICLES)
def test_wheel_positions_follow_the_spec_order(name: str) -> None:
    dyn = VehicleDynamics(name)
    spec = dyn.spec
    states = torch.zeros(3, 7, NX)
    states[..., 2] = math.pi / 2  # facing +y: body x = world y, body y = world -x
    wheels = dyn.wheel_positions(states)
    assert wheels.shape == (3, 7, spec.num_wheels, 2)
    body = np.asarray(spec.wheel_positions_m)[:, :2]
    np.testing.assert_allclose(wheels[0, 0, :, 1].numpy(), body[:, 0], atol=1e-5)
    np.testing.assert_allclose(wheels[0, 0, :, 0].numpy(), -body[:, 1], atol=1e-5)
    # front axle first, left (+y body) before right
    assert body[0, 0] == max(body[:, 0]) and body[0, 1] > 0 > body[1, 1]


def test_action_rate_bound_matches_the_steering_rate() -> None:
    dyn = VehicleDynamics("compact_car")
    rate = dyn.action_rate_max
    assert float(rate[1]) == pytest.approx(70.0 / 35.0)
    assert float(rate[0]) == pytest.approx(5.0)
    with pytest.raises(ValueError, match="dt_s"):
        VehicleDynamics("suv", dt_s=0.0)
    with pytest.raises(ValueError, match="unknown vehicle"):
        VehicleDynamics("tank")


@pytest.mark.parametrize("name", VEHICLES)
def test_model_tracks_the_world_over_a_planning_horizon(name: str) -> None:
    """Open loop for 3 s (the planner's horizon) on flat ground: accelerate, then turn."""
    spec = load_vehicle(name)
    terrain = make_terrain(size_m=(60.0, 40.0))
    world = World(terrain, spec)
    try:
        st = world.reset_vehicle(Pose2D(-20.0, 0.0, 0.0))
        state = state_from_info({f.name: getattr(st, f.name) for f in dataclasses.fields(st)})
        actions = np.array([(1.0, 0.0)] * 15 + [(0.3, 0.8)] * 15)
        dyn = VehicleDynamics(spec)
        model = _run(dyn, actions, state)
        for a in actions:
            st = world.step(a)
        true = state_from_info({f.name: getattr(st, f.name) for f in dataclasses.fields(st)})
    finally:
        world.close()
    # Cornering drag and understeer are not modelled: the world is slower in the turn.
    assert float(torch.linalg.vector_norm(model[-1, :2] - true[:2])) < 1.5
    assert abs(float(model[-1, 2] - true[2])) < 0.25
    assert abs(float(model[-1, 3] - true[3])) < 0.8


@pytest.mark.parametrize("name", VEHICLES)
def test_horizon_rollout_equals_step_by_step(name: str) -> None:
    """``rollout`` integrates the pose over the whole horizon at once: the same states as
    ``T`` model calls, from any state and with actions beyond the bounds (clamped)."""
    dyn = VehicleDynamics(name)
    gen = torch.Generator().manual_seed(5)
    state = torch.tensor([3.0, -2.0, 2.5, 4.0, -0.2])
    actions = torch.rand(128, 30, 2, generator=gen) * 2.4 - 1.2
    s, steps = state.expand(128, NX), []
    for i in range(30):
        s = dyn(s, actions[:, i])
        steps.append(s)
    torch.testing.assert_close(
        dyn.rollout(state, actions), torch.stack(steps, 1), atol=1e-4, rtol=0
    )
    assert float(torch.stack(steps, 1)[..., 2].std()) > 0.1  # the rollouts turn
