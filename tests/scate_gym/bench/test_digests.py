"""Provenance of benchmark rows: digest columns, old ``results.csv`` files, stale and mixed
digests in the report, the Wilson bound at rate 1, and the report/runner module boundary."""

from __future__ import annotations

import ast
import csv
import hashlib
import json
from pathlib import Path

import pytest

from scate_gym.bench import digests as digests_mod
from scate_gym.bench import report as report_mod
from scate_gym.bench.digests import agent_digests, audit_digests, shipped_checkpoint
from scate_gym.bench.report import MixedDigestsError, wilson_interval, write_report
from scate_gym.bench.runner import run_suite
from scate_gym.bench.store import LEGACY_RESULT_FIELDS, RESULT_FIELDS, ResultsStore
from scate_gym.bench.suite import Suite, parse_suite
from scate_gym.cli.bench import main
from tests.scate_gym.bench.helpers import SMALL_SCENE

HELPERS = "tests.scate_gym.bench.helpers"


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def suite_of(tmp_path: Path, methods: list[str], **change) -> Suite:
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    raw = {
        "name": "tiny",
        "vehicles": ["suv"],
        "scenes": [str(scene)],
        "methods": methods,
        "seeds": 2,
        "max_steps": 5,
        "env": {"lidar": None},
        **change,
    }
    return parse_suite(raw, where="tiny")


def fake_row(key: str, method: str, outcome: str = "success", **cols: str) -> dict[str, str]:
    vehicle, scene, _, seed = key.split("/")
    r = dict.fromkeys(RESULT_FIELDS, "")
    r.update(key=key, vehicle=vehicle, scene=scene, method=method, seed=seed, outcome=outcome)
    r.update(success=str(outcome == "success"), path_length_m="50.0", time_s="10.0", **cols)
    return r


def folder_with(tmp_path: Path, suite: Suite, rows: list[dict[str, str]]) -> Path:
    out = tmp_path / "out"
    store = ResultsStore(out, suite)
    store.write_manifest()
    for r in rows:
        store.append(r)
    return out


# --------------------------------------------------------------------------- Wilson bound
def test_wilson_interval_holds_the_rate_at_both_ends() -> None:
    assert wilson_interval(4, 4)[1] == 1.0
    assert wilson_interval(0, 4)[0] == 0.0
    for n in range(1, 41):
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0, (k, n, lo, hi)


def test_all_success_method_gets_its_rate_chart(tmp_path: Path) -> None:
    suite = suite_of(tmp_path, ["pure_pursuit"])
    rows = [fake_row(f"suv/small/pure_pursuit/{s}", "pure_pursuit") for s in range(4)]
    out = folder_with(tmp_path, suite, rows)
    warnings: list[str] = []
    written = write_report(out, on_warning=warnings.append)
    assert out / "rates.png" in written and (out / "rates.png").stat().st_size > 0
    assert warnings == []


def test_a_failing_chart_keeps_the_tables(tmp_path: Path, monkeypatch) -> None:
    suite = suite_of(tmp_path, ["pure_pursuit"])
    out = folder_with(tmp_path, suite, [fake_row("suv/small/pure_pursuit/0", "pure_pursuit")])

    def broken(*args, **kwargs):
        raise ValueError("'yerr' must not contain negative values")

    monkeypatch.setattr(report_mod, "rates_png", broken)
    warnings: list[str] = []
    written = write_report(out, on_warning=warnings.append)
    assert (out / "summary.md").is_file() and (out / "summary.json").is_file()
    assert out / "rates.png" not in written
    assert any("rates.png not written" in w and "yerr" in w for w in warnings)


# --------------------------------------------------------------------------- digest columns
def test_rows_carry_the_digests_of_the_files_the_agent_read(tmp_path: Path) -> None:
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"weights")
    policy = tmp_path / "policy"
    policy.mkdir()
    (policy / "policy.zip").write_bytes(b"policy")
    suite = suite_of(
        tmp_path,
        ["reader", "pure_pursuit"],
        seeds=1,
        agents={
            "reader": {
                "agent": f"{HELPERS}:FileReadingAgent",
                "kwargs": {"checkpoint": str(ckpt), "policy_dir": str(policy)},
            }
        },
    )
    run_suite(suite, tmp_path / "out", progress=False)
    with open(tmp_path / "out" / "results.csv", newline="") as fh:
        rows = {r["method"]: r for r in csv.DictReader(fh)}
    assert rows["reader"]["checkpoint_sha256"] == sha(ckpt)
    assert rows["reader"]["policy_sha256"] == sha(policy / "policy.zip")
    assert rows["pure_pursuit"]["checkpoint_sha256"] == rows["pure_pursuit"]["policy_sha256"] == ""


def test_the_report_names_every_command_that_ran_episodes(tmp_path: Path) -> None:
    suite = suite_of(tmp_path, ["pure_pursuit"])
    out = tmp_path / "out"
    first = "scate-bench --suite tiny --seeds 1"
    run_suite(suite, out, jobs=suite.select(seeds=1), progress=False, command=first)
    run_suite(suite, out, jobs=suite.select(seeds=1), progress=False, command="ran nothing")
    run_suite(suite, out, progress=False, command="scate-bench --suite tiny")
    write_report(out, plots=False)  # as `scate-bench report DIR`: no command given
    made = [line for line in (out / "summary.md").read_text().splitlines() if "Made by" in line]
    assert made == [
        "Made by `scate-bench --suite tiny --seeds 1`, then `scate-bench --suite tiny` with "
        f"scate-gym {json.loads((out / 'suite.json').read_text())['package_version']}."
    ]


def test_agent_digests_read_the_rl_agent_and_its_channels(tmp_path: Path) -> None:
    class Hook:
        checkpoint = tmp_path / "scate.pt"

    class Encoder:
        extra_channels = Hook()

    class RL:
        encoder = Encoder()
        policy_dir = tmp_path / "rl"

    Hook.checkpoint.write_bytes(b"scate")
    (tmp_path / "rl" / "checkpoints").mkdir(parents=True)
    (tmp_path / "rl" / "checkpoints" / "last.zip").write_bytes(b"unfinished")
    got = agent_digests(RL())
    assert got["checkpoint_sha256"] == sha(Hook.checkpoint)
    assert got["policy_sha256"] == sha(tmp_path / "rl" / "checkpoints" / "last.zip")
    assert agent_digests(object()) == {"checkpoint_sha256": "", "policy_sha256": ""}
    fallback = agent_digests(object(), {"checkpoint": Hook.checkpoint, "policy": None})
    assert fallback["checkpoint_sha256"] == sha(Hook.checkpoint)


def test_old_results_csv_loads_resumes_and_reports_digest_unknown(tmp_path: Path) -> None:
    suite = suite_of(tmp_path, ["scate", "pure_pursuit"], seeds=1)
    out = tmp_path / "out"
    store = ResultsStore(out, suite)
    store.write_manifest()
    old = fake_row("suv/small/scate/0", "scate")
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, LEGACY_RESULT_FIELDS, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        w.writerow(old)
    store = ResultsStore(out, suite)
    assert store.legacy and store.rows["suv/small/scate/0"]["checkpoint_sha256"] == ""
    write_report(out, plots=False)
    md = (out / "summary.md").read_text()
    assert "| scate (digest unknown) | 1 |" in md
    summary = json.loads((out / "summary.json").read_text())
    assert summary["digests"]["suv/scate"]["status"] == "unknown"
    # resuming appends under the new header, the old row kept
    store.append(fake_row("suv/small/pure_pursuit/0", "pure_pursuit"))
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0] == ",".join(RESULT_FIELDS) and len(lines) == 3
    assert set(ResultsStore(out, suite).rows) == {"suv/small/scate/0", "suv/small/pure_pursuit/0"}


def test_results_csv_without_recovery_columns_gains_them_on_append(tmp_path: Path) -> None:
    from scate_gym.bench.store import PRE_RECOVERY_RESULT_FIELDS

    suite = suite_of(tmp_path, ["scate", "pure_pursuit"], seeds=1)
    out = tmp_path / "out"
    ResultsStore(out, suite).write_manifest()
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(
            fh, PRE_RECOVERY_RESULT_FIELDS, extrasaction="ignore", lineterminator="\n"
        )
        w.writeheader()
        w.writerow(fake_row("suv/small/scate/0", "scate"))
    store = ResultsStore(out, suite)
    assert not store.legacy and store.rows["suv/small/scate/0"]["recovery_stalls"] == ""
    store.append(fake_row("suv/small/pure_pursuit/0", "pure_pursuit"))
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0] == ",".join(RESULT_FIELDS) and len(lines) == 3


@pytest.fixture()
def shipped_scate(tmp_path: Path, monkeypatch) -> Path:
    """A stand-in ``scate_model`` folder with a shipped suv ScaTE checkpoint."""
    root = tmp_path / "scate_model"
    (root / "checkpoints" / "suv").mkdir(parents=True)
    (root / "checkpoints" / "suv" / "scate.pt").write_bytes(b"shipped")
    monkeypatch.setattr(digests_mod, "scate_model_dir", lambda: root)
    return root / "checkpoints" / "suv" / "scate.pt"


def test_report_marks_stale_and_refuses_mixed_digests(tmp_path: Path, shipped_scate, capsys):
    assert shipped_checkpoint("suv", "scate") == shipped_scate
    now, old, older = sha(shipped_scate), "a" * 64, "b" * 64
    suite = suite_of(tmp_path, ["scate", "svdd"])
    rows = [
        fake_row("suv/small/scate/0", "scate", checkpoint_sha256=old),
        fake_row("suv/small/scate/1", "scate", checkpoint_sha256=old),
        fake_row("suv/small/svdd/0", "svdd", checkpoint_sha256=old),
        fake_row("suv/small/svdd/1", "svdd", checkpoint_sha256=older),
    ]
    audit = audit_digests(rows, suite.as_dict()["methods"])
    assert audit.methods[("suv", "scate")].status == "stale"
    assert audit.methods[("suv", "svdd")].status == "mixed"
    assert audit.row_status["suv/small/scate/0"] == "stale"
    out = folder_with(tmp_path, suite, rows)
    with pytest.raises(MixedDigestsError, match="svdd on suv"):
        write_report(out, plots=False)
    assert not (out / "summary.md").exists()
    assert main(["report", str(out), "--no-plots"]) == 2
    assert "--allow-mixed-digests" in capsys.readouterr().err
    assert main(["report", str(out), "--no-plots", "--allow-mixed-digests"]) == 0
    err = capsys.readouterr().err
    assert "warning: scate on suv: 2 of 2 rows made with a file other than the shipped" in err
    md = (out / "summary.md").read_text()
    assert "| scate (stale) | 2 |" in md and "| svdd (mixed digests) | 2 |" in md
    assert f"checkpoint `{now[:12]}`" in md
    summary = json.loads((out / "summary.json").read_text())
    assert summary["by_vehicle_method"]["suv/scate"]["provenance"] == "stale"
    assert "suv/small/scate/0" in summary["stale_rows"]


def test_rows_of_the_shipped_file_are_current(tmp_path: Path, shipped_scate) -> None:
    suite = suite_of(tmp_path, ["scate"])
    rows = [
        fake_row(f"suv/small/scate/{s}", "scate", checkpoint_sha256=sha(shipped_scate))
        for s in range(2)
    ]
    out = folder_with(tmp_path, suite, rows)
    warnings: list[str] = []
    write_report(out, plots=False, on_warning=warnings.append)
    assert warnings == []
    md = (out / "summary.md").read_text()
    assert "| scate | 2 |" in md and "| suv | scate | 2 | " in md
    # the file is retrained: the same rows are now stale
    shipped_scate.write_bytes(b"retrained")
    write_report(out, plots=False, on_warning=warnings.append)
    assert "| scate (stale) | 2 |" in (out / "summary.md").read_text()
    assert len(warnings) == 1


# --------------------------------------------------------------------------- module boundary
def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def test_report_and_runner_do_not_import_each_other() -> None:
    bench = Path(report_mod.__file__).parent
    assert "scate_gym.bench.runner" not in _imports(bench / "report.py")
    assert "scate_gym.bench.report" not in _imports(bench / "runner.py")
    for name in ("store.py", "digests.py"):
        assert not {"scate_gym.bench.runner", "scate_gym.bench.report"} & _imports(bench / name)
