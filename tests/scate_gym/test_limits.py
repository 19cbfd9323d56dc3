"""The climb trial: its ramp, its physics against the drive-torque bound, the bisection, the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from scate_gym import limits
from scate_gym.limits import (
    ClimbTrial,
    climb_trial,
    drive_torque_bound_deg,
    max_climb_angle_deg,
    ramp_terrain,
)
from scate_gym.semantics import SemanticClass
from scate_gym.vehicle import load_vehicle


def test_ramp_is_planar_at_its_angle_between_a_flat_approach_and_a_plateau():
    t = ramp_terrain(20.0, rise_m=2.0, run_up_m=3.0)
    ramp = 3.0 / math.tan(math.radians(20.0))  # rises rise_m + 1
    x = np.linspace(1.5, ramp - 1.5, 7)  # 5 sigma clear of the rounded foot and crest
    slope = (t.height_at(x + 0.2, 0.0) - t.height_at(x - 0.2, 0.0)) / 0.4
    np.testing.assert_allclose(slope, math.tan(math.radians(20.0)), rtol=1e-6)
    assert t.height_at(-2.0, 3.0) == pytest.approx(0.0, abs=1e-9)
    assert t.height_at(ramp + 3.0, -3.0) == pytest.approx(3.0, abs=1e-9)
    assert t.class_at(ramp / 2, 0.0) == SemanticClass.SLOPE
    assert t.class_at(-2.0, 0.0) == SemanticClass.GROUND
    assert (t.start.x_m, t.start.y_m) == (-3.0, 0.0)


@pytest.mark.parametrize("kwargs", [{"angle_deg": 0.0}, {"angle_deg": 85.0}, {"rise_m": 0.0}])
def test_ramp_rejects_bad_geometry_by_name(kwargs):
    args = {"angle_deg": 10.0, "rise_m": 1.0, "run_up_m": 0.0, **kwargs}
    name = next(iter(kwargs))
    with pytest.raises(ValueError, match=name):
        ramp_terrain(args.pop("angle_deg"), **args)


def test_compact_car_climbs_a_gentle_ramp_and_not_one_past_its_torque_bound():
    """From rest, the climb limit is set by the drive torque: the car (1100 N m on 0.30 m
    wheels, 1200 kg, bound 18.1 deg) climbs 10 deg and slides back on bound + 3 deg."""
    car = load_vehicle("compact_car")
    bound = drive_torque_bound_deg(car)
    assert bound == pytest.approx(math.degrees(math.asin(1100 / (0.30 * 1200 * 9.81))), abs=0.1)
    gentle = climb_trial(car, 10.0, rise_m=2.0)
    assert gentle.climbed and gentle.end is None and gentle.reached_m >= 2.0
    steep = climb_trial(car, bound + 3.0, rise_m=2.0)
    assert not steep.climbed
    assert steep.end == "slid_back"
    assert steep.reached_m < 2.0


def _fake_trial(limit_deg: float):
    calls = []

    def trial(spec, angle_deg, **kwargs):
        calls.append(angle_deg)
        ok = angle_deg <= limit_deg
        return ClimbTrial(angle_deg, ok, 1.0 if ok else 0.2, 1.0, None if ok else "slid_back")

    return trial, calls


def test_bisection_brackets_the_limit_within_the_resolution(monkeypatch):
    trial, calls = _fake_trial(17.3)
    monkeypatch.setattr(limits, "climb_trial", trial)
    angle, trials = max_climb_angle_deg(None, low_deg=2.0, high_deg=45.0, resolution_deg=0.25)
    assert 17.3 - 0.25 <= angle <= 17.3
    assert [t.angle_deg for t in trials] == calls
    assert calls[:2] == [45.0, 2.0]
    # the ends: a vehicle that climbs everything, one that climbs nothing
    monkeypatch.setattr(limits, "climb_trial", _fake_trial(60.0)[0])
    assert max_climb_angle_deg(None)[0] == 45.0
    monkeypatch.setattr(limits, "climb_trial", _fake_trial(1.0)[0])
    assert max_climb_angle_deg(None)[0] == 2.0


@pytest.mark.parametrize(
    "kwargs", [{"low_deg": 30.0, "high_deg": 20.0}, {"low_deg": 0.0}, {"resolution_deg": 0.0}]
)
def test_bisection_rejects_a_bad_bracket(kwargs):
    with pytest.raises(ValueError, match="low_deg < high_deg"):
        max_climb_angle_deg(None, **kwargs)


def test_cli_writes_one_row_per_vehicle_and_run_up(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(limits, "climb_trial", _fake_trial(12.0)[0])
    out = tmp_path / "limits.json"
    assert limits.main(["--vehicle", "suv", "--run-up-m", "0", "5", "--json", str(out)]) == 0
    payload = json.loads(out.read_text())
    rows = payload["results"]
    assert [(r["vehicle"], r["run_up_m"]) for r in rows] == [("suv", 0.0), ("suv", 5.0)]
    assert all(12.0 - 0.5 <= r["max_climb_deg"] <= 12.0 for r in rows)
    assert payload["command"][:3] == ["python", "-m", "scate_gym.limits"]
    assert "suv" in capsys.readouterr().out
