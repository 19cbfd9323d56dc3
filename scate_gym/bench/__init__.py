"""The benchmark suite: suites (TOML), the runner and its executors, the report.

``scate-bench --suite quick --out DIR`` (:mod:`scate_gym.cli.bench`) is the front end;
:mod:`scate_gym.bench.suite` reads suites, :mod:`scate_gym.bench.runner` runs their episodes
(agents by import string, so this package never imports torch itself), and
:mod:`scate_gym.bench.report` turns ``results.csv`` into tables and plots.
"""

from __future__ import annotations

from scate_gym.bench.runner import BenchError, RunReport, run_suite
from scate_gym.bench.suite import Job, Suite, load_suite
from scate_gym.methods import METHODS, MethodSpec

__all__ = [
    "METHODS",
    "BenchError",
    "Job",
    "MethodSpec",
    "RunReport",
    "Suite",
    "load_suite",
    "run_suite",
]
