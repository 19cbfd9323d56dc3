"""``scate-drive`` and the agent loader."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from scate_gym.agents import PurePursuitAgent
from scate_gym.cli.drive import load_agent, main
from scate_gym.vehicle import load_vehicle

SMALL_SCENE = """
size_m = [30.0, 12.0]
start = [-10.0, 0.0, 0.0]
goal = [6.0, 0.0]
goal_radius_m = 2.0
layout_seed = 0
[base]
amplitude_m = 0.02
"""


def test_drive_runs_an_episode_and_writes_metrics(tmp_path: Path, capsys) -> None:
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    out = tmp_path / "m.json"
    code = main(["--scene", str(scene), "--vehicle", "suv", "--lidar", "none", "--json", str(out)])
    assert code == 0
    metrics = json.loads(out.read_text())
    assert metrics["outcome"] == "success"
    assert metrics["path_ratio"] == pytest.approx(1.0, abs=0.1)
    printed = capsys.readouterr().out
    assert "outcome" in printed and "success" in printed


def test_drive_rejects_bad_input(capsys) -> None:
    assert main(["--vehicle", "tank", "--lidar", "none"]) == 2
    assert "unknown vehicle 'tank'" in capsys.readouterr().err
    assert main(["--agent", "no_such_module:Agent", "--lidar", "none"]) == 2
    assert "cannot load agent" in capsys.readouterr().err


def test_load_agent() -> None:
    agent = load_agent("scate_gym.agents:PurePursuitAgent", load_vehicle("suv"))
    assert isinstance(agent, PurePursuitAgent)
    assert agent.wheelbase_m == pytest.approx(2.8)
    with pytest.raises(ValueError, match="module:Class"):
        load_agent("PurePursuitAgent", None)
