"""Where the shipped checkpoints live: ``scate_model/checkpoints/<vehicle>/<method>.pt``.

The ``.pt`` files are package data of ``scate_model``, so the same paths resolve in a source
checkout and in an installed wheel. This module imports neither torch nor the model: the
environment side (``scate-drive``) resolves and checks a default checkpoint with it before it
loads anything heavy.
"""

from __future__ import annotations

from pathlib import Path

from scate_model.learn.config import METHODS  # a torch-free module, like this one

__all__ = [
    "METHODS",
    "checkpoints_dir",
    "default_checkpoint",
    "missing_checkpoint_message",
    "require_checkpoint",
]


def checkpoints_dir() -> Path:
    """The folder of the shipped checkpoints (it may not exist before any is shipped)."""
    return Path(__file__).resolve().parents[1] / "checkpoints"


def default_checkpoint(vehicle: str, method: str = "scate") -> Path:
    """Path of the shipped checkpoint of ``vehicle`` (a shipped vehicle name) and ``method``.

    The file may not exist; see :func:`require_checkpoint`.

    Raises:
        ValueError: unknown ``method``, or ``vehicle`` is not a plain name.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
    if not vehicle or Path(vehicle).name != vehicle or vehicle.endswith(".toml"):
        raise ValueError(f"vehicle must be a vehicle name (e.g. 'compact_car'), got {vehicle!r}")
    return checkpoints_dir() / vehicle / f"{method}.pt"


def missing_checkpoint_message(path: str | Path, vehicle: str, method: str = "scate") -> str:
    """What to tell a user whose checkpoint ``path`` does not exist: the path and the
    ``scate-train`` command that writes it."""
    return (
        f"no checkpoint at {path} (a {method!r} model of {vehicle!r}); train it with\n"
        f"  scate-train --data data/train/{vehicle} --method {method} --out {path}\n"
        f"on a dataset from: scate-collect --vehicle {vehicle} --scene train "
        f"--out data/train/{vehicle}"
    )


def require_checkpoint(vehicle: str, method: str = "scate", path: str | Path | None = None) -> Path:
    """``path`` (default: the shipped one of ``vehicle`` and ``method``), checked to exist.

    Raises:
        FileNotFoundError: no such file; the message names the path and the ``scate-train``
            command that makes it.
        ValueError: as :func:`default_checkpoint`.
    """
    resolved = default_checkpoint(vehicle, method) if path is None else Path(path)
    if not resolved.is_file():
        raise FileNotFoundError(missing_checkpoint_message(resolved, vehicle, method))
    return resolved
