"""Physics of the world: static loads, bumps, strikes."""

from __future__ import annotations

import numpy as np
import pytest

from scate_gym.terrain import Pose2D
from scate_gym.vehicle import GRAVITY_MPS2, load_vehicle
from scate_gym.world import World
from tests.conftest import grid, make_terrain


def _hold_speed(world: World, target_mps: float, steps: int):
    state = world.state
    for _ in range(steps):
        throttle = np.clip(0.5 * (target_mps - state.speed_mps), -1.0, 1.0)
        state = world.step(np.array([throttle, 0.0]))
        yield state


@pytest.mark.parametrize("name", ["compact_car", "suv", "offroad_6x6"])
def test_wheel_forces_carry_the_weight_at_rest(name: str) -> None:
    spec = load_vehicle(name)
    world = World(make_terrain(size_m=(20.0, 10.0)), spec)
    try:
        world.reset_vehicle(Pose2D(0.0, 0.0, 0.3))
        totals = [world.step(np.zeros(2)).wheel_force_mean_n.sum() for _ in range(20)]
        state = world.state
    finally:
        world.close()
    weight = spec.mass_kg * GRAVITY_MPS2
    assert np.mean(totals) == pytest.approx(weight, rel=0.03)
    assert state.wheel_in_contact.all()
    assert not state.chassis_strike
    # Contact points lie on the ground, under the wheels.
    assert np.abs(state.wheel_contact_point_m[:, 2]).max() < 0.02
    assert abs(state.speed_mps) < 0.05


def _ridge(height_m: float, half_length_m: float) -> np.ndarray:
    x, _ = grid((40.0, 10.0))
    bump = height_m * 0.5 * (1.0 + np.cos(np.pi * x / half_length_m))
    return np.where(np.abs(x) < half_length_m, bump, 0.0)


def _cross_ridge(name: str) -> tuple[float, bool, float]:
    """Peak wheel force / static load and chassis strike while crossing the test ridge at 4 m/s."""
    spec = load_vehicle(name)
    world = World(make_terrain(_ridge(0.2, 0.6)), spec)
    try:
        world.reset_vehicle(Pose2D(-12.0, 0.0, 0.0))
        peak, strike = 0.0, False
        for state in _hold_speed(world, 4.0, 200):
            if abs(state.position_m[0]) < 6.0:
                peak = max(peak, float(state.wheel_force_peak_n.max()))
                strike |= state.chassis_strike
            if state.position_m[0] > 8.0:
                break
        x = float(state.position_m[0])
    finally:
        world.close()
    return peak / spec.static_wheel_load_n, strike, x


def test_compact_car_feels_the_bump_more_than_the_6x6() -> None:
    car_peak, car_strike, car_x = _cross_ridge("compact_car")
    truck_peak, truck_strike, truck_x = _cross_ridge("offroad_6x6")
    assert car_x > 8.0 and truck_x > 8.0, "both vehicles cross the ridge"
    assert car_peak > truck_peak
    assert car_peak > 1.5, "a 0.2 m ridge at 4 m/s is a real impact for the compact car"
    assert car_strike, "the compact car (0.15 m clearance) bottoms out on a 0.2 m ridge"
    assert not truck_strike, "the 6x6 (0.40 m clearance) crosses it cleanly"


def test_flat_ground_gives_no_impact() -> None:
    spec = load_vehicle("suv")
    world = World(make_terrain(size_m=(40.0, 10.0)), spec)
    try:
        world.reset_vehicle(Pose2D(-15.0, 0.0, 0.0))
        peaks = [s.wheel_force_peak_n.max() for s in _hold_speed(world, 4.0, 60)][30:]
    finally:
        world.close()
    assert max(peaks) / spec.static_wheel_load_n < 1.4


def test_same_commands_same_trajectory() -> None:
    spec = load_vehicle("compact_car")
    runs = []
    for _ in range(2):
        world = World(make_terrain(_ridge(0.1, 0.5)), spec)
        world.reset_vehicle(Pose2D(-5.0, 0.0, 0.0))
        states = [world.step(np.array([0.8, 0.3 * np.sin(0.1 * i)])) for i in range(40)]
        runs.append(np.array([np.r_[s.position_m, s.wheel_force_peak_n] for s in states]))
        world.close()
    np.testing.assert_array_equal(runs[0], runs[1])


def test_steering_turns_left() -> None:
    world = World(make_terrain(size_m=(40.0, 40.0)), load_vehicle("suv"))
    try:
        world.reset_vehicle(Pose2D(0.0, 0.0, 0.0))
        for _ in range(30):
            state = world.step(np.array([0.5, 1.0]))
    finally:
        world.close()
    assert state.rpy_rad[2] > 0.5
    assert state.position_m[1] > 1.0


def test_close_is_idempotent() -> None:
    world = World(make_terrain(size_m=(10.0, 10.0)), load_vehicle("suv"))
    world.close()
    world.close()
    assert not world.client.isConnected()
