"""scate_gym.provenance: the run header and file digests."""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

import pytest

import scate_gym
from scate_gym.provenance import git_commit, package_version, run_header, sha256_file

ROOT = Path(__file__).resolve().parents[2]


def test_sha256_file_reads_in_chunks_and_matches_hashlib(tmp_path: Path) -> None:
    data = bytes(range(256)) * 1000
    path = tmp_path / "blob.bin"
    path.write_bytes(data)
    assert sha256_file(path, chunk_bytes=1000) == hashlib.sha256(data).hexdigest()


def test_run_header_names_command_versions_commit_and_machine(monkeypatch) -> None:
    monkeypatch.setattr("sys.argv", ["scate-train", "--ignored"])
    header = run_header(["--data", "d"], packages=("numpy", "not-a-distribution"))
    assert header["command"] == ["scate-train", "--data", "d"]
    assert header["package_version"] == scate_gym.__version__
    versions = header["versions"]
    assert versions["numpy"] == package_version("numpy") and versions["numpy"]
    assert versions["not_a_distribution"] is None and versions["python"]
    assert header["machine"]["cpu_count"] >= 1
    assert "machine" not in run_header([], machine=False)
    json.dumps(header)  # every manifest stores it as JSON


def test_git_commit_is_this_checkouts_head_and_none_outside_one(tmp_path: Path) -> None:
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=False
    )
    if head.returncode != 0:
        pytest.skip("not a git checkout (an installed sdist)")
    commit = git_commit(ROOT / "scate_gym" / "io.py")
    assert commit is not None and commit.removesuffix("-dirty") == head.stdout.strip()
    assert git_commit(tmp_path) is None
