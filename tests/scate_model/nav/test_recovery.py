"""Recovery of a navigator that stands still: each behaviour triggers, is counted, has its
effect (reverse action, widened search, threshold lowered and restored) and can be switched
off."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pytest
import torch

from scate_model.nav.agents import SMPPIAgent
from scate_model.nav.recovery import RECOVERY_COUNTS, Recovery, RecoveryConfig
from tests.scate_model.nav.test_costmap import HeightPredictor

FAST = {"smppi": {"num_samples": 64, "horizon": 15}}
MAP = {"size_m": 30.0, "cell_size_m": 0.5, "fill_radius_cells": 1}


class QuantilePredictor(HeightPredictor):
    """:class:`HeightPredictor` with stored contact-score quantiles: the score below which a
    fraction ``f`` of the positives lie is ``f`` (so a contact share ``s`` gives ``1 - s``)."""

    meta: ClassVar[dict] = {"positive_score_quantiles": list(np.linspace(0.0, 1.0, 101))}

    def positive_score_quantile(self, fraction: float) -> float:
        return float(fraction)


class Machine:
    """A :class:`Recovery` with recording callbacks."""

    def __init__(self, levels: list[float] | None = None, **cfg: Any) -> None:
        self.thresholds: list[float] = []
        self.searches: list[tuple[float, float]] = []
        self.rec = Recovery(
            RecoveryConfig(**cfg),
            0.1,
            levels=[0.3, 0.2] if levels is None else levels,
            set_threshold=self.thresholds.append,
            base_threshold=0.4,
            set_search=lambda k, s: self.searches.append((k, s)),
        )

    def run(self, steps: int, distance: float, *, no_path: bool = False, clear: bool = True):
        out = [self.rec.update(np.zeros(2), distance, no_path, lambda _: clear)]
        for _ in range(steps - 1):
            out.append(self.rec.update(np.zeros(2), distance, no_path, lambda _: clear))
        return out


def test_a_pinned_vehicle_triggers_a_backoff_after_the_stall_window() -> None:
    m = Machine(stall_window_s=1.0, backoff_max_s=0.5, widen_steps=3)
    reverse = m.run(10, 20.0)
    assert reverse == [False] * 10  # 1 s: the window has just passed at step 11
    assert m.rec.update(np.zeros(2), 20.0, False, lambda _: True) is True
    assert m.rec.counts["stalls"] == 1 and m.rec.counts["backoffs"] == 1
    # it reverses until backoff_max_s (the vehicle does not move: pinned), then widens
    reverse = m.run(6, 20.0)
    assert reverse[:4] == [True] * 4 and not reverse[-1]
    assert m.rec.counts["backoff_steps"] == 5
    assert m.rec.counts["widened"] == 1 and m.searches[-1] == (2.0, 2.0)
    m.run(3, 20.0)
    assert m.searches[-1] == (1.0, 1.0)  # widen_steps later, the search is back


def test_backoff_ends_after_its_distance_and_is_skipped_when_the_rear_is_blocked() -> None:
    m = Machine(stall_window_s=0.5, backoff_m=1.0)
    m.run(6, 10.0)
    assert m.rec.mode == "backoff"
    assert m.rec.update(np.array([-0.5, 0.0]), 10.0, False, lambda _: True) is True
    assert m.rec.update(np.array([-1.1, 0.0]), 10.0, False, lambda _: True) is False
    assert m.rec.mode == "drive" and m.rec.counts["widened"] == 1
    blocked = Machine(stall_window_s=0.5)
    assert not any(blocked.run(12, 10.0, clear=False))
    assert blocked.rec.counts["stalls"] >= 1 and blocked.rec.counts["backoffs"] == 0
    assert blocked.rec.counts["widened"] >= 1  # it still widens the search


def test_progress_resets_the_stall_clock() -> None:
    m = Machine(stall_window_s=1.0)
    for k in range(40):  # 1 m per second: progress every 0.5 m
        assert not m.rec.update(np.zeros(2), 30.0 - 0.1 * k, False, lambda _: True)
    assert m.rec.counts == dict.fromkeys(RECOVERY_COUNTS, 0)


def test_a_vehicle_moving_at_speed_is_not_stalled() -> None:
    m = Machine(stall_window_s=0.5)
    for _ in range(20):  # a detour: no goal progress, but at 3 m/s
        assert not m.rec.update(np.zeros(2), 10.0, False, lambda _: True, 3.0)
    assert m.rec.counts["stalls"] == 0
    assert m.rec.update(np.zeros(2), 10.0, False, lambda _: True, 0.1)  # it stops: stalled
    assert m.rec.counts["stalls"] == 1


def test_threshold_relaxes_level_by_level_from_the_second_trigger_and_is_restored() -> None:
    m = Machine(stall_window_s=0.5, backoff=False, relax_after=2, restore_progress_m=2.0)
    m.run(6, 10.0)
    assert m.rec.counts["stalls"] == 1 and m.rec.counts["relaxed"] == 0
    assert m.rec.threshold == 0.4
    m.run(5, 10.0)
    assert m.rec.counts["relaxed"] == 1 and m.thresholds[-1] == 0.3 == m.rec.threshold
    m.run(5, 10.0)
    assert m.rec.counts["relaxed"] == 2 and m.thresholds[-1] == 0.2
    m.run(10, 10.0)  # no lower level: stays at the loosest
    assert m.rec.counts["relaxed"] == 2 and m.rec.threshold == 0.2
    m.run(1, 7.5)  # 2.5 m of progress since the last relaxation
    assert m.rec.counts["restored"] == 1 and m.thresholds[-1] == 0.4 == m.rec.threshold


def test_levels_keep_the_floor_and_a_missing_path_triggers() -> None:
    m = Machine(levels=[0.3, 0.01], relax_floor=0.1)
    assert m.rec.levels == [0.3, 0.1]
    m = Machine(blocked_for_s=0.3, stall_window_s=100.0)
    assert m.run(2, 10.0, no_path=True) == [False, False]
    assert m.run(1, 10.0, no_path=True) == [True]
    assert m.rec.counts["blocked"] == 1 and m.rec.counts["stalls"] == 0


def test_switches_turn_each_behaviour_off() -> None:
    off = Machine(enabled=False, stall_window_s=0.2)
    assert not any(off.run(50, 10.0, no_path=True))
    assert off.rec.counts == dict.fromkeys(RECOVERY_COUNTS, 0)
    quiet = Machine(backoff=False, widen=False, relax=False, stall_window_s=0.2)
    assert not any(quiet.run(50, 10.0))
    assert quiet.rec.counts["stalls"] > 0
    assert quiet.rec.counts["backoffs"] == quiet.rec.counts["widened"] == 0
    assert quiet.rec.counts["relaxed"] == 0 and quiet.thresholds == [0.4]  # reset only


def test_bad_recovery_config_is_refused_with_the_field_name() -> None:
    with pytest.raises(ValueError, match="backoff_throttle"):
        RecoveryConfig(backoff_throttle=0.5)
    with pytest.raises(ValueError, match="relax_shares must increase"):
        RecoveryConfig(relax_shares=(0.999, 0.995))
    with pytest.raises(ValueError, match="stall_window_s"):
        RecoveryConfig(stall_window_s=float("nan"))
    with pytest.raises(ValueError, match="recovery"):
        SMPPIAgent("compact_car", predictor=HeightPredictor(), recovery={"stall_windw_s": 1.0})


# --------------------------------------------------------------------------- on an agent
def _ground(x0: float = -12.0, x1: float = 12.0) -> np.ndarray:
    xs, ys = np.meshgrid(np.arange(x0, x1, 0.25), np.arange(-12.0, 12.0, 0.25))
    return np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)]).astype(np.float32)


def _wall(x: float) -> np.ndarray:
    """Points 1 m high (above HeightPredictor's obstacle height) across the whole map at x."""
    ys, zs = np.meshgrid(np.arange(-16.0, 16.0, 0.2), np.arange(0.6, 1.2, 0.2))
    xs = np.full(ys.size, x)
    return np.column_stack([xs, ys.ravel(), zs.ravel()]).astype(np.float32)


def _step(agent: SMPPIAgent, points: np.ndarray, goal_x: float = 10.0) -> np.ndarray:
    """One act() of a vehicle standing at the origin facing +x (pinned: it never moves)."""
    info = {
        "position_m": np.zeros(3),
        "rpy_rad": np.zeros(3),
        "body_velocity_mps": np.zeros(3),
        "steer_angle_rad": 0.0,
        "lidar_points_world": points,
    }
    obs = {"goal": np.array([goal_x, 0.0], np.float32), "mask": np.ones(len(points), bool)}
    return agent.act(obs, info)


def test_a_pinned_agent_reverses_and_widens_its_search() -> None:
    agent = SMPPIAgent(
        "compact_car",
        predictor=HeightPredictor(),
        costmap=MAP,
        recovery={"stall_window_s": 1.0, "backoff_max_s": 0.5, "widen_steps": 4},
        **FAST,
    )
    agent.reset()
    ground = _ground()
    actions = [_step(agent, ground) for _ in range(11)]
    assert all(a[0] > -0.5 for a in actions[:10])
    assert actions[10][0] == pytest.approx(-0.6) and actions[10][1] == 0.0
    assert agent.recovery["stalls"] == 1 and agent.recovery["backoffs"] == 1
    for _ in range(5):
        _step(agent, ground)
    assert agent.recovery["widened"] == 1
    assert agent.controller.num_samples == 128  # 2 x 64 while widened
    assert agent.controller.rollout(torch.zeros(5), agent.controller.sample()[0]).shape[0] == 128
    for _ in range(4):
        _step(agent, ground)
    assert agent.controller.num_samples == 64
    assert np.isfinite(_step(agent, ground)).all()
    agent.reset()
    assert agent.recovery == dict.fromkeys(RECOVERY_COUNTS, 0)


def test_a_map_blocked_ahead_relaxes_the_calibrated_threshold_and_restores_it() -> None:
    predictor = QuantilePredictor(obstacle_z_m=0.5)
    agent = SMPPIAgent(
        "compact_car",
        predictor=predictor,
        costmap=MAP,
        contact_share=0.6,  # threshold 0.4; relaxed levels 0.2 (share 0.8), 0.1 (share 0.9)
        recovery={
            "stall_window_s": 0.5,
            "backoff": False,
            "relax_after": 1,
            "relax_shares": (0.8, 0.9),
            "restore_progress_m": 1.0,
        },
        **FAST,
    )
    assert agent.traversable_threshold == pytest.approx(0.4)
    agent.reset()
    blocked = np.concatenate([_ground(), _wall(4.0)])
    for _ in range(3):
        _step(agent, blocked)
    assert agent.cost.no_path(torch.zeros(2))  # the wall closes the whole window
    for _ in range(4):
        _step(agent, blocked)
    assert agent.recovery["blocked"] + agent.recovery["stalls"] >= 1
    assert agent.recovery["relaxed"] >= 1
    assert agent.traversable_threshold == pytest.approx(0.2)
    _step(agent, blocked, goal_x=8.0)  # 2 m nearer the goal: the base threshold is back
    assert agent.recovery["restored"] == 1
    assert agent.traversable_threshold == pytest.approx(0.4)


def test_recovery_off_never_leaves_the_plan() -> None:
    agent = SMPPIAgent(
        "compact_car",
        predictor=HeightPredictor(),
        costmap=MAP,
        recovery={"enabled": False, "stall_window_s": 0.3},
        **FAST,
    )
    agent.reset()
    ground = _ground()
    for _ in range(8):
        _step(agent, ground)
    assert agent.recovery == dict.fromkeys(RECOVERY_COUNTS, 0)
    assert agent.controller.num_samples == 64
