"""``scate-train --jobs``: a seed's worker process that dies costs only that seed's run."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.scate_model.conftest import tiny_config_toml


def _spawned_workers(parent: int) -> list[int]:
    """Pids of the multiprocessing workers spawned by ``parent`` (Linux ``/proc``), not its
    resource tracker."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == parent and b"spawn_main" in cmdline:
            pids.append(int(stat.parent.name))
    return pids


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")
def test_a_killed_seed_worker_loses_only_its_seed(synthetic_dataset: Path, tmp_path: Path):
    """Two seeds train in two processes; one is killed with SIGKILL as soon as it runs. The
    other seed trains to its end, the command exits 1 naming the dead seed, and the same
    command then trains the missing seed and writes the checkpoint."""
    config = tmp_path / "c.toml"
    config.write_text(tiny_config_toml(steps=10))
    out, work = tmp_path / "scate.pt", tmp_path / "scate.run"
    argv = [sys.executable, "-m", "scate_model.cli.train", "--data", str(synthetic_dataset)]
    argv += ["--method", "scate", "--config", str(config), "--out", str(out)]
    argv += ["--restarts", "2", "--jobs", "2", "--threads", "2", "--quiet"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        workers = _spawned_workers(proc.pid)
        while len(workers) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
            workers = _spawned_workers(proc.pid)
        assert len(workers) == 2, "scate-train --jobs 2 started no two worker processes"
        os.kill(workers[0], signal.SIGKILL)
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, err
    found = re.findall(r"seed (\d): worker died \(signal 9, SIGKILL\) once", err)
    assert len(found) == 1, err
    assert "rerun the same command to resume" in err
    dead = int(found[0])
    alive = 1 - dead
    assert (work / f"seed{alive}" / "model.pt").is_file()
    assert not (work / f"seed{dead}" / "model.pt").exists() and not out.exists()
    again = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert out.is_file() and (work / f"seed{dead}" / "model.pt").is_file()
