"""The product describes what it is now: no tracked text file tells the project's history.

The git log is the project's history. A tracked text file (code, docstrings, configs, docs,
results) that names a development session by number or points at a commit to show with git
fails this test, which lists every offending ``file:line``. The patterns below are built from
parts so that this file, which is tracked too, does not match them.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SESSION = re.compile(r"\bsessions?" + r" \d+", re.IGNORECASE)
"""A development session by number (the word, one space, digits; any case)."""

GIT_SHOW = "git" + " show"
"""A pointer into the history instead of a description of the present."""

BINARY_SUFFIXES = frozenset({".png", ".pt", ".zip"})
"""Skipped by name; any other file is skipped when it is not UTF-8 text or holds a NUL byte."""


def history_matches(text: str) -> list[tuple[int, str]]:
    """``(line number, line)`` (1-based) of every line of ``text`` that tells history."""
    return [
        (number, line.strip())
        for number, line in enumerate(text.splitlines(), start=1)
        if SESSION.search(line) or GIT_SHOW in line.lower()
    ]


def _tracked_files() -> list[Path]:
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=60
        ).stdout
    except subprocess.CalledProcessError:
        pytest.skip(f"{ROOT} is not a git checkout")
    names = [n for n in out.decode("utf-8", "surrogateescape").split("\0") if n]
    if not names:
        pytest.skip(f"{ROOT} tracks no files")
    return [ROOT / n for n in names]


def _text(path: Path) -> str | None:
    """The file as text, or ``None`` for a binary, missing or non-UTF-8 file."""
    if path.suffix.lower() in BINARY_SUFFIXES or not path.is_file():
        return None
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def test_history_matches_finds_sessions_and_git_show() -> None:
    text = "\n".join(
        [
            "a clean line",
            "tuned in Session" + " 12 of the work",
            "see `" + GIT_SHOW + " 6f3df89:terrains/eval.toml`",
            "sessions" + " 3 and 4",
            "a session-scoped fixture (scope='session') is fine",
            "the session's results",
        ]
    )
    assert [n for n, _ in history_matches(text)] == [2, 3, 4]


def test_no_tracked_file_tells_history() -> None:
    offenders = []
    for path in _tracked_files():
        text = _text(path)
        if text is None:
            continue
        rel = path.relative_to(ROOT).as_posix()
        offenders += [f"{rel}:{n}: {line[:120]}" for n, line in history_matches(text)]
    assert not offenders, (
        f"{len(offenders)} line(s) tell the development history (a session number or "
        f"{GIT_SHOW!r}); say what the code does now instead:\n" + "\n".join(offenders)
    )
