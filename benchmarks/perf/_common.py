"""Helpers shared by the perf scripts in this folder: the run header of every JSON result
(command, versions, machine) and the atomic JSON write."""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import sys
import tempfile
from pathlib import Path
from typing import Any

import scate_gym


def package_version(name: str) -> str | None:
    """Installed version of distribution ``name``, or ``None``."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def cpu_model() -> str | None:
    """The CPU's model name from ``/proc/cpuinfo`` (Linux), or ``None``."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def cpu_microarchitecture() -> str | None:
    """LLVM's name for the host CPU (e.g. ``znver1``, ``skylake-avx512``: what numba compiles
    for), or ``None`` without llvmlite. A model name such as ``AMD EPYC`` alone does not say
    which generation ran a benchmark."""
    try:
        import llvmlite.binding as llvm
    except ImportError:
        return None
    return str(llvm.get_host_cpu_name())


def run_header(argv: list[str], packages: tuple[str, ...] = ("pybullet",)) -> dict[str, Any]:
    """What made a result: the command, scate-gym's and ``packages``' versions, the machine."""
    return {
        "command": [sys.executable, sys.argv[0], *argv],
        "package_version": scate_gym.__version__,
        **{name.replace("-", "_"): package_version(name) for name in packages},
        "python": platform.python_version(),
        "machine": {
            "platform": platform.platform(),
            "machine": platform.machine(),
            "processor": platform.processor(),
            "cpu_count": os.cpu_count(),
            "cpu_model": cpu_model(),
            "cpu_microarchitecture": cpu_microarchitecture(),
        },
    }


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` to ``path`` through a temp file in the same folder and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
