"""Atomic file writes (the one helper every stage uses so that nothing half-written is left),
and the cache folder of measured or derived answers (:func:`cache_dir`).

A result is written to a temporary file in the target's folder and renamed onto the target
(``os.replace``, atomic on POSIX), so an interrupted job leaves either the old file or the new
one, never a truncated mix. Temporary files get the usual permissions (``0o666`` less the
umask), not ``mkstemp``'s ``0o600``.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "cache_dir",
]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary path beside ``path``, then rename it onto ``path``.

    ``write`` creates the file itself (``fig.savefig(tmp)``, ``torch.save(obj, tmp)``, ...);
    the temporary name keeps ``path``'s suffix, so writers that infer a format from it work.
    The parent folder is created. On any error the temporary file is removed and ``path`` is
    left as it was.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: str | Path, data: bytes, *, fsync: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically; with ``fsync`` the bytes reach the disk before
    the rename (what datasets and result tables need to survive a power cut)."""

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            fh.write(data)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())

    return atomic_write(path, write)


def atomic_write_text(path: str | Path, text: str, *, fsync: bool = True) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"), fsync=fsync)


def atomic_write_json(path: str | Path, data: Any, *, indent: int = 2, fsync: bool = True) -> Path:
    """Write ``data`` as JSON (``indent``, a final newline) to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(data, indent=indent) + "\n", fsync=fsync)


def cache_dir(sub: str) -> Path:
    """The folder ``sub`` of scate-gym's cache: under ``$SCATE_GYM_CACHE_DIR`` if set, else
    ``$XDG_CACHE_HOME/scate_gym`` (default ``~/.cache/scate_gym``). Not created here."""
    root = os.environ.get("SCATE_GYM_CACHE_DIR")
    if root is None:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        root = str(Path(xdg) / "scate_gym")
    return Path(root) / sub
