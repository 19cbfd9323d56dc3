"""A results folder of one suite: its files, columns and the store that reads and appends them.

Shared by the runner (:mod:`scate_gym.bench.runner`, which appends rows) and the report
(:mod:`scate_gym.bench.report`, which reads them); neither imports the other.

A folder holds ``suite.json`` (:data:`MANIFEST`), ``results.csv`` (:data:`RESULTS_CSV`, the
columns :data:`RESULT_FIELDS`) and ``paths/`` (:func:`path_file`). A ``results.csv`` written
before the digest columns existed (:data:`LEGACY_RESULT_FIELDS`) still loads: its rows get empty
digests ("digest unknown"), and the file is rewritten with the current columns before the
first row is appended to it.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from scate_gym import __version__
from scate_gym.bench.fields import (
    DIGEST_FIELDS,
    JOB_FIELDS,
    LEGACY_RESULT_FIELDS,
    METRIC_FIELDS,
    PRE_RECOVERY_RESULT_FIELDS,
    RECOVERY_METRIC_FIELDS,
    RESULT_FIELDS,
)
from scate_gym.io import atomic_write_bytes

if TYPE_CHECKING:
    from scate_gym.bench.suite import Suite

__all__ = [
    "DIGEST_FIELDS",
    "JOB_FIELDS",
    "LEGACY_RESULT_FIELDS",
    "MANIFEST",
    "METRIC_FIELDS",
    "PATHS_DIR",
    "PRE_RECOVERY_RESULT_FIELDS",
    "RECOVERY_METRIC_FIELDS",
    "RESULTS_CSV",
    "RESULT_FIELDS",
    "BenchError",
    "ResultsStore",
    "path_file",
    "suite_from_manifest",
]

RESULTS_CSV = "results.csv"
MANIFEST = "suite.json"
PATHS_DIR = "paths"


class BenchError(ValueError):
    """A suite cannot run as asked (bad suite, missing checkpoint, foreign output folder)."""


def path_file(out: str | Path, key: str) -> Path:
    """Where the positions of the episode ``key`` are stored under the results folder."""
    return Path(out) / PATHS_DIR / (key.replace("/", "__").replace("@", "-") + ".npy")


def _csv_text(rows: Iterable[dict[str, str]]) -> bytes:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, RESULT_FIELDS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue().encode()


class ResultsStore:
    """The results folder of one suite: ``suite.json``, ``results.csv``, ``paths/``.

    Attributes:
        legacy: ``results.csv`` has no digest columns (:data:`LEGACY_RESULT_FIELDS`); its
            rows are loaded with empty digests.

    Raises (on construction):
        BenchError: the folder holds results of another suite, or a ``results.csv`` with
            other columns than :data:`RESULT_FIELDS` or :data:`LEGACY_RESULT_FIELDS`.
    """

    def __init__(self, out: str | Path, suite: Suite) -> None:
        self.out = Path(out)
        self.suite = suite
        self.csv_path = self.out / RESULTS_CSV
        self.manifest_path = self.out / MANIFEST
        if self.out.exists() and not self.out.is_dir():
            raise BenchError(f"--out {self.out} is a file, not a folder")
        self.legacy = False
        self._old_header = False
        """``results.csv`` has an older header (:data:`LEGACY_RESULT_FIELDS` or
        :data:`PRE_RECOVERY_RESULT_FIELDS`); it gains the new columns (empty for the old rows)
        when the next row is appended."""
        self.manifest = self._manifest()
        self.rows: dict[str, dict[str, str]] = self._load_rows()

    def _manifest(self) -> dict[str, Any]:
        if self.manifest_path.is_file():
            try:
                manifest = json.loads(self.manifest_path.read_text())
            except json.JSONDecodeError as exc:
                raise BenchError(f"corrupt {self.manifest_path}: {exc}") from exc
            if manifest.get("digest") != self.suite.digest():
                raise BenchError(
                    f"{self.out} holds results of suite {manifest.get('suite', {}).get('name')!r} "
                    f"(digest {str(manifest.get('digest'))[:12]}), not of suite "
                    f"{self.suite.name!r} as given now (digest {self.suite.digest()[:12]}); "
                    "use another --out folder"
                )
            return manifest
        if self.csv_path.exists():
            raise BenchError(
                f"{self.out} has a {RESULTS_CSV} but no {MANIFEST}: not a scate-bench folder "
                "of this suite; use another --out folder"
            )
        return {
            "suite": self.suite.as_dict(),
            "digest": self.suite.digest(),
            "package_version": __version__,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "runs": [],
        }

    def _load_rows(self) -> dict[str, dict[str, str]]:
        if not self.csv_path.is_file():
            return {}
        text = self.csv_path.read_text()
        if text and not text.endswith("\n"):  # torn last line of a killed run
            text = text[: text.rfind("\n") + 1]
            atomic_write_bytes(self.csv_path, text.encode())
        reader = csv.DictReader(io.StringIO(text))
        if reader.fieldnames is not None:
            columns = tuple(reader.fieldnames)
            if columns not in (RESULT_FIELDS, LEGACY_RESULT_FIELDS, PRE_RECOVERY_RESULT_FIELDS):
                raise BenchError(
                    f"{self.csv_path} has the columns {reader.fieldnames}, this scate-bench "
                    f"writes {list(RESULT_FIELDS)} (and reads them without "
                    f"{list(DIGEST_FIELDS)}); use another --out folder"
                )
            self._old_header = columns != RESULT_FIELDS
            self.legacy = columns == LEGACY_RESULT_FIELDS
        rows = {}
        for row in reader:
            if None in row or any(v is None for v in row.values()):
                continue  # a short row: treated as not run
            rows[row["key"]] = {k: row.get(k, "") for k in RESULT_FIELDS}
        return rows

    def done(self, *, retry_errors: bool = False) -> set[str]:
        """Keys of the episodes already in ``results.csv`` (``error`` rows excluded with
        ``retry_errors``)."""
        return {k for k, r in self.rows.items() if not (retry_errors and r["outcome"] == "error")}

    def write_manifest(self) -> None:
        """Write ``suite.json`` (atomically)."""
        self.out.mkdir(parents=True, exist_ok=True)
        blob = json.dumps(self.manifest, indent=2, default=str).encode()
        atomic_write_bytes(self.manifest_path, blob)

    def _rewrite(self) -> None:
        atomic_write_bytes(self.csv_path, _csv_text(self.rows.values()))
        self.legacy = self._old_header = False

    def drop(self, keys: Iterable[str]) -> None:
        """Remove rows (``error`` rows to be retried), rewriting ``results.csv`` atomically."""
        keys = set(keys)
        if not keys:
            return
        for k in keys:
            self.rows.pop(k, None)
        self._rewrite()

    def append(self, row: dict[str, str]) -> None:
        """Append one row (the :data:`RESULT_FIELDS`) and flush it to disk."""
        self.out.mkdir(parents=True, exist_ok=True)
        if self._old_header:  # the header gains the new columns (old rows: empty)
            self._rewrite()
        new = not self.csv_path.exists() or self.csv_path.stat().st_size == 0
        with open(self.csv_path, "a", newline="") as fh:
            writer = csv.DictWriter(fh, RESULT_FIELDS, lineterminator="\n")
            if new:
                writer.writeheader()
            writer.writerow(row)
            fh.flush()
            os.fsync(fh.fileno())
        self.rows[row["key"]] = row


def suite_from_manifest(manifest: dict[str, Any], where: str = MANIFEST) -> Suite:
    """The :class:`~scate_gym.bench.suite.Suite` a results folder's ``suite.json`` records.

    Raises:
        ValueError: the manifest holds no valid suite.
    """
    from scate_gym.bench.suite import parse_suite

    if not isinstance(manifest.get("suite"), dict):
        raise ValueError(f"{where}: no suite recorded")
    return parse_suite(_toml_form(manifest["suite"]), where=where)


def _toml_form(suite: dict[str, Any]) -> dict[str, Any]:
    """The suite dict of a manifest back in the form of a suite file (for ``parse_suite``)."""
    from scate_gym.methods import METHODS

    agents = {
        name: {"agent": m["agent"], "kwargs": m["kwargs"], "description": m["description"]}
        for name, m in suite["methods"].items()
        if name not in METHODS or METHODS[name].as_dict() != {**m, "kwargs": dict(m["kwargs"])}
    }
    raw = {
        "name": suite["name"],
        "description": suite.get("description", ""),
        "vehicles": suite["vehicles"],
        "random_scenes": suite["random_scenes"],
        "methods": list(suite["methods"]),
        "seeds": suite["seeds"],
        "env": suite["env"],
        "sensor": suite["sensor"],
    }
    if suite["scenes"]:
        raw["scenes"] = suite["scenes"]
    if suite.get("max_steps") is not None:
        raw["max_steps"] = suite["max_steps"]
    if suite.get("random_seeds") is not None:
        raw["random_seeds"] = suite["random_seeds"]
    for key in ("procedural", "compare", "findings"):
        if suite.get(key) is not None:
            raw[key] = suite[key]
    if agents:
        raw["agents"] = agents
    return raw
