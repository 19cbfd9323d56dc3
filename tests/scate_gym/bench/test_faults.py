"""Faults: a benchmark worker process that dies costs its episode, never the run or the other
rows (the worker pool itself: tests/scate_gym/test_workers.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from scate_gym.bench.runner import run_suite
from scate_gym.bench.suite import Suite, load_suite
from scate_gym.cli.bench import main
from tests.scate_gym.bench.helpers import SMALL_SCENE
from tests.scate_gym.bench.test_runner import HELPERS, rows_of, tiny_suite


def _kill_suite(tmp_path: Path, marker_dir: Path) -> Suite:
    kwargs = {"kill_seed": 1, "kill_at": 5, "marker_dir": str(marker_dir)}
    return tiny_suite(
        tmp_path,
        vehicles=["suv"],
        methods=["kill", "wobble"],
        agents={
            "kill": {"agent": f"{HELPERS}:KillingAgent", "kwargs": kwargs},
            "wobble": {"agent": f"{HELPERS}:SeededWobbleAgent"},
        },
    )


@pytest.mark.slow
def test_a_worker_killed_once_mid_episode_leaves_every_row_as_undisturbed(
    tmp_path: Path,
) -> None:
    """The episode ``suv/small/kill/1`` kills its worker with SIGKILL at its fifth step, the
    first time only: the run completes and every row, that episode's included, equals the
    row of a run where nothing was killed (its marker file already there)."""
    markers = tmp_path / "markers"
    markers.mkdir()
    suite = _kill_suite(tmp_path, markers)
    report = run_suite(suite, tmp_path / "killed", workers=2, progress=False)
    assert (markers / "killed_1").is_file()  # the kill did happen
    assert report.episodes_run == 4 and report.errors == 0
    run_suite(suite, tmp_path / "calm", workers=2, progress=False)  # the marker stops it
    killed = rows_of(tmp_path / "killed")
    assert killed == rows_of(tmp_path / "calm")
    assert all(r["outcome"] != "error" and int(r["steps"]) == 40 for r in killed)


@pytest.mark.slow
def test_a_worker_killed_every_time_gives_one_error_row_and_the_suite_goes_on(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The CLI finishes the suite (exit 0, as for any error row), the dead episode's row names
    the signal, and the other three rows equal those of a run without the killer."""
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    suite_file = tmp_path / "kill.toml"
    suite_file.write_text(
        f'name = "tiny"\nvehicles = ["suv"]\nscenes = ["{scene}"]\n'
        'methods = ["kill", "wobble"]\nseeds = 2\nmax_steps = 40\n[env]\nlidar = "tiny"\n'
        f'[agents.kill]\nagent = "{HELPERS}:KillingAgent"\n'
        "kwargs = { kill_seed = 1, kill_at = 5 }\n"
        f'[agents.wobble]\nagent = "{HELPERS}:SeededWobbleAgent"\n'
    )
    out = tmp_path / "out"
    argv = ["--suite", str(suite_file), "--out", str(out), "--workers", "2"]
    assert main([*argv, "--quiet", "--no-plots"]) == 0
    assert "4 episode(s) run, 0 already done, 1 error(s)" in capsys.readouterr().out
    rows = {r["key"]: r for r in rows_of(out)}
    dead = rows.pop("suv/small/kill/1")
    assert dead["outcome"] == "error" and dead["success"] == "False"
    assert dead["error"].startswith("worker died (signal 9, SIGKILL) twice")
    suite = load_suite(suite_file)
    others = [j for j in suite.jobs() if j.key != "suv/small/kill/1"]
    run_suite(suite, tmp_path / "calm", jobs=others, workers=1, progress=False)
    assert rows == {r["key"]: r for r in rows_of(tmp_path / "calm")}
    assert "worker died" in (out / "summary.md").read_text()
