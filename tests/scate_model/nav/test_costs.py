"""Cost profiles (``paper``: the paper's terms only; ``default``: with this project's additions),
the ablations removing exactly one paper term, and the balance rule of Stabilizing (one static
load of force on one wheel for one step costs ``stabilizing_weight``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scate_gym.methods import COST_PROFILES, METHODS
from scate_gym.vehicle import load_vehicle
from scate_model.nav.costmap import CostMap, MapLookup
from scate_model.nav.costs import (
    PROFILES,
    ForceStability,
    NavCostConfig,
    NavigationCost,
    get_profile,
    profile_config,
    static_load_accel_radps2,
    vehicle_inertia_kgm2,
)
from scate_model.nav.dynamics import VehicleDynamics
from tests.scate_model.nav.test_costmap import HeightPredictor, ground_points


def test_profile_names_match_the_torch_free_registry() -> None:
    assert set(PROFILES) == set(COST_PROFILES) == {"paper", "default"}
    for name, spec in METHODS.items():
        if spec.smppi:
            assert spec.profile in PROFILES, name
    paper = {n for n, s in METHODS.items() if s.profile == "paper"}
    assert {"scate", "no_classification", "no_regression", "wheel_impact"} <= paper
    default = {n for n, s in METHODS.items() if s.profile == "default"}
    assert default == {"scate_nav", "oracle", "geometric"}


def test_paper_profile_has_the_paper_terms_and_default_the_additions() -> None:
    assert get_profile("paper").terms == ("classification", "stabilizing", "goal", "speed")
    assert get_profile("default").terms == (
        "classification",
        "stabilizing",
        "goal",
        "speed",
        "unknown",
        "body",
        "clearance",
        "cost_to_go",
    )
    paper = profile_config("paper")
    assert paper.unknown_penalty == 0 and not paper.check_body and not paper.check_clearance
    assert paper.goal_mode == "euclidean"
    assert profile_config("default") == NavCostConfig()
    # explicit fields win over the profile; an instance is used as is
    assert profile_config("paper", {"check_body": True}).check_body
    mine = NavCostConfig(goal_weight=2.0)
    assert profile_config("paper", mine) is mine


def test_bad_profile_names_are_refused_with_the_valid_ones() -> None:
    with pytest.raises(ValueError, match=r"unknown cost profile 'papr'.*\['default', 'paper'\]"):
        get_profile("papr")
    dyn = VehicleDynamics("compact_car")
    cm = CostMap({"size_m": 10.0, "cell_size_m": 0.5})
    with pytest.raises(ValueError, match="unknown cost profile"):
        NavigationCost(dyn, cm, None, profile="fast")
    with pytest.raises(ValueError, match="goal_weight"):
        profile_config("paper", {"goal_weight": -1.0})


def _scene() -> tuple[VehicleDynamics, CostMap, HeightPredictor, torch.Tensor]:
    """A map seen for x < 2 with a 1 m high block (score 0) at x in [-1, 0], |y| < 3; rollouts:
    0 stands at x = -4, 1 drives through the block into the unseen part."""
    dyn = VehicleDynamics("compact_car")
    cm = CostMap({"size_m": 20.0, "cell_size_m": 0.25, "inflate_m": 0.0}, feature_dim=3)
    pred = HeightPredictor()
    pts = ground_points((-8, 2), (-8, 8))
    block = (pts[:, 0] >= -1.0) & (pts[:, 0] <= 0.0) & (np.abs(pts[:, 1]) < 3.0)
    pts[block, 2] = 1.0
    cm.integrate(pred, pts)
    states = torch.zeros(2, 20, 5)
    states[0, :, 0] = -4.0
    states[1, :, 0] = torch.linspace(-4.0, 6.0, 20)
    states[1, :, 3] = 5.0
    return dyn, cm, pred, states


def test_the_paper_profile_charges_blocked_cells_but_not_unseen_ones() -> None:
    dyn, cm, pred, states = _scene()
    for profile in ("paper", "default"):
        cost = NavigationCost(dyn, cm, ForceStability(pred, dyn.spec), profile=profile)
        wheels, body, chassis = cost.lookups(states)
        parts = cost.uncertainty_parts(wheels, body, chassis)
        assert float(parts["wheels_blocked"][1].sum()) > 0  # both: the classification term
        assert float(parts["wheels_blocked"][0].sum()) == 0
        if profile == "paper":
            assert body is None and chassis is None
            assert float(parts["wheels_unseen"].sum()) == 0
        else:
            assert "body_blocked" in parts and "clearance" in parts
            assert float(parts["wheels_unseen"][1].sum()) > 0


def test_each_ablation_removes_exactly_one_paper_term() -> None:
    dyn, cm, pred, states = _scene()
    actions = torch.zeros(2, 20, 2)
    terms = {}
    for policy in ("scate", "no_classification", "no_regression", "wheel_impact"):
        stab = "wheel_impact" if policy == "wheel_impact" else "roll_pitch"
        cost = NavigationCost(
            dyn, cm, ForceStability(pred, dyn.spec, stab), policy, profile="paper"
        )
        cost.set_goal((10.0, 0.0))
        cost(states, actions)
        terms[policy] = {k: v.clone() for k, v in cost.terms.items()}
    full = terms["scate"]
    assert float(full["uncertainty"][1]) > 0 and float(full["stabilizing"][1]) > 0
    assert float(terms["no_classification"]["uncertainty"].abs().sum()) == 0
    assert float(terms["no_regression"]["stabilizing"].abs().sum()) == 0
    wi = terms["wheel_impact"]
    assert float(wi["stabilizing"][1]) > 0
    assert float(wi["stabilizing"][1]) != pytest.approx(float(full["stabilizing"][1]))
    for policy, t in terms.items():  # every other term as in scate
        kept = {"goal", "speed", "invalid"}
        kept |= {"stabilizing"} if policy == "no_classification" else set()
        kept |= {"uncertainty"} if policy in ("no_regression", "wheel_impact") else set()
        for name in kept:
            torch.testing.assert_close(t[name], full[name], msg=f"{policy}: {name}")


def _one_wheel(spec, wheel: int, force: float) -> tuple[MapLookup, torch.Tensor]:
    """A (1, 1, W) lookup, all known."""
    w = spec.num_wheels
    look = MapLookup(
        index=torch.zeros(1, 1, w, dtype=torch.int64),
        inside=torch.ones(1, 1, w, dtype=torch.bool),
        known=torch.ones(1, 1, w, dtype=torch.bool),
        score=torch.ones(1, 1, w),
        height_m=torch.zeros(1, 1, w),
    )
    mean = torch.full((1, 1, w), spec.static_wheel_load_n)
    mean[..., wheel] = force
    return look, mean


class _FixedForces:
    """A predictor stub for :class:`ForceStability` whose forces are set per test."""

    feature_dim = 0

    def __init__(self, spec, mean: torch.Tensor, std: float = 0.0) -> None:
        self.vehicle, self.num_wheels = spec.name, spec.num_wheels
        self.mean, self.std = mean, std

    def wheel_force(self, features, speed, heading, wheel):
        mean = self.mean.permute(2, 0, 1).reshape(-1)
        return mean, torch.full_like(mean, self.std)


class _Map:
    def features_at(self, idx: torch.Tensor) -> torch.Tensor:
        return torch.zeros(len(idx), 0)


@pytest.mark.parametrize("vehicle", ["compact_car", "suv", "offroad_6x6"])
def test_one_static_load_on_one_wheel_costs_one_in_both_measures(vehicle: str) -> None:
    spec = load_vehicle(vehicle)
    ixx, iyy = vehicle_inertia_kgm2(spec)
    wheels = np.asarray(spec.wheel_positions_m)
    arms = (wheels[:, 1] / ixx) ** 2 + ((wheels[:, 0] - spec.com_x_m) / iyy) ** 2
    ref = static_load_accel_radps2(spec)
    assert ref == pytest.approx(spec.static_wheel_load_n * np.sqrt(arms.mean()))
    costs = []
    for w in range(spec.num_wheels):
        look, mean = _one_wheel(spec, w, 2.0 * spec.static_wheel_load_n)
        states = torch.zeros(1, 1, 5)
        rp = ForceStability(_FixedForces(spec, mean), spec, "roll_pitch")
        wi = ForceStability(_FixedForces(spec, mean), spec, "wheel_impact")
        costs.append(float(rp(look, states, _Map())[0]))
        assert float(wi(look, states, _Map())[0]) == pytest.approx(1.0, rel=1e-4)
        assert costs[-1] == pytest.approx(arms[w] / arms.mean(), rel=1e-4)
    assert np.mean(costs) == pytest.approx(1.0, rel=1e-4)  # one static load: 1 on average
    # the spread counts as well: E[a^2] = mean^2 + var
    look, mean = _one_wheel(spec, 0, spec.static_wheel_load_n)
    noisy = ForceStability(_FixedForces(spec, mean, 0.5 * spec.static_wheel_load_n), spec)
    expected = 0.25 * arms.sum() / arms.mean()
    assert float(noisy(look, torch.zeros(1, 1, 5), _Map())[0]) == pytest.approx(expected, 1e-4)
