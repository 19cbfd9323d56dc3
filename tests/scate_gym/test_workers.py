"""The worker pool: a process that dies costs only its task; retries; errors come back."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from pathlib import Path

import pytest

from scate_gym.workers import WorkerDeath, run_in_processes


def _die_on_two(task: tuple[int, str | None]) -> int:
    """Square ``n``; task 2 kills its worker (once when ``marker`` names a file to create,
    else every time); task 3 raises."""
    n, marker = task
    if n == 2 and (marker is None or not Path(marker).exists()):
        if marker is not None:
            Path(marker).write_text("")
        os.kill(os.getpid(), signal.SIGKILL)
    if n == 3:
        raise ValueError("three is not allowed")
    return n * n


def test_a_dead_worker_costs_only_its_task(tmp_path: Path) -> None:
    tasks = [(n, None) for n in range(5)]
    results = {r.index: r for r in run_in_processes(_die_on_two, tasks, 2, attempts=2)}
    assert sorted(results) == [0, 1, 2, 3, 4]
    assert {i: r.value for i, r in results.items() if r.ok} == {0: 0, 1: 1, 4: 16}
    assert results[2].death == WorkerDeath(-signal.SIGKILL, 2)
    assert str(results[2].death).startswith("worker died (signal 9, SIGKILL) twice")
    assert isinstance(results[3].error, ValueError) and results[3].death is None
    # a death the retry survives is no death; attempts=1 reports the first one
    marker = str(tmp_path / "marker")
    retried = {r.index: r for r in run_in_processes(_die_on_two, [(2, marker)], 2)}
    assert retried[0].ok and retried[0].value == 4
    (tmp_path / "marker").unlink()
    once = list(run_in_processes(_die_on_two, [(2, marker), (1, None)], 2, attempts=1))
    assert {r.index: r.death for r in once} == {0: WorkerDeath(-signal.SIGKILL, 1), 1: None}
    with pytest.raises(ValueError, match="attempts must be >= 1"):
        next(run_in_processes(_die_on_two, tasks, 2, attempts=0))


def _sleep(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def test_closing_early_ends_every_worker() -> None:
    """An interrupted caller (the generator closed while tasks run) leaves no process."""
    results = run_in_processes(_sleep, [0.0, 60.0, 60.0], 2)
    first = next(results)
    assert first.ok and first.value == 0.0
    results.close()
    assert multiprocessing.active_children() == []
