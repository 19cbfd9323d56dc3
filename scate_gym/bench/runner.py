"""The benchmark engine: run a suite's episodes as independent jobs, append results as they end.

``run_suite(suite, out)`` writes into the folder ``out``:

- ``suite.json``: the suite (its content and sha256), the package version, the sha256 of each
  scene and vehicle TOML (``inputs``, :mod:`scate_gym.bench.inputs`), and one record per
  invocation (executor, workers, episodes run, wall time; a :func:`drop_rows` too). A folder
  holding another suite, or rows made with another version of a scene or vehicle file, is
  refused before anything runs.
- ``results.csv``: one row per episode (:data:`RESULT_FIELDS`), appended and flushed to disk
  as each episode ends, with the sha256 of the checkpoint and policy file its agent read
  (:mod:`scate_gym.bench.digests`). A rerun skips the episodes already in it, so an
  interrupted run loses at most the episodes in flight; a torn last line (killed mid-write) is
  dropped on reopen. The folder's files and columns are :mod:`scate_gym.bench.store`'s.
- ``paths/<vehicle>__<scene>__<method>__<seed>.npy``: the episode's ``(N, 3)`` float32 world
  positions [m], for the path plots.

Each job builds its own env and agent from nothing but the job, so an episode's row depends
only on (suite, job): the same whichever worker or executor ran it, in any order. Torch and
numba are pinned to ``threads`` threads per job for the same reason (reductions split over a
different thread count round differently). ``wall_s`` is the one column that differs between
runs.

Executors: ``local`` (``workers`` processes, spawned; 1 runs in this process) and ``ray``
(``ray.init(address)``; extra ``dist``; every node needs this package installed). An agent or
env that raises inside an episode gives a row with outcome ``error`` and the message, and the
suite goes on. A worker process that dies (out of memory, ``kill -9``, a crash in native code)
costs only its episode: both executors replace it and run the episode once more in a fresh
worker, and a second death gives an ``error`` row naming the cause (``worker died (signal 9,
SIGKILL) twice: ...``); the episodes of the other workers are not disturbed. With one local
worker the episodes run in this process, so a crash there ends the run (rerun to resume).
"""

from __future__ import annotations

import io
import json
import math
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from scate_gym import __version__
from scate_gym.bench.digests import agent_digests, expected_files
from scate_gym.bench.inputs import changed_inputs, input_digests
from scate_gym.bench.store import (
    DIGEST_FIELDS,
    MANIFEST,
    RESULT_FIELDS,
    RESULTS_CSV,
    BenchError,
    ResultsStore,
    path_file,
    suite_from_manifest,
)
from scate_gym.bench.suite import Job, Suite
from scate_gym.io import atomic_write_bytes
from scate_gym.progress import progress_bar

__all__ = [
    "EXECUTORS",
    "RESULT_FIELDS",
    "AdoptReport",
    "BenchError",
    "ResultsStore",
    "RunReport",
    "adopt_rows",
    "execute",
    "path_file",
    "payload_for",
    "preflight",
    "run_job",
    "run_suite",
]

EXECUTORS = ("local", "ray")


# --------------------------------------------------------------------------- one episode
def _pin_threads(threads: int) -> None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)
    if "numba" in sys.modules:
        numba = sys.modules["numba"]
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))


def _format(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def _job_row(job: Job) -> dict[str, Any]:
    return {"key": job.key, **asdict(job), "scene": job.scene_id}


def _digests(agent: Any, payload: dict[str, Any], job: Job) -> dict[str, str]:
    """The digest columns of an episode of ``agent``: from the agent, else from the shipped
    files the registered method reads (:func:`scate_gym.bench.digests.agent_digests`)."""
    record = {"agent": payload["agent"], "kwargs": dict(payload.get("agent_kwargs", {}))}
    expected = expected_files(job.method, job.vehicle, record)
    fallback = {
        "checkpoint": expected["checkpoint_sha256"],
        "policy": expected["policy_sha256"],
    }
    return agent_digests(agent, fallback)


def _digests_of(row: dict[str, Any]) -> dict[str, Any]:
    return {k: row[k] for k in DIGEST_FIELDS if k in row}


def run_job(payload: dict[str, Any]) -> dict[str, str]:
    """Run one episode; the row of ``results.csv`` (every value a string).

    ``payload``: ``job`` (the :class:`Job` fields), ``env`` (``gym.make`` keywords),
    ``agent`` / ``agent_kwargs`` (the method), ``max_steps``, ``threads``, and ``out`` (the
    results folder, for the path file). Never raises for a failing agent or env: the row then
    has outcome ``error`` and the message.
    """
    import gymnasium as gym

    import scate_gym  # noqa: F401 - registers the env in a fresh worker
    from scate_gym.episode import load_agent, run_episode_log
    from scate_gym.metrics import bump_fraction, summarize
    from scate_gym.vehicle import load_vehicle

    job = Job(**payload["job"])
    threads = int(payload.get("threads", 1))
    row: dict[str, Any] = _job_row(job)
    t0 = time.perf_counter()
    env = None
    torch_threads = sys.modules["torch"].get_num_threads() if "torch" in sys.modules else None
    try:
        _pin_threads(threads)
        vehicle = load_vehicle(job.vehicle)
        agent = load_agent(
            payload["agent"], vehicle, seed=job.seed, **dict(payload.get("agent_kwargs", {}))
        )
        row.update(_digests(agent, payload, job))
        env = gym.make("ScaTE-OffRoad-v0", **payload["env"])
        _pin_threads(threads)  # the agent or env may have imported torch/numba just now
        options = None if job.terrain_seed is None else {"terrain_seed": job.terrain_seed}
        log = run_episode_log(
            env, agent, job.seed, max_steps=payload.get("max_steps"), options=options
        )
        metrics = summarize(log)
        positions = np.asarray(log.positions_m, dtype=np.float64)
        row.update(metrics.as_dict())
        row["bump_fraction"] = bump_fraction(env.unwrapped.terrain, positions)
        out = payload.get("out")
        if out:
            buf = io.BytesIO()
            np.save(buf, positions.astype(np.float32))
            atomic_write_bytes(path_file(out, job.key), buf.getvalue())
        row["error"] = ""
    except Exception as exc:  # an episode's failure is a result, not the suite's end
        last = traceback.extract_tb(exc.__traceback__)[-1:]
        where = f" at {Path(last[0].filename).name}:{last[0].lineno}" if last else ""
        message = f"{type(exc).__name__}: {exc}{where}".replace("\n", " ").replace("\r", " ")
        row = {**_job_row(job), **_digests_of(row), "outcome": "error", "success": False}
        row["error"] = message[:1000]
    finally:
        if env is not None:
            env.close()
        if torch_threads is not None:
            sys.modules["torch"].set_num_threads(torch_threads)
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    return {k: _format(row.get(k)) for k in RESULT_FIELDS}


# --------------------------------------------------------------------------- executors
def _died_row(payload: dict[str, Any], cause: str) -> dict[str, str]:
    """The ``error`` row of an episode whose worker died: the job, the digests of the files
    its method names (the agent was never seen), and ``cause``."""
    job = Job(**payload["job"])
    kwargs = dict(payload.get("agent_kwargs", {}))
    named = SimpleNamespace(
        checkpoint=kwargs.get("checkpoint"), policy_dir=kwargs.get("policy_dir")
    )
    row = {**_job_row(job), **_digests(named, payload, job)}
    row.update(outcome="error", success=False, error=cause[:1000])
    return {k: _format(row.get(k)) for k in RESULT_FIELDS}


def _local(payloads: list[dict[str, Any]], workers: int) -> Iterator[dict[str, str]]:
    """``workers`` spawned processes (:func:`scate_gym.workers.run_in_processes`): a worker
    that dies is replaced and its episode run once more in a fresh one, then recorded as an
    ``error`` row naming the cause. ``workers == 1`` runs in this process."""
    if workers == 1:
        for p in payloads:
            yield run_job(p)
        return
    from scate_gym.workers import run_in_processes

    saved = {v: os.environ.get(v) for v in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")}
    threads = str(payloads[0].get("threads", 1)) if payloads else "1"
    os.environ["OMP_NUM_THREADS"] = threads
    os.environ["NUMBA_NUM_THREADS"] = threads  # a worker's numba pool: no oversubscription
    try:
        for result in run_in_processes(run_job, payloads, workers, attempts=2):
            if result.death is not None:
                yield _died_row(payloads[result.index], str(result.death))
            elif result.error is not None:  # run_job returns rows; this is a bug, not a row
                raise result.error
            else:
                yield result.value
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


def _ray(
    payloads: list[dict[str, Any]], workers: int, address: str | None
) -> Iterator[dict[str, str]]:
    try:
        import ray
        from ray.exceptions import RayError, RayTaskError
    except ImportError as exc:
        raise BenchError(
            "--executor ray needs Ray: pip install -c constraints.txt 'scate-gym[dist]'"
        ) from exc
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kwargs["address"] = address
        else:
            kwargs["num_cpus"] = workers
        ray.init(**kwargs)
    try:
        # a worker that dies is replaced and the episode retried once; run_job never raises
        task = ray.remote(num_cpus=1, max_retries=1, retry_exceptions=False)(run_job)
        refs = {task.remote(p): p for p in payloads}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            try:
                row = ray.get(done[0])
            except RayError as exc:  # its worker died twice, or its node is gone
                first = "".join(str(exc).strip().splitlines()[:1])
                if isinstance(exc, RayTaskError):
                    cause = f"ray task failed: {first}"
                else:
                    cause = f"worker died twice (ray: {type(exc).__name__}: {first})"
                row = _died_row(refs[done[0]], cause)
            yield row
    finally:
        if started:
            ray.shutdown()


def execute(
    payloads: list[dict[str, Any]],
    executor: str = "local",
    *,
    workers: int = 1,
    address: str | None = None,
) -> Iterator[dict[str, str]]:
    """Run ``payloads`` (see :func:`run_job`), yielding rows in the order episodes finish.

    Raises:
        BenchError: unknown executor, ``workers < 1``, Ray missing.
    """
    if executor not in EXECUTORS:
        raise BenchError(f"unknown executor {executor!r}; valid executors are {list(EXECUTORS)}")
    if workers < 1:
        raise BenchError(f"workers must be >= 1, got {workers}")
    if address and executor != "ray":
        raise BenchError("--address is for --executor ray")
    if executor == "ray":
        return _ray(payloads, workers, address)
    return _local(payloads, workers)


# --------------------------------------------------------------------------- results folder
# --------------------------------------------------------------------------- the suite
def preflight(suite: Suite, jobs: list[Job]) -> None:
    """Build every (vehicle, method) agent of ``jobs`` once, before any episode runs.

    Raises:
        BenchError: listing every agent that cannot be built (a missing checkpoint or
            policy with the command that makes it, a missing extra, a bad keyword).
    """
    from scate_gym.episode import load_agent
    from scate_gym.vehicle import load_vehicle

    problems = []
    for vehicle, method in dict.fromkeys((j.vehicle, j.method) for j in jobs):
        spec = suite.methods[method]
        try:
            load_agent(spec.agent, load_vehicle(vehicle), seed=0, **dict(spec.kwargs))
        except Exception as exc:
            problems.append(f"- {method} on {vehicle}: {type(exc).__name__}: {exc}")
    if problems:
        raise BenchError(
            f"suite {suite.name!r}: {len(problems)} agent(s) cannot be built, nothing was "
            "run:\n" + "\n".join(problems)
        )


@dataclass(frozen=True)
class RunReport:
    """What one :func:`run_suite` call did."""

    out: Path
    episodes_total: int
    """Episodes selected (done before or now)."""
    episodes_run: int
    """Episodes run by this call."""
    episodes_skipped: int
    """Episodes already in ``results.csv``, skipped."""
    errors: int
    """Rows with outcome ``error`` among those run now."""
    wall_s: float
    """Wall time of this call [s]."""


def payload_for(suite: Suite, job: Job, out: Path | None, threads: int) -> dict[str, Any]:
    """The picklable description of ``job`` that :func:`run_job` runs."""
    spec = suite.methods[job.method]
    return {
        "job": asdict(job),
        "env": suite.env_kwargs(job),
        "agent": spec.agent,
        "agent_kwargs": dict(spec.kwargs),
        "max_steps": suite.max_steps,
        "threads": threads,
        "out": str(out) if out is not None else None,
    }


@dataclass(frozen=True)
class AdoptReport:
    """What :func:`adopt_rows` did."""

    adopted: int
    """Rows copied (with their path files)."""
    changed: int
    """Rows of jobs the new suite runs differently (env, agent, kwargs or step limit), or whose
    scene or vehicle file changed since they were made (:mod:`scate_gym.bench.inputs`): left."""
    absent: int
    """Rows of jobs that are not in the new suite: left."""
    present: int
    """Rows the destination already had: kept as they were."""


def adopt_rows(src: str | Path, suite: Suite, out: str | Path) -> AdoptReport:
    """Copy into ``out`` (the folder of ``suite``) the rows of another suite's folder ``src``
    whose episodes ``suite`` runs exactly as ``src``'s suite did: the same job key and the
    same env keywords, agent, agent kwargs and step limit. For a revised suite (a method or
    terrains added, fewer seeds per terrain) this keeps what is still valid instead of
    running it again. ``suite.json`` records the source folder, its digest and its runs.

    Raises:
        BenchError: ``src`` is not a results folder, or ``out`` holds another suite.
    """
    src = Path(src)
    manifest_path = src / MANIFEST
    if not manifest_path.is_file() or not (src / RESULTS_CSV).is_file():
        raise BenchError(f"{src} is not a scate-bench results folder (no {MANIFEST} or csv)")
    try:
        old_manifest = json.loads(manifest_path.read_text())
        old_suite = suite_from_manifest(old_manifest, where=str(manifest_path))
    except (json.JSONDecodeError, ValueError) as exc:
        raise BenchError(f"{manifest_path}: {exc}") from exc
    old = ResultsStore(src, old_suite)
    store = ResultsStore(out, suite)
    check_inputs(store)
    moved = {
        (c.kind, c.name)
        for c in changed_inputs(
            old_manifest.get("inputs"), store.manifest["inputs"], old.rows.values()
        )
    }
    new_jobs = {j.key: j for j in suite.jobs()}
    old_jobs = {j.key: j for j in old_suite.jobs()}
    adopted = changed = absent = present = 0
    for key, row in old.rows.items():
        if key in store.rows:
            present += 1
            continue
        job = new_jobs.get(key)
        if job is None or key not in old_jobs:
            absent += 1
            continue
        if (
            payload_for(suite, job, None, 1) != payload_for(old_suite, old_jobs[key], None, 1)
            or {("scenes", row["scene"]), ("vehicles", row["vehicle"])} & moved
        ):
            changed += 1
            continue
        path = path_file(src, key)
        if path.is_file():
            atomic_write_bytes(path_file(store.out, key), path.read_bytes())
        store.append(row)
        adopted += 1
    store.manifest["runs"].append(
        {
            "adopted_from": str(src),
            "source_digest": old_manifest.get("digest"),
            "source_package_version": old_manifest.get("package_version"),
            "source_runs": old_manifest.get("runs", []),
            "episodes_adopted": adopted,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "package_version": __version__,
        }
    )
    store.write_manifest()
    return AdoptReport(adopted, changed, absent, present)


def check_inputs(store: ResultsStore) -> None:
    """Refuse a folder whose rows were made with other scene or vehicle files than the
    suite's now, else record the current digests in its manifest (``inputs``, written with
    the run's record); :mod:`scate_gym.bench.inputs`.

    Raises:
        BenchError: naming each changed file, its rows and the ``drop`` command.
    """
    current = input_digests(store.suite)
    recorded = store.manifest.get("inputs")
    changes = changed_inputs(recorded, current, store.rows.values())
    if changes:
        flags = {
            kind: ",".join(c.name for c in changes if c.kind == kind)
            for kind in ("scenes", "vehicles")
        }
        drop = " ".join(f"--{k} {v}" for k, v in flags.items() if v)
        raise BenchError(
            f"{store.out}: rows were made with other files than the suite's now; nothing was "
            "run:\n"
            + "\n".join(f"- {c.describe()}" for c in changes)
            + f"\nremove those rows with `scate-bench drop {store.out} {drop}` (the rerun "
            "makes them again with the current files), or use another --out folder"
        )
    merged = {k: dict((recorded or {}).get(k, {})) for k in current}
    for kind, digests in current.items():
        merged[kind].update(digests)
    store.manifest["inputs"] = merged


@dataclass(frozen=True)
class DropReport:
    """What :func:`drop_rows` did."""

    dropped: int
    """Rows removed (with their path files)."""
    kept: int
    """Rows left in ``results.csv``."""


def drop_rows(
    out: str | Path,
    *,
    vehicles: list[str] | None = None,
    scenes: list[str] | None = None,
    methods: list[str] | None = None,
    command: str | None = None,
) -> DropReport:
    """Remove from the results folder ``out`` the rows (and ``paths/`` files) of the given
    vehicles, scenes (ids: ``scenario_1``, ``random``) and methods: a row goes when it
    matches every filter given. ``results.csv`` is rewritten atomically; ``suite.json``
    records the drop (with ``command``) in its ``runs`` and forgets the digests of scenes and
    vehicles left without rows, so that the next run records the current files.

    Raises:
        BenchError: no filter given, a name the folder's suite does not have, or ``out`` is
            not a results folder.
    """
    out = Path(out)
    manifest_path = out / MANIFEST
    if not manifest_path.is_file():
        raise BenchError(f"{out} is not a scate-bench results folder (no {MANIFEST})")
    if not (vehicles or scenes or methods):
        raise BenchError("drop needs at least one of --vehicles, --scenes, --methods")
    try:
        manifest = json.loads(manifest_path.read_text())
        suite = suite_from_manifest(manifest, where=str(manifest_path))
    except (json.JSONDecodeError, ValueError) as exc:
        raise BenchError(f"{manifest_path}: {exc}") from exc
    valid = {
        "vehicles": list(suite.vehicles),
        "scenes": list(suite.scene_names()),
        "methods": list(suite.methods),
    }
    filters = {"vehicle": vehicles, "scene": scenes, "method": methods}
    for (kind, names), column in zip(valid.items(), filters, strict=True):
        unknown = sorted(set(filters[column] or ()) - set(names))
        if unknown:
            raise BenchError(f"{kind} {unknown} are not in suite {suite.name!r}; it has {names}")
    store = ResultsStore(out, suite)
    keys = [
        key
        for key, row in store.rows.items()
        if all(names is None or row[col] in names for col, names in filters.items())
    ]
    store.drop(keys)
    for key in keys:
        path_file(out, key).unlink(missing_ok=True)
    inputs = store.manifest.get("inputs")
    if inputs:
        for kind, column in (("scenes", "scene"), ("vehicles", "vehicle")):
            used = {row[column] for row in store.rows.values()}
            inputs[kind] = {k: v for k, v in inputs.get(kind, {}).items() if k in used}
    record: dict[str, Any] = {
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "package_version": __version__,
        "dropped": len(keys),
        "filter": {k: v for k, v in filters.items() if v},
    }
    if command:
        record["command"] = command
    store.manifest["runs"].append(record)
    store.write_manifest()
    return DropReport(dropped=len(keys), kept=len(store.rows))


def run_suite(
    suite: Suite,
    out: str | Path,
    *,
    jobs: list[Job] | None = None,
    executor: str = "local",
    workers: int = 1,
    address: str | None = None,
    threads: int = 1,
    retry_errors: bool = False,
    check_agents: bool = True,
    progress: bool = True,
    on_row: Callable[[dict[str, str]], None] | None = None,
    command: str | None = None,
) -> RunReport:
    """Run the episodes of ``jobs`` (default: all of ``suite``) not yet in ``out``.

    Args:
        out: the results folder (created).
        executor, workers, address: see :func:`execute`.
        threads: torch/numba threads per episode (part of what makes a row reproducible).
        retry_errors: run again the episodes recorded as ``error``.
        check_agents: :func:`preflight` first.
        progress: a tqdm bar on stderr with the time left.
        on_row: called with each row as it is saved.
        command: the command line of this run, kept in the folder's manifest (its ``runs``)
            for the report's "Made by" line.

    Raises:
        BenchError: see :class:`ResultsStore`, :func:`preflight`, :func:`execute`.
    """
    if threads < 1:
        raise BenchError(f"threads must be >= 1, got {threads}")
    if executor not in EXECUTORS:
        raise BenchError(f"unknown executor {executor!r}; valid executors are {list(EXECUTORS)}")
    jobs = suite.jobs() if jobs is None else list(jobs)
    store = ResultsStore(out, suite)
    check_inputs(store)
    if retry_errors:
        store.drop(k for k, r in store.rows.items() if r["outcome"] == "error")
    done = store.done()
    pending = [j for j in jobs if j.key not in done]
    if pending and check_agents:
        preflight(suite, pending)
    t0 = time.perf_counter()
    record = {
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "package_version": __version__,
        "executor": executor,
        "workers": workers,
        "threads": threads,
        "episodes_selected": len(jobs),
        "episodes_pending": len(pending),
        "episodes_run": 0,
        "wall_s": 0.0,
        "finished": False,
    }
    if command:
        record["command"] = command
    store.manifest["runs"].append(record)
    store.write_manifest()
    payloads = [payload_for(suite, j, store.out, threads) for j in pending]
    errors = 0
    bar = progress_bar(
        len(pending),
        f"scate-bench {suite.name}",
        "ep",
        enabled=bool(progress and pending),
        smoothing=0.1,
    )
    try:
        for row in execute(payloads, executor, workers=workers, address=address):
            store.append(row)
            errors += row["outcome"] == "error"
            record["episodes_run"] += 1
            record["wall_s"] = round(time.perf_counter() - t0, 1)
            bar.set_postfix_str(f"{row['key']}: {row['outcome']}", refresh=False)
            bar.update(1)
            if on_row is not None:
                on_row(row)
        record["finished"] = True
    finally:
        bar.close()
        record["wall_s"] = round(time.perf_counter() - t0, 1)
        store.write_manifest()
    return RunReport(
        out=store.out,
        episodes_total=len(jobs),
        episodes_run=record["episodes_run"],
        episodes_skipped=len(jobs) - len(pending),
        errors=errors,
        wall_s=record["wall_s"],
    )
