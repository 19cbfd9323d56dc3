"""Navigation agents on the env: construction errors, safe actions, determinism, closed loop."""

from __future__ import annotations

import sys
import types
from collections.abc import Iterator

import gymnasium as gym
import numpy as np
import pytest
import torch

import scate_gym  # noqa: F401 - registers the environments
from scate_gym.cli.drive import load_agent
from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Obstacle, Pose2D
from scate_model.nav.agents import GeometricAgent, OracleAgent, SMPPIAgent
from scate_model.nav.costs import POLICIES
from scate_model.nav.plots import drive_png
from tests.conftest import make_terrain
from tests.scate_model.nav.test_costmap import HeightPredictor, NaNPredictor

FAST = {"smppi": {"num_samples": 128, "horizon": 20}}
LIDAR = {"channels": 16, "horizontal_resolution": 180, "max_range_m": 25.0}
"""Denser than the ``tiny`` preset (a 0.5 m map needs some points ahead), still fast."""
MAP = {"size_m": 40.0, "cell_size_m": 0.5, "fill_radius_cells": 1}


@pytest.fixture(scope="module")
def env() -> Iterator[gym.Env]:
    terrain = make_terrain(size_m=(40.0, 16.0))
    e = gym.make("ScaTE-OffRoad-v0", vehicle="compact_car", scene=terrain, lidar=LIDAR)
    yield e
    e.close()


def _drive(env: gym.Env, agent, steps: int, seed: int = 0) -> tuple[list[np.ndarray], dict]:
    obs, info = env.reset(seed=seed)
    agent.reset()
    actions = []
    for _ in range(steps):
        action = agent.act(obs, info)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return actions, info


def test_smppi_agent_acts_within_bounds_and_exposes_debug(env: gym.Env) -> None:
    agent = SMPPIAgent("compact_car", predictor=HeightPredictor(), costmap=MAP, **FAST)
    actions, _ = _drive(env, agent, 6)
    for a in actions:
        assert a.dtype == np.float32 and a.shape == (2,)
        assert np.isfinite(a).all() and np.abs(a).max() <= 1.0
    dbg = agent.debug()
    assert dbg is not None
    assert {"costmap", "rollouts", "rollout_costs", "plan", "costs", "point_scores"} <= set(dbg)
    assert dbg["rollouts"].shape == (128, 20, 2)
    assert set(dbg["costs"]) >= {"uncertainty", "stabilizing", "goal"}
    assert agent.predictor.head_calls >= 6  # the head is evaluated in one batch per plan
    assert agent.predictor.head_rows == agent.predictor.head_calls * 128 * 20 * 4


def test_same_seed_same_actions_bitwise(env: gym.Env) -> None:
    def run(seed: int) -> list[np.ndarray]:
        agent = SMPPIAgent(
            "compact_car", predictor=HeightPredictor(), costmap=MAP, seed=seed, **FAST
        )
        return _drive(env, agent, 4)[0]

    a, b = run(1), run(1)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_nan_predictor_never_gives_a_nan_action(env: gym.Env) -> None:
    agent = SMPPIAgent("compact_car", predictor=NaNPredictor(), costmap=MAP, **FAST)
    actions, _ = _drive(env, agent, 4)
    assert all(np.isfinite(a).all() for a in actions)
    assert agent.costmap.num_nonfinite > 0


@pytest.mark.parametrize("policy", sorted(POLICIES))
def test_every_policy_runs(env: gym.Env, policy: str) -> None:
    agent = SMPPIAgent("compact_car", policy=policy, predictor=HeightPredictor(), **FAST)
    actions, _ = _drive(env, agent, 2)
    assert all(np.isfinite(a).all() for a in actions)


def test_construction_errors_are_clear(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match="exactly one of checkpoint"):
        SMPPIAgent("compact_car")
    with pytest.raises(ValueError, match="exactly one of checkpoint"):
        SMPPIAgent("compact_car", "x.pt", predictor=HeightPredictor())
    with pytest.raises(ValueError, match="unknown policy 'fastest'"):
        SMPPIAgent("compact_car", predictor=HeightPredictor(), policy="fastest")
    with pytest.raises(ValueError, match="trained for vehicle 'suv', not 'compact_car'"):
        SMPPIAgent("compact_car", predictor=HeightPredictor(vehicle="suv"))
    with pytest.raises(ValueError, match="predictor has 4 wheels, 'offroad_6x6' has 6"):
        SMPPIAgent("offroad_6x6", predictor=HeightPredictor(vehicle="offroad_6x6"))

    loaded: list[str] = []

    class FakePredictor:
        @classmethod
        def from_checkpoint(cls, path):
            loaded.append(str(path))
            return HeightPredictor(vehicle="suv")

    fake = types.ModuleType("scate_model.learn.predictor")
    fake.Predictor = FakePredictor
    monkeypatch.setitem(sys.modules, "scate_model.learn.predictor", fake)
    with pytest.raises(ValueError, match=r"'suv.pt' was trained for vehicle 'suv'.*'compact_car'"):
        SMPPIAgent("compact_car", "suv.pt")
    agent = SMPPIAgent("suv", "suv.pt", **FAST)
    assert loaded == ["suv.pt", "suv.pt"] and agent.predictor.vehicle == "suv"
    monkeypatch.setitem(sys.modules, "scate_model.learn.predictor", None)  # import fails
    with pytest.raises(ImportError, match=r"scate_model\.learn\.predictor is not available"):
        SMPPIAgent("suv", "suv.pt")


def test_agents_load_by_import_string_and_need_a_lidar() -> None:
    from scate_gym.vehicle import load_vehicle

    spec = load_vehicle("suv")
    for name in ("OracleAgent", "GeometricAgent"):
        agent = load_agent(f"scate_model.nav.agents:{name}", spec)
        assert agent.spec.name == "suv"
    terrain = make_terrain()
    e = gym.make("ScaTE-OffRoad-v0", scene=terrain, lidar=None)
    try:
        obs, info = e.reset(seed=0)
        with pytest.raises(ValueError, match="lidar_points_world"):
            OracleAgent("compact_car", **FAST).act(obs, info)
    finally:
        e.close()


def test_geometric_agent_marks_a_wall_non_traversable_and_acts(env: gym.Env) -> None:
    agent = GeometricAgent("compact_car", costmap=MAP, **FAST)
    actions, _ = _drive(env, agent, 2)
    assert all(np.isfinite(a).all() for a in actions)
    cm = agent.costmap
    cm.reset()
    xs, ys = np.meshgrid(np.arange(-5, 5, 0.1), np.arange(-5, 5, 0.1))
    pts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], 1).astype(np.float32)
    wall = np.abs(pts[:, 0] - 2.0) < 0.3
    pts[wall, 2] = 1.0  # a 1 m step
    cm.insert(pts, None, torch.ones(len(pts)))
    cm.set_score(agent.geometric_score(cm))
    look = cm.lookup(torch.tensor([[-3.0, 0.0], [2.0, 0.0]]))
    assert float(look.score[0]) >= 0.5 > float(look.score[1])


def test_oracle_goes_round_a_tree_and_makes_progress(tmp_path) -> None:
    tree = Obstacle("cylinder", int(SemanticClass.TREE), (-5.0, 0.0, 3.0), (0.5, 0.5, 6.0))
    terrain = make_terrain(
        size_m=(40.0, 16.0),
        obstacles=(tree,),
        start=Pose2D(-15.0, 0.0, 0.0),
        goal=Pose2D(10.0, 0.0, 0.0),
    )
    e = gym.make("ScaTE-OffRoad-v0", vehicle="compact_car", scene=terrain, lidar=LIDAR)
    try:
        agent = OracleAgent(
            "compact_car",
            terrain=terrain,
            costmap=MAP,
            smppi={"num_samples": 256, "horizon": 25},
        )
        obs, info = e.reset(seed=0)
        agent.reset()
        start = info["distance_to_goal_m"]
        positions = [info["position_m"]]
        for _ in range(90):
            obs, _, terminated, truncated, info = e.step(agent.act(obs, info))
            positions.append(info["position_m"])
            if terminated or truncated:
                break
        assert info["outcome"] in ("running", "success"), info["outcome"]
        assert info["distance_to_goal_m"] < start - 12.0  # past the tree
        assert not info["obstacle_collision"]
        png = drive_png(tmp_path / "out" / "ep.png", terrain, np.array(positions), agent.costmap)
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        with pytest.raises(ValueError, match="positions_m must have shape"):
            drive_png(tmp_path / "bad.png", terrain, np.zeros((3, 4)))
    finally:
        e.close()


def test_contact_share_sets_the_map_threshold_from_the_positives_quantiles() -> None:
    class Calibrated(HeightPredictor):
        def positive_score_quantile(self, fraction: float) -> float:
            return 0.4 + 0.5 * fraction  # positives' scores uniform on [0.4, 0.9]

    agent = SMPPIAgent("compact_car", predictor=Calibrated(), contact_share=0.8, costmap=MAP)
    assert agent.costmap.config.traversable_threshold == pytest.approx(0.5)
    assert agent.costmap.config.cell_size_m == MAP["cell_size_m"]  # the rest of MAP holds
    stricter = SMPPIAgent("compact_car", predictor=Calibrated(), contact_share=0.5)
    assert stricter.costmap.config.traversable_threshold == pytest.approx(0.65)
    with pytest.raises(ValueError, match=r"contact_share must be in \(0, 1\)"):
        SMPPIAgent("compact_car", predictor=Calibrated(), contact_share=1.0)
    with pytest.raises(ValueError, match="not both"):
        SMPPIAgent(
            "compact_car",
            predictor=Calibrated(),
            contact_share=0.8,
            costmap={"traversable_threshold": 0.3},
        )
    with pytest.raises(ValueError, match="HeightPredictor has none"):
        SMPPIAgent("compact_car", predictor=HeightPredictor(), contact_share=0.8)


def test_default_contact_share_calibrates_where_the_predictor_has_quantiles() -> None:
    """``contact_share="auto"`` (the default): the 1 % quantile of the vehicle's own contacts
    where the checkpoint stores quantiles and the map sets no threshold; the config's
    threshold otherwise, and with ``contact_share=None``."""
    from scate_model.learn.predictor import Predictor
    from scate_model.learn.shipped import default_checkpoint
    from scate_model.nav.agents import DEFAULT_CONTACT_SHARE

    predictor = Predictor.from_checkpoint(default_checkpoint("offroad_6x6"))
    quantile = predictor.positive_score_quantile(1.0 - DEFAULT_CONTACT_SHARE)
    assert 0.0 < quantile < 0.5  # the shipped 6x6 scores 1 % of its contacts below 0.5
    auto = SMPPIAgent("offroad_6x6", predictor=predictor, costmap=MAP)
    assert auto.contact_share == DEFAULT_CONTACT_SHARE
    assert auto.costmap.config.traversable_threshold == pytest.approx(quantile)
    paper = SMPPIAgent("offroad_6x6", predictor=predictor, contact_share=None, costmap=MAP)
    assert paper.costmap.config.traversable_threshold == 0.5 and paper.contact_share is None
    fixed = SMPPIAgent(
        "offroad_6x6", predictor=predictor, costmap={**MAP, "traversable_threshold": 0.3}
    )
    assert fixed.costmap.config.traversable_threshold == 0.3
    plain = SMPPIAgent("compact_car", predictor=HeightPredictor(), costmap=MAP)  # no quantiles
    assert plain.costmap.config.traversable_threshold == 0.5
    with pytest.raises(ValueError, match="'auto' or None"):
        SMPPIAgent("compact_car", predictor=HeightPredictor(), contact_share="always")
