"""``scate-bench``: run a benchmark suite and write its results, tables and plots.

Example::

    scate-bench --suite quick --out results/quick
    scate-bench --suite paper --out results/paper --workers 2
    scate-bench --suite paper --out results/paper --methods scate,oracle --seeds 3
    scate-bench --suite tiny.toml --out /tmp/tiny --executor ray [--address HOST:PORT]
    scate-bench report results/paper
    scate-bench readme benchmarks/results/paper [--readme README.md]
    scate-bench solvable random_hard --vehicle compact_car --split test -n 20
    scate-bench adopt old/paper --suite paper --out results/paper
    scate-bench drop results/paper --scenes scenario_1 [--vehicles suv] [--methods scate]

Rerunning the same command resumes: the episodes already in ``DIR/results.csv`` are skipped.
``--vehicles``, ``--scenes``, ``--methods`` and ``--seeds K`` (the first K seeds) run part of a
suite into the same folder; the rest can follow later. The run prints how many episodes it ran
and its wall time, and records both in ``DIR/suite.json``. ``adopt SRC`` copies into a folder
of a revised suite the rows of an older folder whose episodes the suite still runs the same way.
``suite.json`` records the sha256 of every scene and vehicle TOML (:mod:`scate_gym.bench.inputs`):
a run into a folder whose rows were made with another version of one of those files is refused,
and ``drop DIR --scenes NAME`` (``--vehicles``, ``--methods``: a row goes when it matches every
filter given) removes such rows and their paths so that the rerun makes them again.
A run (or ``adopt``) holds the lock of ``--out`` while it writes (:mod:`scate_gym.lock`): a
second one into the same folder exits 2 at once, naming the holder's pid and command;
``report`` reads without it. ``readme DIR`` rewrites the results block of README.md (between
``<!-- results:begin -->`` and ``<!-- results:end -->``) from ``DIR/summary.json``.
``solvable SCENE`` prints the first N seeds of a procedural scene's split on which the vehicle
has a route from start to goal (:mod:`scate_gym.solvable`; cached, so a second call is fast).
A worker that dies (a native crash, the OOM killer) costs one
episode: it reruns once in a fresh worker, then becomes an ``error`` row naming the signal,
and the suite goes on (``--retry-errors`` reruns it later); ``docs/robustness.md``.

Every row names the sha256 of the checkpoint and policy its agent read. The report warns (and
marks *stale* in its tables) a method whose rows were made with other files than the shipped
ones, and refuses (exit 2) a folder whose rows of one method name different files, unless
``--allow-mixed-digests``.
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
import time
from pathlib import Path

from scate_gym.bench.runner import EXECUTORS, BenchError, run_suite
from scate_gym.bench.suite import load_suite, suite_names
from scate_gym.lock import folder_lock

__all__ = ["main"]


def _list(text: str | None) -> list[str] | None:
    if text is None:
        return None
    return [t.strip() for t in text.split(",") if t.strip()]


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="scate-bench", description=__doc__.splitlines()[0])
    ap.add_argument(
        "--suite",
        help=f"suite name ({', '.join(suite_names()) or 'none found'}) or a suite TOML path",
    )
    ap.add_argument("--out", help="results folder (created; rerun to resume)")
    ap.add_argument("--vehicles", help="comma-separated subset of the suite's vehicles")
    ap.add_argument("--scenes", help="comma-separated subset of the suite's scenes ('random')")
    ap.add_argument("--methods", help="comma-separated subset of the suite's methods")
    ap.add_argument("--seeds", type=int, metavar="K", help="run only the first K seeds")
    ap.add_argument("--executor", choices=EXECUTORS, default="local")
    ap.add_argument(
        "--workers",
        type=int,
        default=None,
        help=f"parallel episodes (default: the number of CPUs, here {os.cpu_count() or 1})",
    )
    ap.add_argument("--address", help="Ray cluster address (--executor ray; default: local)")
    ap.add_argument(
        "--threads", type=int, default=1, help="torch/numba threads per episode (default 1)"
    )
    ap.add_argument(
        "--retry-errors", action="store_true", help="run again the episodes recorded as error"
    )
    ap.add_argument("--no-plots", action="store_true", help="write the tables only")
    _mixed_flag(ap)
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def _mixed_flag(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "--allow-mixed-digests",
        action="store_true",
        help="report a method whose rows were made with different checkpoints or policies "
        "(refused by default)",
    )


def _warn(message: str) -> None:
    print(f"scate-bench: warning: {message}", file=sys.stderr)


def _rewrite_report(args: argparse.Namespace) -> list[Path]:
    """Rewrite ``args.out``'s tables (and plots unless ``--no-plots``); the paths written."""
    from scate_gym.bench.report import write_report

    return write_report(
        args.out,
        plots=not args.no_plots,
        allow_mixed_digests=args.allow_mixed_digests,
        on_warning=_warn,
    )


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _report_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="scate-bench report", description="rewrite the tables")
    ap.add_argument("out", help="a scate-bench results folder")
    ap.add_argument("--no-plots", action="store_true")
    _mixed_flag(ap)
    args = ap.parse_args(argv)
    try:
        for path in _rewrite_report(args):
            print(f"wrote {path}")
    except (ValueError, BenchError) as exc:
        print(f"scate-bench report: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _adopt_main(argv: list[str]) -> int:
    from scate_gym.bench.runner import adopt_rows

    ap = argparse.ArgumentParser(
        prog="scate-bench adopt",
        description="copy the still-valid rows of an older results folder into a suite's folder",
    )
    ap.add_argument("src", help="results folder of an earlier revision of the suite")
    ap.add_argument("--suite", required=True, help="suite name or TOML path")
    ap.add_argument("--out", required=True, help="results folder of --suite (created)")
    ap.add_argument("--no-plots", action="store_true")
    _mixed_flag(ap)
    args = ap.parse_args(argv)
    try:
        with folder_lock(args.out, command="scate-bench adopt " + shlex.join(argv)):
            report = adopt_rows(args.src, load_suite(args.suite), args.out)
            _rewrite_report(args)
    except (ValueError, BenchError) as exc:
        print(f"scate-bench adopt: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"adopted {report.adopted} row(s) into {args.out}; left {report.changed} whose episode "
        f"changed and {report.absent} not in the suite; {report.present} were there already"
    )
    return 0


def _drop_main(argv: list[str]) -> int:
    from scate_gym.bench.runner import drop_rows

    ap = argparse.ArgumentParser(
        prog="scate-bench drop",
        description="remove rows (and their paths) from a results folder, to be run again",
    )
    ap.add_argument("out", help="a scate-bench results folder")
    ap.add_argument("--vehicles", help="comma-separated vehicles")
    ap.add_argument("--scenes", help="comma-separated scene ids (scenario_1, random, ...)")
    ap.add_argument("--methods", help="comma-separated methods")
    ap.add_argument("--no-plots", action="store_true")
    _mixed_flag(ap)
    args = ap.parse_args(argv)
    command = "scate-bench drop " + shlex.join(argv)
    try:
        with folder_lock(args.out, command=command):
            report = drop_rows(
                args.out,
                vehicles=_list(args.vehicles),
                scenes=_list(args.scenes),
                methods=_list(args.methods),
                command=command,
            )
            if report.kept:
                _rewrite_report(args)
    except (ValueError, BenchError) as exc:
        print(f"scate-bench drop: error: {exc}", file=sys.stderr)
        return 2
    print(f"dropped {report.dropped} row(s) from {args.out}; {report.kept} remain")
    return 0


def _readme_main(argv: list[str]) -> int:
    from scate_gym.bench.report import update_readme

    ap = argparse.ArgumentParser(
        prog="scate-bench readme",
        description="rewrite README.md's results block from a results folder's summary.json",
    )
    ap.add_argument("out", help="a scate-bench results folder (with summary.json)")
    ap.add_argument("--readme", default="README.md", help="the README to rewrite (README.md)")
    args = ap.parse_args(argv)
    try:
        changed = update_readme(args.out, args.readme)
    except ValueError as exc:
        print(f"scate-bench readme: error: {exc}", file=sys.stderr)
        return 2
    print(f"{'rewrote' if changed else 'unchanged:'} the results block of {args.readme}")
    return 0


def _solvable_main(argv: list[str]) -> int:
    from scate_gym.solvable import solvable_seeds
    from scate_gym.vehicle import load_vehicle

    ap = argparse.ArgumentParser(
        prog="scate-bench solvable",
        description="the first N seeds of a procedural scene's split with a route to the goal",
    )
    ap.add_argument("scene", help="procedural scene name or TOML (random, random_hard, ...)")
    ap.add_argument(
        "--vehicle",
        required=True,
        help="vehicle name or TOML path; comma-separated: seeds with a route for every one",
    )
    ap.add_argument("--split", choices=("train", "test"), default="test")
    ap.add_argument("-n", type=int, default=10, help="how many seeds (default 10)")
    ap.add_argument("--cache", help="cache folder (default: scate_gym.solvable.cache_dir())")
    args = ap.parse_args(argv)
    try:
        seeds = solvable_seeds(
            args.scene,
            [load_vehicle(v) for v in _list(args.vehicle) or []],
            args.split,
            args.n,
            cache=args.cache,
            on_seed=lambda seed, ok: print(
                f"seed {seed}: {'route' if ok else 'no route'}", file=sys.stderr
            ),
        )
    except (ValueError, TypeError) as exc:
        print(f"scate-bench solvable: error: {exc}", file=sys.stderr)
        return 2
    print(" ".join(map(str, seeds)))
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["readme"]:
        return _readme_main(argv[1:])
    if argv[:1] == ["solvable"]:
        return _solvable_main(argv[1:])
    if argv[:1] == ["report"]:
        return _report_main(argv[1:])
    if argv[:1] == ["adopt"]:
        return _adopt_main(argv[1:])
    if argv[:1] == ["drop"]:
        return _drop_main(argv[1:])
    args = _parser().parse_args(argv)
    if not args.suite or not args.out:
        print("scate-bench: error: --suite and --out are required", file=sys.stderr)
        return 2

    # a kill (SIGTERM) unwinds like Ctrl-C: pending episodes are cancelled and the worker
    # processes end with the pool instead of living on as orphans
    signal.signal(signal.SIGTERM, _raise_interrupt)
    command = "scate-bench " + shlex.join(argv)
    try:
        with folder_lock(args.out, command=command):
            suite = load_suite(args.suite)
            jobs = suite.select(
                vehicles=_list(args.vehicles),
                scenes=_list(args.scenes),
                methods=_list(args.methods),
                seeds=args.seeds,
            )
            workers = args.workers or os.cpu_count() or 1
            t0 = time.perf_counter()
            report = run_suite(
                suite,
                args.out,
                jobs=jobs,
                executor=args.executor,
                workers=workers,
                address=args.address,
                threads=args.threads,
                retry_errors=args.retry_errors,
                progress=not args.quiet,
                command=command,
            )
            written = _rewrite_report(args)
            total_s = time.perf_counter() - t0
    except (ValueError, BenchError) as exc:
        print(f"scate-bench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"scate-bench: interrupted; finished episodes are in {args.out}/results.csv, "
            "rerun the same command to resume",
            file=sys.stderr,
        )
        return 130
    print(
        f"suite {suite.name}: {report.episodes_run} episode(s) run, "
        f"{report.episodes_skipped} already done, {report.errors} error(s); "
        f"episodes {report.wall_s:.1f} s, total with report {total_s:.1f} s "
        f"({args.executor}, {workers} worker(s))"
    )
    for path in written:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
