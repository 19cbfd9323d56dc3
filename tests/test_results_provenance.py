"""The committed results name what made them: every ``benchmarks/results`` README names a commit
and the sha256 of the shipped checkpoints and policies it used, and every digest column of a
``results.csv`` matches the shipped file; ``paper/`` (made with checkpoints that no longer
ship) is marked stale by the report instead."""

from __future__ import annotations

import csv
import hashlib
import re
import shutil
from pathlib import Path

import pytest

from scate_gym.bench.digests import audit_digests
from scate_gym.bench.report import write_report
from scate_gym.bench.store import DIGEST_FIELDS

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
PACKAGE = ROOT / "scate_model"
STALE = {"paper"}
"""Folders made with checkpoints that no longer ship (kept until their suite is rerun)."""
EXPERIMENTS = {"model_strand"}
"""Folders of measured-not-shipped checkpoints: their rows name files that do not ship, and
their README lists the sha256 of each."""

FILE = re.compile(r"`(?:scate_model/)?((?:checkpoints|policies)/[\w/]+\.(?:pt|zip))`")
SHA = re.compile(r"\b[0-9a-f]{64}\b")
COMMIT = re.compile(r"`([0-9a-f]{40})`")

READMES = sorted(RESULTS.rglob("README.md"))
CSVS = sorted(RESULTS.rglob("results.csv"))


def shipped_sha(rel: str) -> str | None:
    path = PACKAGE / rel
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def _experiment(path: Path) -> str | None:
    """The :data:`EXPERIMENTS` folder ``path`` lies in, or ``None``."""
    top = path.relative_to(RESULTS).parts[0]
    return top if top in EXPERIMENTS else None


def test_results_folders_are_found() -> None:
    assert {p.parent.name for p in READMES} >= {"model", "quick", "ground_truth", "perf"}


@pytest.mark.parametrize("readme", READMES, ids=lambda p: str(p.parent.relative_to(RESULTS)))
def test_readme_names_its_commit_and_the_digests_of_the_files_it_used(readme: Path) -> None:
    text = readme.read_text()
    assert COMMIT.search(text), f"{readme}: no 40-hex commit in backticks"
    for line in text.splitlines():
        names = FILE.findall(line)
        if not names or not line.lstrip().startswith("|"):
            continue  # prose naming a path, not the digest table
        digests = SHA.findall(line)
        assert len(digests) == 1, f"{readme}: a file row without one sha256: {line}"
        current = shipped_sha(names[0])
        assert current is not None, f"{readme}: {names[0]} does not ship"
        said_not_shipped = re.search(r"\|\s*no\s*\|\s*$", line) is not None
        if said_not_shipped:
            assert digests[0] != current, f"{readme}: says not shipped, but it is: {line}"
        else:
            assert digests[0] == current, f"{readme}: {names[0]} is not the shipped file: {line}"
    if readme.parent.name in STALE:
        assert "stale" in text.lower(), f"{readme}: a stale folder that does not say so"


@pytest.mark.parametrize(
    "path",
    [p for p in CSVS if p.parent.name not in STALE and _experiment(p) is None],
    ids=lambda p: str(p.parent.relative_to(RESULTS)),
)
def test_results_csv_digests_are_the_shipped_files(path: Path) -> None:
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        assert set(DIGEST_FIELDS) <= set(reader.fieldnames or ()), f"{path}: no digest columns"
        rows = list(reader)
    audit = audit_digests(rows)
    bad = [m for m in audit.methods.values() if m.status != "current"]
    assert not bad, audit.messages()
    assert any(r["checkpoint_sha256"] or r["policy_sha256"] for r in rows)


@pytest.mark.parametrize(
    "path",
    [p for p in CSVS if _experiment(p) is not None],
    ids=lambda p: str(p.parent.relative_to(RESULTS)),
)
def test_experiment_rows_name_files_their_readme_lists(path: Path) -> None:
    readme = (RESULTS / str(_experiment(path)) / "README.md").read_text()
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    used = {r[f] for r in rows for f in DIGEST_FIELDS if r.get(f)}
    assert used, f"{path}: no row names a checkpoint or policy"
    missing = sorted(d for d in used if d not in readme)
    assert not missing, f"{path}: digests not listed in its folder's README: {missing}"


def test_report_marks_rows_made_with_another_checkpoint_stale(tmp_path: Path) -> None:
    """The committed quick run, with the compact car's learned rows re-labelled as made by a
    checkpoint that does not ship: those rows are marked stale, the others are not."""
    src = RESULTS / "quick"
    out = tmp_path / "quick"
    out.mkdir()
    shutil.copy(src / "suite.json", out / "suite.json")
    with open(src / "results.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        fields, rows = reader.fieldnames, list(reader)
    for row in rows:
        if row["vehicle"] == "compact_car" and row["checkpoint_sha256"]:
            row["checkpoint_sha256"] = "0" * 64
    with open(out / "results.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fields, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    warnings: list[str] = []
    write_report(out, plots=False, on_warning=warnings.append)
    md = (out / "summary.md").read_text()
    compact = md[md.index("## compact_car") : md.index("## offroad_6x6")]
    six = md[md.index("## offroad_6x6") : md.index("## By scene")]
    for method in ("scate", "no_classification", "no_regression"):
        assert f"| {method} (stale) |" in compact, method
        assert f"| {method} |" in six, method
    for method in ("oracle", "geometric", "pure_pursuit"):
        assert f"| {method} |" in compact, method  # read no checkpoint
    assert any(w.startswith("scate on compact_car:") and "shipped" in w for w in warnings)
