"""Provenance: the one header every manifest and result starts with, and file digests.

:func:`run_header` says what made a file (command, package versions, git commit, machine);
:func:`sha256_file` is the digest by which results name the checkpoints and policies they used
(``scate-bench``'s ``results.csv`` rows, the results READMEs).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import platform
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "cpu_microarchitecture",
    "cpu_model",
    "git_commit",
    "machine_info",
    "package_version",
    "package_versions",
    "run_header",
    "sha256_file",
]

DEFAULT_PACKAGES: tuple[str, ...] = ("numpy", "pybullet", "gymnasium")
"""Distributions whose versions every header records."""


def package_version(name: str) -> str | None:
    """Installed version of distribution ``name`` (e.g. ``"stable-baselines3"``), or ``None``."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def package_versions(packages: Sequence[str] = DEFAULT_PACKAGES) -> dict[str, str | None]:
    """``{"scate_gym": ..., "python": ..., <package>: ...}`` (dashes become underscores)."""
    from scate_gym import __version__

    out: dict[str, str | None] = {"scate_gym": __version__, "python": platform.python_version()}
    for name in packages:
        out[name.replace("-", "_")] = package_version(name)
    return out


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
    """LLVM's name for the host CPU (``znver1``, ``skylake-avx512``: what numba compiles for),
    or ``None`` without llvmlite. A model name alone does not say which generation ran."""
    try:
        import llvmlite.binding as llvm
    except ImportError:
        return None
    return str(llvm.get_host_cpu_name())


def machine_info() -> dict[str, Any]:
    """Platform, core count and CPU of this machine (what a speed figure depends on)."""
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpu_count": os.cpu_count(),
        "cpu_model": cpu_model(),
        "cpu_microarchitecture": cpu_microarchitecture(),
    }


def git_commit(path: str | Path | None = None) -> str | None:
    """The commit checked out where ``path`` lies (default: this package's source), with a
    ``-dirty`` suffix when tracked files differ from it; ``None`` outside a git checkout (an
    installed wheel)."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    if where.is_file():
        where = where.parent
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=10
        )
        if sha.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = sha.stdout.strip()
    return f"{commit}-dirty" if dirty.returncode == 0 and dirty.stdout.strip() else commit


def sha256_file(path: str | Path, chunk_bytes: int = 1 << 20) -> str:
    """Hex sha256 of the file at ``path`` (read in ``chunk_bytes`` chunks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(chunk_bytes):
            digest.update(chunk)
    return digest.hexdigest()


def run_header(
    argv: Sequence[str] | None = None,
    packages: Sequence[str] = DEFAULT_PACKAGES,
    *,
    machine: bool = True,
) -> dict[str, Any]:
    """What made a result: the command (``argv``, default ``sys.argv``), scate-gym's and
    ``packages``' versions, the git commit and, with ``machine``, the machine."""
    command = list(sys.argv if argv is None else [sys.argv[0], *argv])
    header: dict[str, Any] = {
        "command": command,
        "package_version": package_versions(())["scate_gym"],
        "versions": package_versions(packages),
        "git_commit": git_commit(),
    }
    if machine:
        header["machine"] = machine_info()
    return header
