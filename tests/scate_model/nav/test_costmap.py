"""Cost map: insertion, memory across scrolling, queries out of bounds, bad predictor output."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scate_model.learn.protocol import TraversabilityPredictor
from scate_model.nav.costmap import CostMap


class HeightPredictor:
    """A fake :class:`TraversabilityPredictor`: features are (z, z^2, 1); points above
    ``obstacle_z_m`` score 0, others 1; a wheel's force is its static load times ``1 + z``."""

    feature_dim = 3

    def __init__(
        self,
        vehicle: str = "compact_car",
        num_wheels: int = 4,
        obstacle_z_m: float = 0.5,
        static_n: float = 2943.0,
    ) -> None:
        self.vehicle = vehicle
        self.num_wheels = num_wheels
        self.obstacle_z_m = obstacle_z_m
        self.static_n = static_n
        self.head_calls = 0
        self.head_rows = 0

    def encode(self, points_world: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.as_tensor(np.asarray(points_world, dtype=np.float32)[:, 2])
        feats = torch.stack([z, z * z, torch.ones_like(z)], dim=1)
        return feats, (z < self.obstacle_z_m).float()

    def wheel_force(
        self,
        features: torch.Tensor,
        speed_mps: torch.Tensor,
        heading_rad: torch.Tensor,
        wheel: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        self.head_calls += 1
        self.head_rows += len(features)
        mean = self.static_n * (1.0 + features[:, 0] * (1.0 + 0.1 * speed_mps.abs()))
        return mean, torch.full_like(mean, 0.05 * self.static_n)


class NaNPredictor(HeightPredictor):
    """Every output NaN."""

    def encode(self, points_world: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        feats, score = super().encode(points_world)
        return torch.full_like(feats, float("nan")), torch.full_like(score, float("nan"))

    def wheel_force(self, features, speed_mps, heading_rad, wheel):
        mean, std = super().wheel_force(features, speed_mps, heading_rad, wheel)
        return torch.full_like(mean, float("nan")), std


def ground_points(
    x_range: tuple[float, float], y_range: tuple[float, float], step: float = 0.1, z: float = 0.0
) -> np.ndarray:
    """(N, 3) float32 points on a regular grid at height ``z`` [m]."""
    xs, ys = np.meshgrid(np.arange(*x_range, step), np.arange(*y_range, step))
    return np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, z)], 1).astype(np.float32)


def test_fakes_satisfy_the_protocol() -> None:
    assert isinstance(HeightPredictor(), TraversabilityPredictor)
    assert isinstance(NaNPredictor(), TraversabilityPredictor)


def test_insert_then_lookup_returns_height_score_and_features() -> None:
    cm = CostMap({"size_m": 20.0, "cell_size_m": 0.5, "inflate_m": 0.0}, feature_dim=3)
    pts = ground_points((-5, 5), (-5, 5), z=0.2)
    box = (np.abs(pts[:, 0] - 2.0) < 0.5) & (np.abs(pts[:, 1]) < 0.5)
    pts[box, 2] = 1.0
    updated = cm.integrate(HeightPredictor(), pts)
    assert updated > 0
    look = cm.lookup(torch.tensor([[0.0, 0.0], [2.0, 0.0], [-3.0, 2.0]]))
    assert look.known.all()
    np.testing.assert_allclose(look.height_m.numpy(), [0.2, 1.0, 0.2], atol=1e-5)
    np.testing.assert_allclose(look.score.numpy(), [1.0, 0.0, 1.0])
    feats = cm.features_at(look.index)
    np.testing.assert_allclose(feats[:, 0].numpy(), [0.2, 1.0, 0.2], atol=1e-5)


def test_outside_and_unseen_are_flagged_never_nan() -> None:
    cm = CostMap({"size_m": 10.0, "cell_size_m": 0.5}, feature_dim=3)
    cm.integrate(HeightPredictor(), ground_points((-1, 1), (-1, 1)))
    xy = torch.tensor(
        [[0.0, 0.0], [4.0, 4.0], [100.0, 0.0], [-1e9, 3.0], [float("nan"), 0.0], [0.0, np.inf]]
    )
    look = cm.lookup(xy)
    assert look.known.tolist() == [True, False, False, False, False, False]
    assert look.inside.tolist() == [True, True, False, False, False, False]
    for t in (look.score, look.height_m, cm.features_at(look.index)):
        assert torch.isfinite(t).all()
    assert float(look.score[1:].abs().max()) == 0.0


def test_map_scrolls_and_keeps_what_it_has_seen() -> None:
    cm = CostMap({"size_m": 20.0, "cell_size_m": 0.5, "recentre_m": 2.0}, feature_dim=3)
    pts = ground_points((-3, 3), (-3, 3), z=0.3)
    cm.integrate(HeightPredictor(), pts)
    before = cm.lookup(torch.tensor([[1.0, -1.0]]))
    assert not cm.recentre((1.0, 1.0))  # within recentre_m: no scroll
    assert cm.recentre((6.0, 3.0))
    np.testing.assert_allclose(cm.centre_m, [6.0, 3.0], atol=0.5)
    after = cm.lookup(torch.tensor([[1.0, -1.0]]))
    assert bool(after.known[0]) and float(after.height_m[0]) == pytest.approx(0.3)
    assert int(after.index[0]) != int(before.index[0])  # the cell moved in the window
    # A cell that left the window is forgotten, cells that entered are unseen.
    assert cm.recentre((20.0, 3.0))
    assert not bool(cm.lookup(torch.tensor([[1.0, -1.0]])).known[0])
    assert not bool(cm.lookup(torch.tensor([[25.0, 3.0]])).known[0])


def test_gaps_are_filled_and_obstacles_inflated() -> None:
    cm = CostMap(
        {"size_m": 20.0, "cell_size_m": 0.25, "fill_radius_cells": 1, "inflate_m": 0.5},
        feature_dim=3,
    )
    pts = ground_points((-4, 4), (-4, 4), step=0.5, z=0.0)  # every other cell hit
    trunk = np.array([[2.0, 0.0, 1.0], [2.0, 0.05, 1.2], [2.05, 0.0, 1.5]], np.float32)
    pts = np.concatenate([pts, trunk])  # 3 of the cell's 4 points: mean score 0.25
    cm.integrate(HeightPredictor(), pts)
    assert float(cm.seen.float().mean()) < 0.5 * float(cm.known.float().mean())
    look = cm.lookup(torch.tensor([[0.25, 0.25], [2.0, 0.0], [2.4, 0.0], [3.0, 0.0]]))
    assert look.known.all()
    np.testing.assert_allclose(look.score.numpy(), [1.0, 0.25, 0.25, 1.0])


def test_nan_predictor_output_gives_defined_non_traversable_cells() -> None:
    cm = CostMap({"size_m": 10.0, "cell_size_m": 0.5}, feature_dim=3)
    cm.integrate(NaNPredictor(), ground_points((-1, 1), (-1, 1)))
    assert cm.num_nonfinite > 0
    look = cm.lookup(torch.tensor([[0.0, 0.0]]))
    assert bool(look.known[0]) and float(look.score[0]) == 0.0
    assert torch.isfinite(cm.q_features).all()


def test_bad_predictor_shape_and_bad_config_raise_clear_errors() -> None:
    class Wrong(HeightPredictor):
        def encode(self, points_world):
            feats, score = super().encode(points_world)
            return feats[:, :2], score

    cm = CostMap({"size_m": 10.0}, feature_dim=3)
    with pytest.raises(ValueError, match=r"predictor.encode returned features"):
        cm.integrate(Wrong(), ground_points((-1, 1), (-1, 1)))
    with pytest.raises(ValueError, match=r"points_world must have shape \(N, 3\)"):
        cm.integrate(HeightPredictor(), np.zeros((5, 2), np.float32))
    with pytest.raises(ValueError, match="unknown key"):
        CostMap({"size": 10.0})
    with pytest.raises(ValueError, match="cell_size_m"):
        CostMap({"cell_size_m": -1.0})


def test_debug_dict_has_the_recorder_layout() -> None:
    cm = CostMap({"size_m": 10.0, "cell_size_m": 0.5}, feature_dim=3)
    cm.integrate(HeightPredictor(), ground_points((-1, 1), (-1, 1)))
    d = cm.debug()
    assert d["values"].shape == (cm.n, cm.n)
    assert np.isnan(d["values"]).any() and np.isfinite(d["values"]).any()
    x, y = cm.cell_centres()
    np.testing.assert_allclose([x[0, 0], y[0, 0]], d["origin_m"])
    assert y[1, 0] > y[0, 0] and x[0, 1] > x[0, 0]  # rows along +y, columns along +x


def test_navigation_cost_prices_out_of_map_high_and_finite() -> None:
    from scate_model.nav.costs import ForceStability, NavigationCost
    from scate_model.nav.dynamics import VehicleDynamics

    dyn = VehicleDynamics("compact_car")
    cm = CostMap({"size_m": 20.0, "cell_size_m": 0.25}, feature_dim=3)
    pred = HeightPredictor()
    cm.integrate(pred, ground_points((-8, 8), (-8, 8)))
    cost = NavigationCost(dyn, cm, ForceStability(pred, dyn.spec))
    states = torch.zeros(3, 5, 5)
    states[1, :, 0] = 50.0  # far outside the map
    states[2, :, 0] = float("nan")  # a diverged rollout
    total = cost(states, torch.zeros(3, 5, 2))
    assert torch.isfinite(total).all()  # no goal yet: the NaN rollout is just out of the map
    assert float(total[2]) == float(total[1]) > float(total[0])
    cost.set_goal((5.0, 0.0))
    total = cost(states, torch.zeros(3, 5, 2))
    assert torch.isfinite(total[:2]).all() and float(total[2]) == float("inf")  # weight 0
    per_step = cost.config.unknown_penalty * dyn.spec.num_wheels * 0.5
    assert float(cost.terms["uncertainty"][1]) == pytest.approx(5 * per_step)
    assert float(cost.terms["uncertainty"][0]) == 0.0
    assert pred.head_calls == 2 and pred.head_rows == 2 * 3 * 5 * 4  # one batch per call


def test_mean_fusion_averages_scans_and_latest_replaces() -> None:
    """A cell scored 0 by one scan and 1 by the next reads 0.5 with ``mean`` fusion (equal
    point counts) and 1 with ``latest``; the past's weight is capped."""
    flat = ground_points((-1, 1), (-1, 1), step=0.25, z=0.0)  # 1 point per 0.25 m cell
    raised = flat.copy()
    raised[:, 2] = 1.0  # the fake scores z >= 0.5 as 0
    xy = torch.tensor([[0.0, 0.0]])
    for fusion, expected in (("latest", 1.0), ("mean", 0.5)):
        cm = CostMap({"size_m": 10.0, "inflate_m": 0.0, "score_fusion": fusion}, feature_dim=3)
        cm.integrate(HeightPredictor(), raised)
        cm.integrate(HeightPredictor(), flat)
        assert float(cm.lookup(xy).score[0]) == pytest.approx(expected)
        assert float(cm.lookup(xy).height_m[0]) == pytest.approx(0.0)  # heights: newest scan
    cm = CostMap(
        {"size_m": 10.0, "inflate_m": 0.0, "score_fusion": "mean", "fusion_max_points": 1},
        feature_dim=3,
    )
    for _ in range(5):
        cm.integrate(HeightPredictor(), raised)
    cm.integrate(HeightPredictor(), flat)  # past capped at 1 point: (0 * 1 + 1 * 1) / 2
    assert float(cm.lookup(xy).score[0]) == pytest.approx(0.5)
    # the fused score scrolls with the window
    cm.recentre((20.0, 0.0))
    cm.recentre((0.0, 0.0))
    assert not bool(cm.lookup(xy).known[0])


def test_opening_drops_lone_false_alarms_and_keeps_obstacles() -> None:
    pts = ground_points((-4, 4), (-4, 4), step=0.25, z=0.0)
    lone = (np.abs(pts[:, 0] - 1.0) < 0.1) & (np.abs(pts[:, 1] + 1.0) < 0.1)  # one cell
    block = (np.abs(pts[:, 0] - 2.1) < 0.2) & (np.abs(pts[:, 1] - 2.1) < 0.2)  # 2 x 2 cells
    pts[lone | block, 2] = 1.0
    probe = torch.tensor([[1.0, -1.0], [2.0, 2.0], [2.25, 2.25]])
    for k, expected in ((1, [0.0, 0.0, 0.0]), (2, [0.5, 0.0, 0.0])):  # lone: at the threshold
        cm = CostMap({"size_m": 10.0, "inflate_m": 0.0, "min_obstacle_cells": k}, feature_dim=3)
        cm.integrate(HeightPredictor(), pts)
        np.testing.assert_allclose(cm.lookup(probe).score.numpy(), expected)
    with pytest.raises(ValueError, match="min_obstacle_cells"):
        CostMap({"min_obstacle_cells": 0})
    with pytest.raises(ValueError, match="score_fusion"):
        CostMap({"score_fusion": "max"})


def test_distinct_cells_index_back_to_every_entry() -> None:
    cm = CostMap({"size_m": 4.0, "cell_size_m": 0.5})
    index = torch.tensor([[5, 3, 5], [63, 0, 3]])
    cells, rows = cm.distinct_cells(index)
    assert cells.tolist() == [0, 3, 5, 63]
    assert torch.equal(cells[rows], index.reshape(-1))


class CellHeightPredictor(HeightPredictor):
    """``HeightPredictor`` with the factored head the learned predictor has."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.cell_rows: list[int] = []

    def wheel_force_cells(self, cell_features, rows, speed_mps, heading_rad, wheel):
        self.cell_rows.append(len(cell_features))
        return super().wheel_force(cell_features[rows], speed_mps, heading_rad, wheel)


def test_force_stability_prices_the_same_through_the_factored_head() -> None:
    """A predictor with ``wheel_force_cells`` gets each touched cell once, and the cost is
    the same as through ``wheel_force`` on every wheel contact."""
    from scate_model.nav.costs import ForceStability, NavigationCost
    from scate_model.nav.dynamics import VehicleDynamics

    dyn = VehicleDynamics("offroad_6x6")
    cm = CostMap({"size_m": 20.0, "cell_size_m": 0.25}, feature_dim=3)
    pts = ground_points((-8, 8), (-8, 8))
    pts[:, 2] = 0.2 * np.sin(pts[:, 0]) * np.cos(0.7 * pts[:, 1])
    cm.integrate(HeightPredictor(), pts)
    gen = torch.Generator().manual_seed(2)
    states = torch.zeros(16, 10, 5)
    states[..., 0] = torch.linspace(-3, 3, 10) + torch.randn(16, 1, generator=gen)
    states[..., 1] = torch.randn(16, 1, generator=gen)
    states[..., 2] = torch.randn(16, 1, generator=gen)
    states[..., 3] = 2.0
    totals = []
    six = {"vehicle": "offroad_6x6", "num_wheels": 6}
    for pred in (HeightPredictor(**six), CellHeightPredictor(**six)):
        cost = NavigationCost(dyn, cm, ForceStability(pred, dyn.spec))
        totals.append(cost(states, torch.zeros(16, 10, 2)))
        assert float(cost.terms["stabilizing"].std()) > 0
    assert len(pred.cell_rows) == 1  # the factored path was taken, once
    assert pred.cell_rows[0] < 16 * 10 * 6  # fewer cells than wheel contacts
    torch.testing.assert_close(totals[0], totals[1])


def test_unknown_horizon_charges_unseen_cells_only_on_early_steps() -> None:
    """With ``unknown_horizon_s``, a rollout that meets unseen cells late costs nothing for
    them, one that meets them within the horizon costs ``unknown_penalty`` per wheel and step;
    a bad horizon is refused."""
    from scate_model.nav.costs import NavCostConfig, NavigationCost
    from scate_model.nav.dynamics import VehicleDynamics

    dyn = VehicleDynamics("compact_car")
    cm = CostMap({"size_m": 20.0, "cell_size_m": 0.25}, feature_dim=3)
    cm.integrate(HeightPredictor(), ground_points((-8, 2), (-8, 8)))  # unseen beyond x = 2
    states = torch.zeros(2, 10, 5)
    states[0, :, 0] = torch.linspace(-4.0, -2.0, 10)  # always on seen ground
    states[1, :, 0] = torch.linspace(-4.0, 6.0, 10)  # reaches the unseen part late
    per_step = []
    for horizon in (None, 0.5):
        cost = NavigationCost(dyn, cm, None, config={"unknown_horizon_s": horizon})  # None: all
        wheels = cm.lookup(dyn.wheel_positions(states))
        per_step.append(cost.uncertainty(wheels, None))
    assert float(per_step[0][0].sum()) == 0.0 and float(per_step[1][0].sum()) == 0.0
    late = per_step[0][1] > 0
    assert late.any() and not late[:5].any()  # unseen only after step 5 (0.5 s)
    assert float(per_step[1][1].sum()) == 0.0  # ... so the 0.5 s horizon charges nothing
    with pytest.raises(ValueError, match="unknown_horizon_s"):
        NavCostConfig(unknown_horizon_s=0.0)


@pytest.mark.parametrize(("vehicle", "strikes"), [("compact_car", True), ("offroad_6x6", False)])
def test_clearance_check_charges_a_bump_under_a_low_chassis(vehicle: str, strikes: bool) -> None:
    """A 0.3 m block under the chassis centre, between the axles: above the compact car's
    stranding height (0.15 m clearance + 0.06 m extension travel), below the 6x6's (0.40 +
    0.15 m). Flat ground is never charged."""
    from scate_gym.vehicle import load_vehicle
    from scate_model.nav.costs import NavigationCost
    from scate_model.nav.dynamics import VehicleDynamics

    dyn = VehicleDynamics(vehicle)
    cm = CostMap({"size_m": 24.0, "cell_size_m": 0.25}, feature_dim=3)
    pts = ground_points((-10, 10), (-10, 10))
    block = (np.abs(pts[:, 0]) < 0.4) & (np.abs(pts[:, 1]) < 0.4)
    pts[block, 2] = 0.3
    cm.integrate(HeightPredictor(obstacle_z_m=1.0), pts)  # the block scores traversable
    states = torch.zeros(2, 1, 5)
    states[0, 0, 0] = 0.0  # chassis centre over the block
    states[1, 0, 0] = -7.0  # flat ground
    on = NavigationCost(dyn, cm, None, config={"check_clearance": True})
    off = NavigationCost(dyn, cm, None, config={"check_clearance": False})
    cost_on, cost_off = on(states, torch.zeros(2, 1, 2)), off(states, torch.zeros(2, 1, 2))
    assert float(cost_on[1]) == float(cost_off[1])  # flat: nothing charged
    assert float(cost_off[0]) == float(cost_off[1])  # the block is traversable to the classifier
    penalty = on.config.hard_penalty * on.policy.alpha1
    assert (float(cost_on[0] - cost_off[0]) >= penalty) is strikes
    # the split names the clearance strikes, and its parts add up to the term
    lookups = on.lookups(states)
    parts = on.uncertainty_parts(*lookups)
    assert set(parts) == {"wheels_blocked", "wheels_unseen", "body_blocked", "clearance"}
    assert (float(parts["clearance"][0, 0]) >= on.config.hard_penalty) is strikes
    assert float(parts["clearance"][1, 0]) == 0.0
    assert float(parts["wheels_blocked"].sum() + parts["body_blocked"].sum()) == 0.0
    torch.testing.assert_close(sum(parts.values()).float(), on.uncertainty(*lookups).float())
    spec = load_vehicle(vehicle)
    strand = spec.ground_clearance_m + spec.suspension_travel_m[1]
    assert strand == pytest.approx(0.21 if strikes else 0.55)
