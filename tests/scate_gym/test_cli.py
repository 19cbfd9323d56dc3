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


# ------------------------------------------------------------ --policy, --png, bump_fraction

FAST_SMPPI = ["--samples", "32", "--horizon", "8", "--max-steps", "3"]
"""A tiny controller and three control steps: enough to exercise the loop, in seconds."""


@pytest.fixture
def small_scene(tmp_path: Path) -> Path:
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    return scene


@pytest.fixture
def one_torch_thread():
    """Small tensors: one thread avoids OpenMP spinning on a shared machine."""
    torch = pytest.importorskip("torch")
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _is_png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("policy", ["geometric", "oracle"])
def test_drive_policy_runs_smppi_and_writes_a_png(
    policy: str, small_scene: Path, tmp_path: Path, capsys, one_torch_thread
) -> None:
    png, out = tmp_path / "figs" / f"{policy}.png", tmp_path / "m.json"
    argv = ["--scene", str(small_scene), "--lidar", "tiny", "--policy", policy, *FAST_SMPPI]
    assert main([*argv, "--png", str(png), "--json", str(out)]) == 0
    assert _is_png(png)
    metrics = json.loads(out.read_text())
    assert metrics["steps"] == 3 and metrics["outcome"] == "running"
    assert metrics["bump_fraction"] == 0.0  # no bumps in the small scene
    printed = capsys.readouterr().out
    assert f"policy={policy}" in printed and "bump_fraction" in printed and str(png) in printed


def test_drive_policy_png_defaults_to_outputs(
    small_scene: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    argv = ["--scene", str(small_scene), "--lidar", "none", "--policy", "pure_pursuit"]
    assert main([*argv, "--max-steps", "2", "--seed", "4"]) == 0
    assert _is_png(tmp_path / "outputs" / "compact_car_small_pure_pursuit_seed4.png")


def test_drive_without_policy_writes_no_png_and_honours_max_steps(
    small_scene: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "m.json"
    argv = ["--scene", str(small_scene), "--lidar", "none", "--max-steps", "2"]
    assert main([*argv, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["steps"] == 2
    assert not (tmp_path / "outputs").exists()


def test_drive_policy_rejects_bad_combinations(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--policy", "geometric", "--agent", "scate_gym.agents:PurePursuitAgent"])
    assert exc.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--policy", "fastest"])
    assert "invalid choice: 'fastest'" in capsys.readouterr().err
    cases = {
        ("--policy", "geometric", "--checkpoint", "x.pt"): (
            "--checkpoint is for the learned methods"
        ),
        ("--checkpoint", "x.pt"): "--checkpoint is for the learned methods",
        ("--policy", "oracle", "--lidar", "none"): "drop --lidar none",
        ("--samples", "8"): "--samples is for the SMPPI policies",
        ("--policy", "geometric", "--horizon", "0"): "--horizon must be >= 1",
        ("--max-steps", "0"): "--max-steps must be >= 1",
        ("--policy", "geometric", "--png", "x.jpg"): "--png needs a .png path",
        ("--policy", "oracle", "--contact-share", "0.9"): (
            "--contact-share is for the learned methods"
        ),
        ("--policy", "scate", "--contact-share", "1.5"): "--contact-share must be 'auto'",
        ("--policy", "scate", "--contact-share", "high"): "--contact-share must be 'auto'",
    }
    for argv, message in cases.items():
        assert main(list(argv)) == 2, argv
        assert message in capsys.readouterr().err, argv


def test_run_episode_log_gives_the_oracle_the_true_terrain(small_scene: Path) -> None:
    import gymnasium as gym

    from scate_gym.cli.drive import run_episode_log

    class TerrainAgent(PurePursuitAgent):
        terrain = None

    agent = TerrainAgent()
    env = gym.make("ScaTE-OffRoad-v0", scene=str(small_scene), lidar=None)
    try:
        log = run_episode_log(env, agent, 0, max_steps=2)
        assert agent.terrain is env.unwrapped.terrain
    finally:
        env.close()
    assert len(log.rewards) == 2 and len(log.positions_m) == 3


def test_default_drive_never_imports_torch(small_scene: Path) -> None:
    import subprocess
    import sys

    scene = str(small_scene)
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from scate_gym.cli.drive import main\n"
        f"assert main(['--scene', {scene!r}, '--lidar', 'none', '--max-steps', '2']) == 0\n"
        f"assert main(['--scene', {scene!r}, '--policy', 'geometric']) == 2\n"
        "assert 'torch' not in [m for m in sys.modules if sys.modules[m] is not None]\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "needs the scate_model package and torch" in res.stderr
    assert "pip install" in res.stderr


def test_bump_fraction_on_a_hand_made_terrain() -> None:
    import numpy as np

    from scate_gym.metrics import bump_fraction
    from scate_gym.semantics import SemanticClass
    from scate_gym.terrain import Pose2D, Terrain

    cell = 0.5
    xs = np.arange(-5.0, 5.0 + cell / 2, cell)
    ys = np.arange(-2.0, 2.0 + cell / 2, cell)
    classes = np.zeros((len(ys), len(xs)), np.int8)
    classes[:, (xs >= 0.0) & (xs < 2.0)] = int(SemanticClass.BUMP)  # vertices 0 .. 1.5 m
    terrain = Terrain(
        name="bumps",
        seed=0,
        heights_m=np.zeros(classes.shape),
        classes=classes,
        cell_size_m=cell,
        x_min_m=-5.0,
        y_min_m=-2.0,
        obstacles=(),
        start=Pose2D(-4.0, 0.0),
        goal=Pose2D(4.0, 0.0),
        goal_radius_m=1.0,
    )
    # Nearest-vertex cells of the bump vertices span x in [-0.25, 1.75): 2 m of an 8 m path,
    # whether the path is one long segment or many short ones (with z, or without).
    assert bump_fraction(terrain, [[-4.0, 0.0], [4.0, 0.0]]) == pytest.approx(0.25)
    dense = np.c_[np.linspace(-4.0, 4.0, 81), np.zeros(81), np.ones(81)]
    assert bump_fraction(terrain, dense) == pytest.approx(0.25)
    assert bump_fraction(terrain, [[0.2, -1.0], [0.2, 1.0], [1.2, 1.0]]) == pytest.approx(1.0)
    assert bump_fraction(terrain, [[-4.0, 1.0], [-1.0, 1.0]]) == 0.0
    assert bump_fraction(terrain, [[0.5, 0.0], [0.5, 0.0]]) == 0.0  # zero length
    assert bump_fraction(terrain, np.zeros((0, 2))) == 0.0
    with pytest.raises(ValueError, match="shape"):
        bump_fraction(terrain, np.zeros((3, 4)))
    with pytest.raises(ValueError, match="finite"):
        bump_fraction(terrain, [[0.0, 0.0], [np.nan, 0.0]])
