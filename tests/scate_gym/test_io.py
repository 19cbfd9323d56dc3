"""scate_gym.io: atomic writes leave the old file or the new one, never a mix."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from scate_gym.io import atomic_write, atomic_write_bytes, atomic_write_json, atomic_write_text


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_bytes_land_in_a_new_folder_with_the_usual_permissions(tmp_path: Path) -> None:
    path = tmp_path / "a" / "b" / "run.npz"
    assert atomic_write_bytes(path, b"\x00\x01data") == path
    assert path.read_bytes() == b"\x00\x01data"
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~_umask()
    assert sorted(p.name for p in path.parent.iterdir()) == ["run.npz"]


def test_text_and_json_replace_an_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "out.json"
    path.write_text("old")
    atomic_write_json(path, {"b": [1, 2], "a": "é"}, fsync=False)
    assert path.read_text() == json.dumps({"b": [1, 2], "a": "é"}, indent=2) + "\n"
    atomic_write_text(path, "ünïcode\n")
    assert path.read_bytes() == "ünïcode\n".encode()


def test_a_failing_writer_leaves_the_target_and_no_temporary_file(tmp_path: Path) -> None:
    path = tmp_path / "model.pt"
    path.write_bytes(b"previous")

    def write(tmp: Path) -> None:
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, write)
    assert path.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["model.pt"]


def test_the_writer_gets_a_temporary_path_beside_the_target_with_its_suffix(
    tmp_path: Path,
) -> None:
    seen: list[Path] = []

    def write(tmp: Path) -> None:
        seen.append(tmp)
        assert tmp.exists() and tmp != tmp_path / "fig.png"
        tmp.write_bytes(b"png")

    atomic_write(tmp_path / "fig.png", write)
    assert seen[0].parent == tmp_path and seen[0].suffix == ".png"
    assert not seen[0].exists() and (tmp_path / "fig.png").read_bytes() == b"png"
