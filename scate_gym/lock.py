"""One writer per folder: an exclusive lock on an output folder for as long as a command writes.

``scate-bench`` (run and ``adopt``), ``scate-collect``, ``scate-train`` (its run folder) and
``scate-rl train`` hold :func:`folder_lock` on their output folder while they write; a second
command into the same folder stops at once with :class:`FolderLockedError`, which names the
holder's pid and command line. Readers (``scate-bench report``, ``scate-collect stats``) take
no lock.

The lock is ``fcntl.flock`` on ``<folder>/.lock`` (:data:`LOCK_FILE`), taken without waiting.
The operating system releases it when the holding process ends, however it ends (``kill -9``
and the OOM killer included), so a lock is never stale: a ``.lock`` file left by a killed
process is taken over by the next command. The file holds the holder's pid, host, command
line and start time as JSON, for the error message only. On a normal exit or an exception the
file is removed, and so are the folders the lock created when nothing else was written
into them.

Exclusion needs ``fcntl`` (Linux, macOS). Where it is absent (Windows) :func:`folder_lock`
warns and holds nothing. The lock is per open file, not per process: a second
:func:`folder_lock` on the same folder within one process is refused too. Every check for an
empty or foreign output folder lists it with :func:`folder_entries`, which leaves the lock
file out.
"""

from __future__ import annotations

import json
import os
import shlex
import socket
import sys
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["LOCK_FILE", "FolderLockedError", "folder_entries", "folder_lock", "read_holder"]

LOCK_FILE = ".lock"
"""Name of the lock file inside a locked folder."""

_READ_TRIES = 20
_READ_WAIT_S = 0.025


class FolderLockedError(ValueError):
    """Another process holds the lock of the folder.

    Attributes:
        folder: the locked folder.
        holder: what the holder wrote into the lock file (``pid``, ``host``, ``command``,
            ``started``), or ``None`` when it could not be read.
    """

    def __init__(self, folder: Path, holder: dict[str, Any] | None) -> None:
        self.folder = folder
        self.holder = holder
        if holder:
            host = holder.get("host")
            where = f" on {host}" if host and host != socket.gethostname() else ""
            who = (
                f"pid {holder.get('pid')}{where}, since {holder.get('started')}: "
                f"{holder.get('command')}"
            )
        else:
            who = "a process whose pid could not be read"
        super().__init__(
            f"{folder} is being written by another process ({who}); wait for it to finish "
            "or choose another --out"
        )


def folder_entries(folder: str | Path) -> list[Path]:
    """The entries of ``folder`` except :data:`LOCK_FILE`, sorted by name: what decides whether
    an output folder is empty or holds something foreign (``[]`` for a missing folder)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.name != LOCK_FILE)


def read_holder(folder: str | Path) -> dict[str, Any] | None:
    """What the holder of ``folder``'s lock wrote into it (``pid``, ``host``, ``command``,
    ``started``), or ``None`` when there is no lock file or it holds no valid record."""
    try:
        data = json.loads((Path(folder) / LOCK_FILE).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _pid_alive(pid: Any) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _holder_of(folder: Path) -> dict[str, Any] | None:
    """The record of the current holder; retried briefly, since a holder that has just taken
    the lock may not have written its record yet (the file is empty, or still holds the record
    of a killed earlier holder)."""
    holder = None
    for _ in range(_READ_TRIES):
        holder = read_holder(folder)
        if holder is not None and (
            holder.get("host") != socket.gethostname() or _pid_alive(holder.get("pid"))
        ):
            return holder
        time.sleep(_READ_WAIT_S)
    return holder


def _open_locked(path: Path) -> int | None:
    """Open ``path`` (created) and lock it; the descriptor, or ``None`` if another holds it."""
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except FileNotFoundError:  # a releasing holder removed the folder it had created
            path.parent.mkdir(parents=True, exist_ok=True)
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        except BaseException:
            os.close(fd)
            raise
        # the previous holder removes the file on release: if it did so between our open and
        # our flock, we locked a removed file; open the one now at ``path`` instead
        try:
            now = os.stat(path)
        except FileNotFoundError:
            now = None
        mine = os.fstat(fd)
        if now is not None and (now.st_dev, now.st_ino) == (mine.st_dev, mine.st_ino):
            return fd
        os.close(fd)


@contextmanager
def folder_lock(folder: str | Path, command: str | None = None) -> Iterator[Path]:
    """Hold the exclusive lock of ``folder`` (created if missing) for the ``with`` block.

    Args:
        folder: the output folder.
        command: the command line recorded for the error message of a second taker
            (default: this process's ``sys.argv``).

    Yields:
        ``folder`` as a :class:`~pathlib.Path`.

    Raises:
        FolderLockedError: another process (or another ``folder_lock`` in this one) holds it;
            nothing is written.
        ValueError: ``folder`` is a file.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{folder} is a file, not a folder; give a folder to write into")
    created = [d for d in (folder, *folder.parents) if not d.exists()]  # innermost first
    if fcntl is None:  # pragma: no cover - Windows
        warnings.warn(
            f"no fcntl on this platform: {folder} is not locked against a second writer",
            RuntimeWarning,
            stacklevel=3,
        )
        folder.mkdir(parents=True, exist_ok=True)
        yield folder
        return
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    fd = _open_locked(path)
    if fd is None:
        raise FolderLockedError(folder, _holder_of(folder))
    owner = os.getpid()
    try:
        record = {
            "pid": owner,
            "host": socket.gethostname(),
            "command": command if command is not None else shlex.join(sys.argv),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(record).encode(), 0)
        yield folder
    finally:
        if os.getpid() == owner:  # not in a forked child that inherited the descriptor
            path.unlink(missing_ok=True)  # while still held: see _open_locked
            os.close(fd)
            for made in created:  # only the folders the lock made, and only if left empty
                try:
                    made.rmdir()
                except OSError:
                    break
