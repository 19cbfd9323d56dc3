"""Episode metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scate_gym.metrics import EpisodeLog, summarize


def _log(outcome: str, steps: int, speed_mps: float = 2.0) -> EpisodeLog:
    log = EpisodeLog(
        start_xy_m=(0.0, 0.0),
        goal_xy_m=(10.0, 0.0),
        control_period_s=0.1,
        top_speed_mps=10.0,
        static_wheel_load_n=1000.0,
    )
    log.positions_m.append(np.zeros(3))
    for k in range(1, steps + 1):
        info = {
            "position_m": np.array([speed_mps * 0.1 * k, 0.0, 0.5]),
            "rpy_rad": np.radians([10.0 if k == 3 else 1.0, -2.0, 0.0]),
            "wheel_force_mean_n": np.full(4, 1000.0),
            "wheel_force_peak_n": np.full(4, 3000.0 if k == 5 else 1200.0),
            "chassis_strike": k in (4, 5),
            "outcome": outcome if k == steps else "running",
        }
        log.record(1.0, info)
    return log


def test_success_metrics() -> None:
    m = summarize(_log("success", 50))
    assert m.success and m.outcome == "success"
    assert m.steps == 50
    assert m.time_s == pytest.approx(5.0)
    assert m.time_to_goal_s == pytest.approx(5.0)
    assert m.path_length_m == pytest.approx(10.0)
    assert m.path_ratio == pytest.approx(1.0)
    assert m.max_abs_roll_deg == pytest.approx(10.0)
    assert m.max_abs_pitch_deg == pytest.approx(2.0)
    assert m.mean_wheel_force_rel == pytest.approx(1.0)
    assert m.peak_wheel_force_rel == pytest.approx(3.0)
    assert m.chassis_strikes == 2
    assert m.total_reward == pytest.approx(50.0)
    # OT = 10 m / 10 m/s = 1 s; AT = 5 s lies in [2 OT, 8 OT].
    assert m.barn_score == pytest.approx(1.0 / 5.0)


def test_barn_score_is_clipped_and_zero_on_failure() -> None:
    fast = summarize(_log("success", 10, speed_mps=10.0))  # AT = 1 s < 2 OT
    assert fast.barn_score == pytest.approx(0.5)
    slow = summarize(_log("success", 100, speed_mps=1.0))  # AT = 10 s > 8 OT
    assert slow.barn_score == pytest.approx(1.0 / 8.0)
    crash = summarize(_log("rollover", 20))
    assert not crash.success
    assert crash.barn_score == 0.0
    assert crash.time_to_goal_s is None
    assert math.isfinite(crash.path_ratio)


def test_recovery_counts_of_the_agent_become_metrics() -> None:
    from types import SimpleNamespace

    from scate_gym.metrics import RECOVERY_FIELDS

    log = _log("stuck", 20)
    assert summarize(log).recovery_backoffs == 0  # an agent without recovery: zeros
    log.note_agent(SimpleNamespace(recovery={"stalls": 3, "backoffs": 2, "relaxed": 1}))
    m = summarize(log)
    assert (m.recovery_stalls, m.recovery_backoffs, m.recovery_relaxed) == (3, 2, 1)
    assert m.recovery_widened == m.recovery_restored == m.recovery_blocked == 0
    assert set(RECOVERY_FIELDS.values()) <= set(m.as_dict())
    log.note_agent(object())  # no recovery attribute: nothing kept
    assert log.recovery == {} and summarize(log).recovery_stalls == 0
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['naps'\]"):
        log.note_agent(SimpleNamespace(recovery={"naps": 1}))
    with pytest.raises(ValueError, match="must be a count"):
        log.note_agent(SimpleNamespace(recovery={"stalls": -1}))


def test_recovery_fields_match_the_navigator_counts() -> None:
    pytest.importorskip("torch")
    from scate_gym.metrics import RECOVERY_FIELDS
    from scate_model.nav.recovery import RECOVERY_COUNTS

    assert tuple(RECOVERY_FIELDS) == RECOVERY_COUNTS
