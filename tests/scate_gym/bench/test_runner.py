"""The runner: rows, resume after an interruption, executors agree, errors are results."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from scate_gym.bench.runner import RESULT_FIELDS, BenchError, ResultsStore, path_file, run_suite
from scate_gym.bench.suite import Suite, parse_suite
from scate_gym.cli.bench import main
from tests.scate_gym.bench.helpers import SMALL_SCENE

HELPERS = "tests.scate_gym.bench.helpers"


def tiny_suite(tmp_path: Path, **change) -> Suite:
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    raw = {
        "name": "tiny",
        "vehicles": ["suv", "compact_car"],
        "scenes": [str(scene)],
        "methods": ["pure_pursuit", "wobble"],
        "agents": {"wobble": {"agent": f"{HELPERS}:SeededWobbleAgent"}},
        "seeds": 2,
        "max_steps": 40,
        "env": {"lidar": None},
    }
    return parse_suite({**raw, **change}, where="tiny")


def rows_of(out: Path) -> list[dict[str, str]]:
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return sorted(({k: v for k, v in r.items() if k != "wall_s"} for r in rows), key=str)


def test_run_writes_one_row_per_episode_with_paths(tmp_path: Path) -> None:
    suite = tiny_suite(tmp_path)
    report = run_suite(suite, tmp_path / "out", progress=False)
    assert report.episodes_run == report.episodes_total == 8
    rows = rows_of(tmp_path / "out")
    assert {r["key"] for r in rows} == {j.key for j in suite.jobs()}
    header = (tmp_path / "out" / "results.csv").read_text().splitlines()[0]
    assert header == ",".join(RESULT_FIELDS)
    pure = [r for r in rows if r["method"] == "pure_pursuit"]
    assert all(r["outcome"] == "running" and int(r["steps"]) == 40 for r in pure)
    assert all(float(r["path_length_m"]) > 5.0 for r in pure)
    # a seed changes the wobble agent's path, and the episode seed nothing for pure pursuit
    wobble = {r["key"]: r for r in rows if r["method"] == "wobble"}
    assert (
        wobble["suv/small/wobble/0"]["path_length_m"]
        != wobble["suv/small/wobble/1"]["path_length_m"]
    )
    for r in rows:
        assert path_file(tmp_path / "out", r["key"]).is_file()
    manifest = json.loads((tmp_path / "out" / "suite.json").read_text())
    assert manifest["digest"] == suite.digest() and manifest["runs"][-1]["finished"]
    again = run_suite(suite, tmp_path / "out", progress=False)
    assert again.episodes_run == 0 and again.episodes_skipped == 8


def test_interrupted_run_resumes_to_the_same_results(tmp_path: Path) -> None:
    suite = tiny_suite(tmp_path)
    run_suite(suite, tmp_path / "whole", progress=False)
    seen = []

    def stop_after_three(row: dict[str, str]) -> None:
        seen.append(row)
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_suite(suite, tmp_path / "cut", progress=False, on_row=stop_after_three)
    assert len(rows_of(tmp_path / "cut")) == 3
    with open(tmp_path / "cut" / "results.csv", "a") as fh:  # killed in the middle of a write
        fh.write("suv/small/wobble/1,suv,sm")
    assert len(ResultsStore(tmp_path / "cut", suite).rows) == 3
    report = run_suite(suite, tmp_path / "cut", progress=False)
    assert report.episodes_run == 5 and report.episodes_skipped == 3
    assert rows_of(tmp_path / "cut") == rows_of(tmp_path / "whole")
    runs = json.loads((tmp_path / "cut" / "suite.json").read_text())["runs"]
    assert [r["finished"] for r in runs] == [False, True]


@pytest.mark.slow
def test_local_workers_and_ray_give_identical_rows(tmp_path: Path) -> None:
    suite = tiny_suite(tmp_path, vehicles=["suv"])
    run_suite(suite, tmp_path / "serial", progress=False)
    run_suite(suite, tmp_path / "pool", workers=2, progress=False)
    assert rows_of(tmp_path / "pool") == rows_of(tmp_path / "serial")
    pytest.importorskip("ray")
    run_suite(suite, tmp_path / "ray", executor="ray", workers=2, progress=False)
    assert rows_of(tmp_path / "ray") == rows_of(tmp_path / "serial")


def test_crashing_agent_is_an_error_row_and_the_suite_goes_on(tmp_path: Path) -> None:
    suite = tiny_suite(
        tmp_path,
        methods=["crash", "pure_pursuit"],
        agents={"crash": {"agent": f"{HELPERS}:CrashingAgent", "kwargs": {"crash_at": 3}}},
    )
    report = run_suite(suite, tmp_path / "out", progress=False)
    assert report.errors == 4 and report.episodes_run == 8
    rows = rows_of(tmp_path / "out")
    crash = [r for r in rows if r["method"] == "crash"]
    assert all(r["outcome"] == "error" and "wheel fell off" in r["error"] for r in crash)
    assert all(r["outcome"] == "running" for r in rows if r["method"] == "pure_pursuit")
    retried = run_suite(suite, tmp_path / "out", progress=False, retry_errors=True)
    assert retried.episodes_run == 4 and len(rows_of(tmp_path / "out")) == 8
    from scate_gym.bench.report import write_report

    write_report(tmp_path / "out", plots=False)
    assert "wheel fell off" in (tmp_path / "out" / "summary.md").read_text()


def test_foreign_folder_and_unbuildable_agents_fail_before_any_episode(tmp_path: Path) -> None:
    suite = tiny_suite(tmp_path, vehicles=["suv"], methods=["pure_pursuit"], agents={})
    run_suite(suite, tmp_path / "out", progress=False)
    before = (tmp_path / "out" / "results.csv").read_text()
    other = tiny_suite(tmp_path, vehicles=["suv"], methods=["pure_pursuit"], agents={}, seeds=3)
    with pytest.raises(BenchError, match="holds results of suite 'tiny'"):
        run_suite(other, tmp_path / "out", progress=False)
    assert (tmp_path / "out" / "results.csv").read_text() == before
    broken = tiny_suite(
        tmp_path,
        methods=["pure_pursuit", "scate"],
        agents={"scate": {"kwargs": {"checkpoint": str(tmp_path / "missing.pt")}}},
    )
    with pytest.raises(BenchError, match=r"nothing was run:\n- scate on suv: .*missing.pt"):
        run_suite(broken, tmp_path / "broken", progress=False)
    assert not (tmp_path / "broken" / "results.csv").exists()


def test_cli_runs_resumes_and_reports(tmp_path: Path, capsys) -> None:
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    suite_file = tmp_path / "tiny.toml"
    suite_file.write_text(
        f'name = "tiny"\nvehicles = ["suv"]\nscenes = ["{scene}"]\n'
        'methods = ["pure_pursuit"]\nseeds = 2\nmax_steps = 30\n[env]\nlidar = "vlp16"\n'
        "[sensor]\nrange_noise_std_m = 0.05\n"
    )
    out = tmp_path / "out"
    assert main(["--suite", str(suite_file), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "2 episode(s) run, 0 already done" in printed
    assert (out / "summary.md").is_file() and (out / "paths_small.png").is_file()
    assert (out / "rates.png").is_file()
    assert "| pure_pursuit | 2 |" in (out / "summary.md").read_text()
    assert main(["--suite", str(suite_file), "--out", str(out), "--quiet"]) == 0
    assert "0 episode(s) run, 2 already done" in capsys.readouterr().out
    assert main(["--suite", "no_such_suite", "--out", str(out)]) == 2
    assert "unknown suite 'no_such_suite'" in capsys.readouterr().err
    assert main(["--suite", str(suite_file), "--out", str(out), "--methods", "oracle"]) == 2
    assert "no method 'oracle'" in capsys.readouterr().err


def test_adopt_copies_the_rows_a_revised_suite_still_runs_the_same(tmp_path: Path) -> None:
    """A revision adds a seed and changes one method's agent: the pure-pursuit rows carry
    over with their path files, the wobble rows (agent changed) do not, and running the
    revised suite then only runs what is missing, giving the rows of a fresh run."""
    old = tiny_suite(tmp_path, vehicles=["suv"])
    run_suite(old, tmp_path / "old", progress=False)
    new = tiny_suite(
        tmp_path,
        vehicles=["suv"],
        seeds=3,
        agents={"wobble": {"agent": f"{HELPERS}:CrashingAgent", "kwargs": {"crash_at": 1000}}},
    )
    assert new.digest() != old.digest()
    with pytest.raises(BenchError, match="another --out folder"):
        run_suite(new, tmp_path / "old", progress=False)
    assert main(["adopt", str(tmp_path / "old"), "--suite", "x.toml", "--out", "y"]) == 2
    from scate_gym.bench.runner import adopt_rows

    report = adopt_rows(tmp_path / "old", new, tmp_path / "new")
    assert (report.adopted, report.changed, report.absent, report.present) == (2, 2, 0, 0)
    adopted = rows_of(tmp_path / "new")
    assert [r["key"] for r in adopted] == ["suv/small/pure_pursuit/0", "suv/small/pure_pursuit/1"]
    assert all(path_file(tmp_path / "new", r["key"]).is_file() for r in adopted)
    runs = json.loads((tmp_path / "new" / "suite.json").read_text())["runs"]
    assert runs[0]["episodes_adopted"] == 2 and runs[0]["source_digest"] == old.digest()
    again = adopt_rows(tmp_path / "old", new, tmp_path / "new")
    assert (again.adopted, again.present) == (0, 2)
    finished = run_suite(new, tmp_path / "new", progress=False)
    assert finished.episodes_run == 4 and finished.episodes_skipped == 2
    run_suite(new, tmp_path / "fresh", progress=False)
    assert rows_of(tmp_path / "new") == rows_of(tmp_path / "fresh")


def test_procedural_tier_runs_each_terrain_of_its_scene(tmp_path: Path) -> None:
    import numpy as np

    from tests.scate_gym.collect.scenes import write_small_random_scene

    scene = write_small_random_scene(tmp_path)
    suite = tiny_suite(
        tmp_path,
        vehicles=["suv"],
        methods=["pure_pursuit"],
        agents={},
        seeds=1,
        max_steps=5,
        procedural=[{"scene": str(scene), "count": 2}],
    )
    tier = [j for j in suite.jobs() if j.terrain_seed is not None]
    run_suite(suite, tmp_path / "out", jobs=tier, progress=False)
    rows = rows_of(tmp_path / "out")
    assert [(r["key"], r["scene"], r["terrain_seed"]) for r in rows] == [
        ("suv/small_random@100/pure_pursuit/0", "small_random", "100"),
        ("suv/small_random@101/pure_pursuit/0", "small_random", "101"),
    ]
    assert all(r["outcome"] != "error" for r in rows), rows
    # each terrain is its own layout: the start poses differ
    starts = [np.load(path_file(tmp_path / "out", r["key"]))[0] for r in rows]
    assert not np.allclose(starts[0][:2], starts[1][:2])


def test_a_changed_scene_file_is_refused_until_its_rows_are_dropped(tmp_path: Path, capsys) -> None:
    """Rows name their scene, not its content: after the scene TOML changes, a resumed run
    must not add rows of the new scene beside those of the old one. It is refused, naming
    the scene and the drop command; ``drop`` removes the rows and paths, and the rerun makes
    them with the current file, as a fresh folder would."""
    suite = tiny_suite(
        tmp_path, vehicles=["suv"], methods=["pure_pursuit"], agents={}, max_steps=30
    )
    out = tmp_path / "out"
    run_suite(suite, out, progress=False)
    inputs = json.loads((out / "suite.json").read_text())["inputs"]
    assert set(inputs["scenes"]) == {"small"} and set(inputs["vehicles"]) == {"suv"}
    before = rows_of(out)
    (tmp_path / "small.toml").write_text(
        SMALL_SCENE.replace("goal = [6.0, 0.0]", "goal = [8.0, 3.0]")
    )
    with pytest.raises(
        BenchError, match=r"(?s)scene 'small': 2 row\(s\).*scate-bench drop .* --scenes small"
    ):
        run_suite(suite, out, progress=False)
    assert rows_of(out) == before  # nothing written
    assert main(["drop", str(out), "--scenes", "nowhere"]) == 2
    assert "not in suite" in capsys.readouterr().err
    assert main(["drop", str(out)]) == 2
    assert main(["drop", str(out), "--scenes", "small", "--no-plots"]) == 0
    assert "dropped 2 row(s)" in capsys.readouterr().out
    assert not rows_of(out) and not list((out / "paths").glob("*.npy"))
    manifest = json.loads((out / "suite.json").read_text())
    assert manifest["runs"][-1]["dropped"] == 2 and manifest["inputs"]["scenes"] == {}
    report = run_suite(suite, out, progress=False)
    assert report.episodes_run == 2
    run_suite(suite, tmp_path / "fresh", progress=False)
    assert rows_of(out) == rows_of(tmp_path / "fresh") != before


def test_drop_keeps_the_rows_that_miss_a_filter(tmp_path: Path) -> None:
    from scate_gym.bench.runner import drop_rows

    suite = tiny_suite(tmp_path, max_steps=10, seeds=1)
    run_suite(suite, tmp_path / "out", progress=False)
    report = drop_rows(tmp_path / "out", vehicles=["suv"], methods=["wobble"])
    assert (report.dropped, report.kept) == (1, 3)
    keys = {r["key"] for r in rows_of(tmp_path / "out")}
    assert keys == {
        "suv/small/pure_pursuit/0",
        "compact_car/small/pure_pursuit/0",
        "compact_car/small/wobble/0",
    }
    assert not path_file(tmp_path / "out", "suv/small/wobble/0").exists()
    assert run_suite(suite, tmp_path / "out", progress=False).episodes_run == 1


def test_adopt_leaves_the_rows_of_a_changed_scene_file(tmp_path: Path) -> None:
    from scate_gym.bench.runner import adopt_rows

    old = tiny_suite(tmp_path, vehicles=["suv"], methods=["pure_pursuit"], agents={}, max_steps=10)
    run_suite(old, tmp_path / "old", progress=False)
    new = tiny_suite(
        tmp_path, vehicles=["suv"], methods=["pure_pursuit"], agents={}, max_steps=10, seeds=3
    )
    (tmp_path / "small.toml").write_text(
        SMALL_SCENE.replace("amplitude_m = 0.02", "amplitude_m = 0.05")
    )
    report = adopt_rows(tmp_path / "old", new, tmp_path / "new")
    assert (report.adopted, report.changed) == (0, 2)


def test_changed_inputs_counts_rows_of_changed_files_only() -> None:
    from scate_gym.bench.inputs import changed_inputs

    recorded = {"scenes": {"a": "1", "b": "2"}, "vehicles": {"suv": "9"}}
    current = {"scenes": {"a": "1", "b": "3", "c": "4"}, "vehicles": {"suv": "8"}}
    rows = [{"scene": "b", "vehicle": "suv"}, {"scene": "a", "vehicle": "suv"}]
    changes = changed_inputs(recorded, current, rows)
    assert [(c.kind, c.name, c.rows) for c in changes] == [
        ("scenes", "b", 1),
        ("vehicles", "suv", 2),
    ]
    assert changed_inputs(None, current, rows) == []
    assert changed_inputs(recorded, current, [{"scene": "c", "vehicle": "x"}]) == []
