"""The linear ride model (scate_gym.ride) and the driven pose it gives the ground truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from scate_gym.ground_truth import Reason, pose_reasons, vehicle_limits
from scate_gym.ground_truth_check import Feature, trial_terrain
from scate_gym.ride import ride_deviation, ride_kernel
from scate_gym.vehicle import load_vehicle


@pytest.fixture(scope="module")
def car():
    return load_vehicle("compact_car")


def _wheels(spec) -> np.ndarray:
    return np.asarray(spec.wheel_positions_m)[:, :2]


def test_level_ground_leaves_the_body_on_its_static_plane(car):
    kernel = ride_kernel(car, _wheels(car), speed_mps=2.5, spacing_m=0.1)
    z = np.full((4, 300), 0.4)  # a raised but level pass: no input changes
    np.testing.assert_allclose(ride_deviation(kernel, z), 0.0, atol=1e-9)


def test_deviation_is_the_causal_convolution_of_the_kernel(car):
    kernel = ride_kernel(car, _wheels(car), speed_mps=3.0, spacing_m=0.2)
    rng = np.random.default_rng(0)
    z = np.zeros((4, 150))
    z[:, 40:] = rng.normal(0.0, 0.05, (4, 110))
    got = ride_deviation(kernel, z)
    want = np.stack(
        [sum(np.convolve(z[w], kernel[:, j, w])[:150] for w in range(4)) for j in range(3)]
    )
    np.testing.assert_allclose(got, want, atol=1e-12)
    # nothing happens before the first input (causal)
    np.testing.assert_allclose(got[:, :40], 0.0, atol=1e-12)


def test_a_step_up_lags_then_overshoots_and_more_so_faster(car):
    z = np.zeros((4, 400))
    z[:, 100:] = 0.1  # every wheel onto a 0.1 m step
    dips = []
    for speed in (1.0, 2.5, 5.0):
        kernel = ride_kernel(car, _wheels(car), speed_mps=speed, spacing_m=0.05)
        heave = ride_deviation(kernel, z)[0]
        assert heave[100:].min() < 0.0 < heave[100:].max()  # below the plane, then above
        assert abs(heave[-1]) < 2e-3  # settled on the static plane
        dips.append(-heave.min())
    assert dips[0] < dips[1] < dips[2]


def test_one_wheel_input_rolls_the_body_toward_that_side(car):
    kernel = ride_kernel(car, _wheels(car), speed_mps=2.5, spacing_m=0.1)
    z = np.zeros((4, 200))
    z[0, 50:] = 0.1  # front left wheel (v > 0) up a step
    roll = ride_deviation(kernel, z)[2]
    # the body lags its static roll (toward +v up): the deviation is first negative
    first = roll[50:][np.abs(roll[50:]) > 1e-6][0]
    assert first < 0.0


def test_kernel_rejects_bad_arguments(car):
    with pytest.raises(ValueError, match="speed_mps"):
        ride_kernel(car, _wheels(car), speed_mps=0.0, spacing_m=0.1)
    with pytest.raises(ValueError, match="spacing_m"):
        ride_kernel(car, _wheels(car), speed_mps=2.0, spacing_m=float("nan"))
    with pytest.raises(ValueError, match="wheel_uv_m"):
        ride_kernel(car, np.zeros((2, 2)), speed_mps=2.0, spacing_m=0.1)
    kernel = ride_kernel(car, _wheels(car), speed_mps=2.0, spacing_m=0.1)
    with pytest.raises(ValueError, match="wheels"):
        ride_deviation(kernel, np.zeros((6, 10)))


def test_a_ridge_clear_at_rest_strikes_when_driven(car):
    """The compact car on a 0.1 m ridge: every pose clears it at rest, but driven across at
    the crossing speed the body heaves down onto it (as it does in the simulator:
    benchmarks/results/ground_truth, grid tune)."""
    terrain = trial_terrain(Feature("ridge", 0.1, 0.8, "cosine"), car)
    x = np.arange(terrain.start.x_m, terrain.goal.x_m, 0.1)
    poses = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    at_rest = pose_reasons(terrain, car, poses)
    driven = pose_reasons(terrain, car, poses, path=True)
    assert (at_rest == 0).all()
    assert (driven == Reason.CHASSIS).any()
    slow = pose_reasons(terrain, car, poses, replace(vehicle_limits(car), speed_mps=0.5), path=True)
    assert (slow == 0).all()  # crept over, the body stays on its static plane


def test_a_path_must_be_evenly_spaced(car):
    terrain = trial_terrain(Feature("bump", 0.1, 1.0, "cosine"), car)
    poses = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.5, 0.0, 0.0]])
    with pytest.raises(ValueError, match="evenly spaced"):
        pose_reasons(terrain, car, poses, path=True)
    with pytest.raises(ValueError, match="2 or more"):
        pose_reasons(terrain, car, poses[:1], path=True)
