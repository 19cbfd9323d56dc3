"""Smooth MPPI: bounds, smoothness, determinism, NaN costs, and going round a wall."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scate_model.nav.costmap import CostMap
from scate_model.nav.costs import NavigationCost, TerrainStability
from scate_model.nav.dynamics import VehicleDynamics
from scate_model.nav.smppi import SMPPI, SMPPIConfig
from tests.scate_model.nav.test_costmap import ground_points

SMALL = {"num_samples": 256, "horizon": 25}


def _controller(cost, seed: int = 0, dyn: VehicleDynamics | None = None, **cfg) -> SMPPI:
    dyn = dyn or VehicleDynamics("compact_car")
    return SMPPI(
        dyn,
        cost,
        dyn.nx,
        dyn.action_min,
        dyn.action_max,
        dyn.action_rate_max,
        SMPPIConfig(**{**SMALL, **cfg}),
        generator=torch.Generator().manual_seed(seed),
    )


def _steer_cost(target: float):
    def cost(states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return 50.0 * (actions[..., 1] - target).square().sum(-1)

    return cost


def test_sampled_actions_respect_bounds_and_derivative_bounds() -> None:
    ctl = _controller(_steer_cost(5.0), noise_sigma=(20.0, 20.0))  # unreachable target
    state = torch.tensor([0.0, 0.0, 0.0, 2.0, 0.0])
    dt = ctl.config.dt_s
    for _ in range(15):
        prev = ctl.u_prev.clone()
        action = ctl.command(state)
        acts = ctl.actions
        assert acts is not None
        assert float(acts.min()) >= -1.0 and float(acts.max()) <= 1.0
        first = prev.expand(acts.shape[0], 1, 2)
        steps = torch.diff(acts, dim=1, prepend=first).abs()
        assert bool((steps <= ctl.rate_max * dt + 1e-5).all())
        assert bool((action - prev).abs().le(ctl.rate_max * dt + 1e-5).all())
        assert bool(action.abs().le(1.0).all())
    assert float(ctl.u_prev[1]) == pytest.approx(1.0)  # saturates at the bound, no further


def test_optimises_toward_the_cheapest_action_at_the_rate_limit() -> None:
    ctl = _controller(_steer_cost(0.5))
    state = torch.zeros(5)
    actions = [float(ctl.command(state)[1]) for _ in range(30)]
    assert np.mean(actions[-10:]) == pytest.approx(0.5, abs=0.05)
    assert actions[2] < 0.45  # it ramps: the first steps are rate limited
    rate = float(ctl.rate_max[1]) * ctl.config.dt_s
    assert max(np.abs(np.diff([0.0, *actions]))) <= rate + 1e-6


def test_same_seed_same_actions_bitwise_and_another_seed_differs() -> None:
    def run(seed: int) -> list[torch.Tensor]:
        ctl = _controller(_steer_cost(0.3), seed=seed)
        return [ctl.command(torch.tensor([0.0, 0.0, 0.1, 1.0, 0.0])) for _ in range(4)]

    a, b, c = run(7), run(7), run(8)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(torch.equal(x, y) for x, y in zip(a, c, strict=True))


def test_reset_restores_the_generator_run() -> None:
    gen = torch.Generator().manual_seed(3)
    dyn = VehicleDynamics("suv")
    ctl = SMPPI(
        dyn, _steer_cost(0.2), 5, [-1, -1], [1, 1], [5, 2], SMPPIConfig(**SMALL), generator=gen
    )
    first = ctl.command(torch.zeros(5))
    gen.manual_seed(3)
    ctl.reset()
    assert torch.equal(ctl.command(torch.zeros(5)), first)


def test_nan_costs_never_give_a_nan_action() -> None:
    def all_nan(states, actions):
        return torch.full((states.shape[0],), float("nan"))

    def half_nan(states, actions):
        cost = _steer_cost(-0.4)(states, actions)
        cost[::2] = float("nan")
        return cost

    ctl = _controller(all_nan)
    for _ in range(3):
        assert torch.isfinite(ctl.command(torch.zeros(5))).all()
    ctl = _controller(half_nan)
    for _ in range(10):
        action = ctl.command(torch.zeros(5))
        assert torch.isfinite(action).all()
    assert float(action[1]) < -0.2  # the finite half still steers the plan
    with pytest.raises(ValueError, match="state must be finite"):
        ctl.command(torch.tensor([0.0, float("nan"), 0, 0, 0]))


def test_bad_arguments_raise_clear_errors() -> None:
    dyn = VehicleDynamics("suv")
    gen = torch.Generator()
    with pytest.raises(ValueError, match="noise_sigma has 3 entries"):
        sigma = {"noise_sigma": [1, 1, 1]}
        SMPPI(dyn, _steer_cost(0), 5, [-1, -1], [1, 1], [1, 1], sigma, generator=gen)
    with pytest.raises(ValueError, match="unknown key"):
        SMPPI(dyn, _steer_cost(0), 5, [-1, -1], [1, 1], [1, 1], {"samples": 3}, generator=gen)
    with pytest.raises(TypeError, match=r"torch\.Generator"):
        SMPPI(dyn, _steer_cost(0), 5, [-1, -1], [1, 1], [1, 1], generator=np.random.default_rng())
    with pytest.raises(ValueError, match="temperature"):
        SMPPIConfig(temperature=0.0)


def _wall_map(wall_x: float, half_width: float) -> CostMap:
    """Flat, fully seen ground with a 1 m thick non-traversable wall across the direct route."""
    cm = CostMap({"size_m": 48.0, "cell_size_m": 0.25}, feature_dim=0)
    pts = ground_points((-22, 24), (-22, 22), step=0.125)
    wall = (np.abs(pts[:, 0] - wall_x) < 0.5) & (np.abs(pts[:, 1]) < half_width)
    cm.insert(pts, None, torch.as_tensor((~wall).astype(np.float32)))
    return cm


def test_rollouts_and_closed_loop_path_go_round_a_wall() -> None:
    wall_x, half_width = 10.0, 2.5
    dyn = VehicleDynamics("compact_car")
    cm = _wall_map(wall_x, half_width)
    cost = NavigationCost(dyn, cm, TerrainStability(dyn.spec))
    cost.set_goal((18.0, 0.0))
    ctl = _controller(cost, dyn=dyn, noise_sigma=(2.0, 2.0), num_samples=512, horizon=30)
    state = torch.tensor([0.0, 0.0, 0.0, 3.0, 0.0])
    ctl.plan(state)
    best = ctl.states[int(torch.argmin(ctl.costs))]
    # The cheapest rollout already passes the wall's end instead of crossing it.
    near = (best[:, 0] - wall_x).abs() < 1.5
    assert bool(near.any()) and float(best[near, 1].abs().min()) > half_width
    path = []
    for _ in range(70):
        action = ctl.command(state)
        state = dyn(state[None], action[None])[0]
        path.append(state.clone())
        if float(torch.linalg.vector_norm(state[:2] - torch.tensor([18.0, 0.0]))) < 1.5:
            break
    p = torch.stack(path)
    wheels = dyn.wheel_positions(p)
    inside_wall = ((wheels[..., 0] - wall_x).abs() < 0.5) & (wheels[..., 1].abs() < half_width)
    assert not bool(inside_wall.any())
    assert float(p[-1, 0]) > wall_x + 4.0  # got past the wall toward the goal
