"""Report: Wilson intervals, cell statistics and the paper-finding checks."""

from __future__ import annotations

from pathlib import Path

import pytest

from scate_gym.bench.report import CellStats, paper_findings, summary_markdown, wilson_interval
from scate_gym.bench.runner import RESULT_FIELDS


def row(vehicle: str, scene: str, method: str, seed: int, outcome: str, **metrics) -> dict:
    r = dict.fromkeys(RESULT_FIELDS, "")
    r.update(vehicle=vehicle, scene=scene, method=method, seed=str(seed), outcome=outcome)
    r["key"] = f"{vehicle}/{scene}/{method}/{seed}"
    r["success"] = str(outcome == "success")
    for k, v in {"path_length_m": 50.0, "time_s": 10.0, **metrics}.items():
        r[k] = repr(float(v))
    return r


def test_wilson_interval_known_values() -> None:
    assert wilson_interval(0, 5) == pytest.approx((0.0, 0.4345), abs=1e-3)
    assert wilson_interval(5, 5) == pytest.approx((0.5655, 1.0), abs=1e-3)
    lo, hi = wilson_interval(3, 10)
    assert lo < 0.3 < hi and hi - lo == pytest.approx(0.5, abs=0.05)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_cell_stats_counts_errors_as_failures() -> None:
    rows = [
        row("suv", "s", "m", 0, "success", time_to_goal_s=12.0, barn_score=0.4),
        row("suv", "s", "m", 1, "collision"),
        row("suv", "s", "m", 2, "error"),
    ]
    rows[2]["path_length_m"] = rows[2]["time_s"] = ""
    s = CellStats(rows)
    assert s.n == 3 and s.rate("success") == pytest.approx(1 / 3)
    assert s.means["time_to_goal_s"] == pytest.approx(12.0)
    assert s.means["barn_score"] == pytest.approx(0.4 / 3)
    assert s.means["mean_speed_mps"] == pytest.approx(5.0)


def test_strike_free_counts_only_successes_without_a_chassis_strike() -> None:
    rows = [
        row("suv", "s", "m", 0, "success", chassis_strikes=0),
        row("suv", "s", "m", 1, "success", chassis_strikes=3),
        row("suv", "s", "m", 2, "collision", chassis_strikes=0),
        row("suv", "s", "m", 3, "success"),  # no strike count recorded: not known to be free
    ]
    rows[3]["chassis_strikes"] = ""
    s = CellStats(rows)
    assert s.counts["success"] == 3 and s.counts["strike_free"] == 1
    assert s.rate("strike_free") == pytest.approx(0.25)
    lo, hi = s.interval("strike_free")
    assert lo < 0.25 < hi
    d = s.as_dict()
    assert d["rates"]["strike_free"] == pytest.approx(0.25) and len(d["ci95"]["strike_free"]) == 2
    assert s.counts["other"] == 0  # the strike-free count is not an outcome
    suite = {
        "name": "t",
        "vehicles": ["suv"],
        "scenes": ["s"],
        "random_scenes": 0,
        "methods": {"m": {}},
        "seeds": [0, 1, 2, 3],
    }
    md = summary_markdown(rows, suite)
    header = next(line for line in md.splitlines() if line.startswith("| method | episodes"))
    cells = next(line for line in md.splitlines() if line.startswith("| m | 4 |"))
    columns = [c.strip() for c in header.strip("|").split("|")]
    values = [c.strip() for c in cells.strip("|").split("|")]
    assert len(columns) == len(values)
    assert values[columns.index("strike-free")].startswith("0.25 [")
    assert values[columns.index("success")].startswith("0.75 [")
    assert values[columns.index("strikes / episode")] == "1.0"


def test_paper_findings_follow_their_rules() -> None:
    car = "compact_car"
    rows = []
    for seed in range(3):
        rows += [
            row(car, "scenario_2", "scate", seed, "success", peak_wheel_force_rel=1.5),
            row(car, "scenario_2", "no_classification", seed, "collision"),
            row(
                car,
                "scenario_1",
                "scate",
                seed,
                "success",
                peak_wheel_force_rel=1.5,
                bump_fraction=0.0,
                path_ratio=1.2,
            ),
            row(car, "scenario_1", "no_regression", seed, "success", peak_wheel_force_rel=1.55),
            row(
                "offroad_6x6",
                "scenario_1",
                "scate",
                seed,
                "success",
                bump_fraction=0.2,
                path_ratio=1.0,
            ),
        ]
    lines = paper_findings(rows, table=Path("/nonexistent/results.json"))
    text = "\n".join(lines)
    assert lines[0].startswith("1. *Without classification")
    assert "collision 3 vs 0" in lines[0] and lines[0].endswith("**Reproduced.**")
    assert lines[1].startswith("2. *Without regression") and "**Not reproduced.**" in lines[1]
    assert lines[2].startswith("3. *The vehicles") and lines[2].endswith("**Reproduced.**")
    assert "`wheel_impact`" not in text  # no scenario_4 cells: left out
    assert lines[3].startswith("4. *Table I's order") and "Skipped: no Table I JSON" in lines[3]
    suite = {
        "name": "t",
        "vehicles": [car, "offroad_6x6"],
        "scenes": ["scenario_1", "scenario_2"],
        "random_scenes": 0,
        "methods": {m: {} for m in ("scate", "no_classification", "no_regression")},
        "seeds": [0, 1, 2],
    }
    md = summary_markdown(rows, suite)
    assert "## compact_car" in md and "## Findings, measured" in md
    assert "## Paired comparisons against `scate`" in md
    # scenario_2: no_classification collides on the 3 episodes scate solves: p = 0.25
    assert "| no_classification | scenario_2 | 3 | 0 | 0 | 3 | 0 | 0 / 0 | 0.25 |" in md
