"""The examples of ``docs/bring_your_own_method.md`` run as the page says, kept short.

``examples/own_predictor.py``: a predictor of one's own behind the protocol, driven by the
SMPPI navigator; ``examples/own_agent.py`` and ``examples/own_suite.toml``: an agent of one's
own in a suite of one's own, run by ``scate-bench`` with ``PYTHONPATH=examples``. The suite is
shortened here (the tiny test scene, the tiny LiDAR, a few control steps, few SMPPI samples);
everything else is the committed file.
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from scate_gym.bench.suite import load_suite
from scate_gym.env import OUTCOMES
from scate_gym.vehicle import load_vehicle
from scate_model.learn.protocol import TraversabilityPredictor
from scate_model.nav.agents import SMPPIAgent
from tests.scate_gym.test_cli import SMALL_SCENE

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SUITE = EXAMPLES / "own_suite.toml"
VALID_OUTCOMES = {*OUTCOMES, "running"}
"""``running``: the step limit ended the episode before the env did."""
STEPS = 6


@pytest.fixture
def examples(monkeypatch: pytest.MonkeyPatch) -> Any:
    """``examples/`` on the import path, as ``PYTHONPATH=examples`` puts it."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    import own_predictor

    return own_predictor


def _grid(half_m: float = 3.0, step_m: float = 0.1) -> np.ndarray:
    """``(N, 2)`` x-y of a square grid [m]."""
    axis = np.arange(-half_m, half_m + 1e-9, step_m)
    return np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)


def test_local_plane_predictor_is_a_predictor_and_scores_walls_low(examples: Any) -> None:
    spec = load_vehicle("compact_car")
    p = examples.LocalPlanePredictor(spec)
    assert isinstance(p, TraversabilityPredictor)
    assert (p.vehicle, p.num_wheels, p.feature_dim) == ("compact_car", 4, 3)
    xy = _grid()
    rng = np.random.default_rng(0)
    flat = np.c_[xy, 0.005 * rng.standard_normal(len(xy))].astype(np.float32)
    features, flat_score = p.encode(flat)
    assert features.shape == (len(xy), 3) and features.dtype == torch.float32
    assert flat_score.shape == (len(xy),) and float(flat_score.min()) >= 0.5
    # a 0.4 m wall at x = 0, taller than the compact car's 0.15 m step limit
    wall = flat.copy()
    wall[:, 2] += np.where(xy[:, 0] > 0, 0.4, 0.0)
    _, wall_score = p.encode(wall)
    at_wall = np.abs(xy[:, 0]) < 0.2
    assert float(wall_score[at_wall].max()) < 0.5
    assert float(wall_score[np.abs(xy[:, 0]) > 1.0].min()) >= 0.5  # the floor either side
    # a ramp below the slope limit (half the tipping angle, 27 deg) passes, a steeper one not
    for angle_deg, passes in ((10.0, True), (40.0, False)):
        ramp = np.c_[xy, np.tan(np.radians(angle_deg)) * xy[:, 0]].astype(np.float32)
        feats, score = p.encode(ramp)
        assert float(feats[:, 0].mean()) == pytest.approx(angle_deg, abs=0.5)
        assert bool((score >= 0.5).all()) is passes
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        p.encode(flat[:, :2])


def test_local_plane_wheel_force_grows_with_roughness_and_speed(examples: Any) -> None:
    spec = load_vehicle("suv")
    p = examples.LocalPlanePredictor(spec)
    feats = torch.tensor([[0.0, 0.0, 0.0], [5.0, 0.1, 0.05], [5.0, 0.1, 0.05]])
    speed = torch.tensor([3.0, 0.0, 3.0])
    mean, std = p.wheel_force(feats, speed, torch.zeros(3), torch.tensor([0, 1, 3]))
    assert mean.shape == std.shape == (3,)
    assert float(mean[0]) == pytest.approx(spec.static_wheel_load_n)  # smooth: static load
    assert spec.static_wheel_load_n < float(mean[1]) < float(mean[2])
    assert bool((std > 0).all())
    with pytest.raises(ValueError, match=r"features must be \(M, 3\)"):
        p.wheel_force(feats[:, :2], speed, torch.zeros(3), torch.zeros(3, dtype=torch.int64))


def test_own_smppi_agent_takes_the_predictor(examples: Any) -> None:
    agent = examples.OwnSMPPIAgent.for_vehicle("offroad_6x6", radius_m=0.5, seed=3)
    assert isinstance(agent, SMPPIAgent) and agent.seed == 3
    assert isinstance(agent.predictor, examples.LocalPlanePredictor)
    assert agent.predictor.radius_m == 0.5 and agent.predictor.num_wheels == 6
    assert agent.checkpoint is None and agent.contact_share is None
    other = examples.LocalPlanePredictor(load_vehicle("compact_car"))
    with pytest.raises(ValueError, match="trained for vehicle 'compact_car', not 'suv'"):
        SMPPIAgent("suv", predictor=other)
    with pytest.raises(ValueError, match="radius_m must be a positive number"):
        examples.OwnSMPPIAgent.for_vehicle("suv", radius_m=0.0)


def test_own_predictor_main_drives_an_episode(
    examples: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    argv = ["--vehicle", "suv", "--scene", str(scene), "--max-steps", str(STEPS)]
    argv += ["--lidar", "tiny", "--samples", "32", "--horizon", "10"]
    assert examples.main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("vehicle=suv scene=") and "agent=OwnSMPPIAgent" in lines[0]
    printed = dict(line.split(maxsplit=1) for line in lines[1:])
    assert printed["outcome"] in VALID_OUTCOMES
    assert int(printed["steps"]) == STEPS
    assert float(printed["path_length_m"]) > 0.1  # it drove off towards the goal
    assert examples.main(["--vehicle", "tank", "--lidar", "tiny"]) == 2
    assert "unknown vehicle 'tank'" in capsys.readouterr().err


def _toml(value: Any) -> str:
    """``value`` as a TOML value (inline tables for mappings)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"no TOML for {value!r}")


def test_own_suite_runs_with_scate_bench(tmp_path: Path) -> None:
    suite = load_suite(SUITE)  # the committed file parses (its agents import only when run)
    assert {"tilt_pursuit", "local_plane"} <= set(suite.methods)
    assert suite.methods["tilt_pursuit"].agent == "own_agent:TiltAwarePursuitAgent"
    assert suite.methods["local_plane"].agent == "own_predictor:OwnSMPPIAgent"
    raw = tomllib.loads(SUITE.read_text())
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    raw["vehicles"] = raw["vehicles"][:1]
    raw["scenes"] = [str(scene)]
    raw["seeds"] = 1
    raw["max_steps"] = STEPS
    raw["env"]["lidar"] = "tiny"
    small = {"num_samples": 32, "horizon": 10}
    for name, spec in suite.methods.items():
        if spec.smppi or name == "local_plane":
            table = raw.setdefault("agents", {}).setdefault(name, {})
            table["kwargs"] = {**table.get("kwargs", {}), "smppi": small}
    short = tmp_path / "own_short.toml"
    short.write_text("".join(f"{k} = {_toml(v)}\n" for k, v in raw.items()))
    out = tmp_path / "own"
    bench = Path(sys.executable).with_name("scate-bench")
    env = {**os.environ, "PYTHONPATH": "examples"}
    cmd = [str(bench), "--suite", str(short), "--out", str(out), "--workers", "1", "--quiet"]
    done = subprocess.run(
        [*cmd, "--no-plots"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=240
    )
    assert done.returncode == 0, done.stderr
    assert f"{len(suite.methods)} episode(s) run, 0 already done, 0 error(s)" in done.stdout
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted(r["method"] for r in rows) == sorted(suite.methods)
    for row in rows:
        assert row["error"] == "", row
        assert row["outcome"] in VALID_OUTCOMES, row
        assert int(row["steps"]) == STEPS or row["outcome"] != "running", row
        assert math.isfinite(float(row["path_length_m"])), row
    # the agent of one's own drove (pure pursuit and it leave the start at once)
    moved = {r["method"]: float(r["path_length_m"]) for r in rows}
    assert moved["tilt_pursuit"] > 0.1 and moved["pure_pursuit"] > 0.1
