"""Locating the data folders (``vehicles/``, ``terrains/``) that ship inside the wheel."""

from __future__ import annotations

from pathlib import Path

__all__ = ["data_dir"]

_PACKAGE = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    """Folder ``name`` (``"vehicles"`` or ``"terrains"``).

    In an installed wheel the folders live inside the package (``scate_gym/vehicles``); in a
    source checkout or an editable install they are at the repository root.
    """
    for candidate in (_PACKAGE / name, _PACKAGE.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"data folder {name!r} not found next to {_PACKAGE}")
