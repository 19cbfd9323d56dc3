"""A non-editable install works from outside the repository: the data folders, the benchmark
suites, the shipped checkpoints and the RL policies ship in the wheel (the README's first
command needs the suites and checkpoints, the paper suite the policies)."""

from __future__ import annotations

import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

SCRIPT = """
import gymnasium as gym
import scate_gym
from scate_gym.terrain import scene_names
from scate_gym.vehicle import vehicle_names
assert "site-packages" in scate_gym.__file__, scate_gym.__file__
assert vehicle_names() == ["compact_car", "offroad_6x6", "suv"], vehicle_names()
assert "scenario_1" in scene_names() and "random" in scene_names(), scene_names()
env = gym.make("ScaTE-OffRoad-v0", scene="scenario_1", lidar="tiny")
obs, info = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
env.close()
from scate_gym.bench.suite import load_suite, suite_names
assert {"paper", "quick"} <= set(suite_names()), suite_names()
assert len(load_suite("quick").jobs()) == 24
from scate_model.learn.shipped import default_checkpoint
assert default_checkpoint("suv").is_file(), default_checkpoint("suv")
from scate_model.rl.agent import DEFAULT_POLICY_ROOT
shipped = DEFAULT_POLICY_ROOT / "rl_ppo" / "compact_car"
assert "site-packages" in str(shipped), shipped
assert (shipped / "policy.zip").is_file() and (shipped / "manifest.json").is_file(), shipped
print("OK", scate_gym.__file__)
"""


def _run(*cmd: str | Path, cwd: Path) -> str:
    done = subprocess.run(
        [str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, f"{cmd}\n{done.stdout}\n{done.stderr}"
    return done.stdout


@pytest.mark.slow
def test_wheel_installs_and_makes_the_env_outside_the_repo(tmp_path: Path) -> None:
    pytest.importorskip("hatchling", reason="the dev extra provides the build backend")
    wheels = tmp_path / "wheels"
    _run(
        sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
        "-q", "-w", wheels, REPO, cwd=tmp_path,
    )  # fmt: skip
    (wheel,) = wheels.glob("scate_gym-*.whl")
    venv = tmp_path / "venv"
    _run(sys.executable, "-m", "venv", venv, cwd=tmp_path)
    python = venv / "bin" / "python"
    _run(python, "-m", "pip", "install", "-q", "--no-deps", "--no-index", wheel, cwd=tmp_path)
    # Dependencies (numpy, pybullet, gymnasium, ...) come from the test environment; its own
    # editable install of scate_gym does not, because .pth files are not read from added paths.
    fresh_site = Path(_run(python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))",
                           cwd=tmp_path).strip())  # fmt: skip
    (fresh_site / "deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    out = _run(python, "-c", SCRIPT, cwd=tmp_path)
    last = out.strip().splitlines()[-1]
    assert last.startswith("OK")
    assert str(venv) in last
