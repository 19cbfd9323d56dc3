"""Worker processes that outlive each other: a process that dies costs only the task it ran.

:func:`run_in_processes` runs ``fn(task)`` for each task in a small pool of spawned processes
(not forked: torch's OpenMP threads and PyBullet clients do not survive a fork) and yields
each task's :class:`TaskResult` as it finishes. Unlike a ``ProcessPoolExecutor``, which is
broken for good by one dead worker (out of memory, ``kill -9``, a crash in native code) and
fails every task in flight, each worker here has its own pipe, so a death is charged to the
one task that worker held: a fresh worker replaces it, the task runs again up to ``attempts``
times in all, and then comes back as a :class:`WorkerDeath`; the other tasks go on undisturbed.

Workers ignore SIGINT: Ctrl-C reaches the parent, whose cleanup (closing the generator, or
any exception) terminates every worker, so none lives on as an orphan.
"""

from __future__ import annotations

import multiprocessing
import signal
from collections import Counter, deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

__all__ = ["TaskResult", "WorkerDeath", "run_in_processes"]

_TIMES = {1: "once", 2: "twice"}


@dataclass(frozen=True)
class WorkerDeath:
    """The worker process of a task died on each of its ``attempts``."""

    exitcode: int | None
    """The last dead worker's exit code (negative: killed by that signal)."""
    attempts: int
    """How many workers died running the task."""

    def cause(self) -> str:
        """``"signal 9, SIGKILL"`` or ``"exit code 1"``."""
        code = self.exitcode
        if code is None:
            return "exit code unknown"
        if code < 0:
            try:
                return f"signal {-code}, {signal.Signals(-code).name}"
            except ValueError:
                return f"signal {-code}"
        return f"exit code {code}"

    def __str__(self) -> str:
        times = _TIMES.get(self.attempts, f"{self.attempts} times")
        return (
            f"worker died ({self.cause()}) {times}: out of memory, killed, or a crash in "
            "native code"
        )


@dataclass(frozen=True)
class TaskResult:
    """How task ``index`` ended: ``value`` returned, ``error`` raised, or ``death``."""

    index: int
    """Position of the task in the ``tasks`` given to :func:`run_in_processes`."""
    value: Any = None
    """What ``fn`` returned."""
    error: BaseException | None = None
    """What ``fn`` raised in its worker (re-created in this process)."""
    death: WorkerDeath | None = None
    """Set when the task's worker died on every attempt."""

    @property
    def ok(self) -> bool:
        """``fn`` returned."""
        return self.error is None and self.death is None


def _serve(conn: Connection, fn: Callable[[Any], Any]) -> None:
    """A worker's loop: receive ``(index, task)``, send back ``(index, ok, value_or_error)``;
    ``None`` or a closed pipe ends it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        index, task = message
        try:
            reply = (index, True, fn(task))
        except Exception as exc:
            reply = (index, False, exc)
        try:
            conn.send(reply)
        except (BrokenPipeError, OSError):
            return
        except Exception as exc:  # an unpicklable value or exception
            conn.send((index, False, RuntimeError(f"{type(exc).__name__}: {exc}")))


@dataclass
class _Worker:
    process: Any
    conn: Connection


def run_in_processes(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    workers: int,
    *,
    attempts: int = 2,
) -> Iterator[TaskResult]:
    """Run ``fn(task)`` for every task in up to ``workers`` spawned processes, yielding a
    :class:`TaskResult` per task in the order they finish.

    Args:
        fn: a module-level function (pickled by reference into each worker).
        tasks: picklable arguments, one per task.
        workers: processes at once (at most ``len(tasks)``); a dead one is replaced.
        attempts: runs of a task whose worker dies, in all (1: no retry), before its result
            is a :class:`WorkerDeath`.

    The environment of this process when a worker starts is the worker's. Closing the
    generator early (or an exception in the caller while it is suspended) terminates the
    workers; the results not yet yielded are lost.

    Raises:
        ValueError: ``workers`` or ``attempts`` below 1.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if attempts < 1:
        raise ValueError(f"attempts must be >= 1, got {attempts}")
    context = multiprocessing.get_context("spawn")
    size = min(workers, len(tasks))
    queue = deque(range(len(tasks)))
    tries: Counter[int] = Counter()
    idle: list[_Worker] = []
    busy: dict[int, tuple[_Worker, int]] = {}  # id(worker) -> (worker, task index)

    def start() -> _Worker:
        parent, child = context.Pipe()
        process = context.Process(target=_serve, args=(child, fn), name="scate-worker")
        process.start()
        child.close()
        return _Worker(process, parent)

    try:
        while queue or busy:
            while queue and len(busy) < size:
                fresh = not idle
                worker = idle.pop() if idle else start()
                index = queue.popleft()
                try:
                    worker.conn.send((index, tasks[index]))
                except OSError:  # the worker died before it took the task
                    worker.process.join()
                    worker.conn.close()
                    if fresh:  # one that cannot even start counts as an attempt
                        tries[index] += 1
                    if tries[index] < attempts:
                        queue.appendleft(index)
                    else:
                        yield TaskResult(
                            index, death=WorkerDeath(worker.process.exitcode, tries[index])
                        )
                    continue
                tries[index] += 1
                busy[id(worker)] = (worker, index)
            handles = [h for w, _ in busy.values() for h in (w.conn, w.process.sentinel)]
            ready = set(wait(handles))
            for key, (worker, index) in list(busy.items()):
                message = None
                if worker.conn in ready:
                    try:
                        message = worker.conn.recv()
                    except Exception:  # the pipe closed or tore as the worker died
                        message = None
                if message is not None:
                    del busy[key]
                    idle.append(worker)
                    _, ok, payload = message
                    yield (
                        TaskResult(index, value=payload) if ok else TaskResult(index, error=payload)
                    )
                elif worker.conn in ready or worker.process.sentinel in ready:
                    del busy[key]
                    worker.process.join()
                    worker.conn.close()
                    if tries[index] < attempts:
                        queue.appendleft(index)
                    else:
                        death = WorkerDeath(worker.process.exitcode, tries[index])
                        yield TaskResult(index, death=death)
    finally:
        for worker, _ in busy.values():
            worker.process.terminate()
        for worker in idle:
            try:
                worker.conn.send(None)
            except OSError:
                worker.process.terminate()
        for worker in [*idle, *(w for w, _ in busy.values())]:
            worker.process.join(timeout=10)
            if worker.process.is_alive():
                worker.process.kill()
                worker.process.join()
            worker.conn.close()
