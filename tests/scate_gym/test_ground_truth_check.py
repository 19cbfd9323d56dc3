"""The validation by driving: trial terrains, one crossing each way, the agreement table."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scate_gym import ground_truth_check as gtc
from scate_gym.ground_truth_check import (
    Feature,
    TrialResult,
    agreement_table,
    features,
    run_trial,
    trial_terrain,
)
from scate_gym.semantics import SemanticClass
from scate_gym.vehicle import load_vehicle


def _result(vehicle, kind, label, succeeded):
    return TrialResult(
        vehicle,
        f"{kind}_x",
        kind,
        "",
        False,
        0.1,
        1.0,
        succeeded,
        None,
        0.0,
        1.0,
        label,
        label,
        0,
        (),
        0.0,
    )


def test_agreement_table_counts_each_cell_of_the_confusion():
    rows = [
        _result("a", "bump", True, True),
        _result("a", "bump", True, False),
        _result("a", "bump", False, False),
        _result("a", "slope", False, True),
        _result("b", "bump", True, True),
    ]
    table = {(r["vehicle"], r["class"]): r for r in agreement_table(rows)}
    bump = table[("a", "bump")]
    assert (bump["n"], bump["tt"], bump["tf"], bump["ft"], bump["ff"]) == (3, 1, 1, 0, 1)
    assert bump["agreement"] == pytest.approx(2 / 3)
    assert table[("a", "slope")]["agreement"] == 0.0
    assert table[("a", "all")]["n"] == 4 and table[("a", "all")]["agreement"] == 0.5
    assert table[("b", "all")]["agreement"] == 1.0
    assert ("a", "ridge") not in table


def test_grids_are_fixed_span_every_class_and_differ():
    tune, confirm = features("tune"), features("confirm")
    assert {f.kind for f in tune} == set(gtc.CLASSES) == {f.kind for f in confirm}
    assert not {f.name for f in tune} & {f.name for f in confirm}
    assert any(f.side for f in tune) and any(not f.side for f in tune)
    with pytest.raises(ValueError, match="unknown grid 'x'"):
        features("x")
    with pytest.raises(ValueError, match="kind 'step'"):
        Feature("step", 0.1, 1.0)


def test_trial_terrain_puts_the_feature_ahead_of_the_start_on_flat_ground():
    spec = load_vehicle("suv")
    t = trial_terrain(Feature("bump", 0.3, 1.0, "cosine", side=True), spec)
    assert t.height_at(0.0, 0.5 * spec.track_m) == pytest.approx(0.3, abs=0.01)  # off-vertex
    assert t.height_at(-8.0, 0.0) == 0.0 and t.start.x_m == -12.0 and t.goal.x_m > 1.0
    assert t.class_at(0.0, 0.5 * spec.track_m) == SemanticClass.BUMP


def test_a_crossing_and_its_label_agree_on_an_easy_and_an_impossible_bump():
    """The compact car crosses a 5 cm dome under one wheel track and strikes its chassis on a
    45 cm dome between the tracks (clearance 0.15 m); the label says so beforehand."""
    easy = run_trial("compact_car", Feature("bump", 0.05, 1.0, "cosine", side=True))
    assert easy.label and easy.succeeded and easy.end is None and easy.agrees
    hard = run_trial("compact_car", Feature("bump", 0.45, 1.5, "cosine"))
    assert not hard.label and not hard.succeeded and hard.agrees
    assert hard.end == "chassis_strike" and 5 in hard.reasons


def test_cli_reuses_outcomes_and_writes_the_tables(tmp_path, monkeypatch, capsys):
    feats = features("tune")[:1]
    monkeypatch.setattr(gtc, "features", lambda grid: feats)
    earlier = tmp_path / "earlier.json"
    row = {
        "vehicle": "suv",
        "feature": feats[0].name,
        "succeeded": False,
        "end": "stall",
        "progress_m": 1.0,
        "time_s": 3.0,
    }
    earlier.write_text(json.dumps({"trials": {"tune": [row]}}))
    out = tmp_path / "run.json"
    argv = ["--vehicle", "suv", "--grid", "tune", "--outcomes", str(earlier)]
    assert gtc.main([*argv, "--json", str(out), "--out", str(tmp_path)]) == 0
    payload = json.loads(out.read_text())
    trial = payload["trials"]["tune"][0]
    assert trial["end"] == "stall" and trial["succeeded"] is False  # reused, not driven
    assert payload["tables"]["tune"][-1]["class"] == "all"
    assert (tmp_path / "agreement.csv").read_text().startswith("grid,vehicle,class")
    assert "agreement" in (tmp_path / "agreement.md").read_text()
    with pytest.raises(SystemExit):
        gtc.main(["--vehicle", "tank"])
    assert "unknown vehicle 'tank'" in capsys.readouterr().err
    assert np.isfinite(payload["wall_s"])
