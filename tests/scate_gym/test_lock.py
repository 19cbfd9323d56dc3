"""scate_gym.lock: one writer per folder, released however the holder ends; the four writing
commands stop at once (exit 2, naming the holder's pid) on a folder another run holds."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

from scate_gym.lock import LOCK_FILE, FolderLockedError, folder_entries, folder_lock, read_holder

_HOLDER = textwrap.dedent(
    """
    import sys
    from scate_gym.lock import folder_lock

    with folder_lock(sys.argv[1], command="holder --out " + sys.argv[1]):
        print("held", flush=True)
        sys.stdin.readline()  # hold until the test writes a line or closes stdin
        if sys.argv[2:] == ["raise"]:
            raise RuntimeError("the holder failed")
    """
)


@pytest.fixture
def holder(tmp_path: Path) -> Iterator[tuple[subprocess.Popen, Path]]:
    """A subprocess that holds the lock of ``tmp_path / "out"`` until its stdin gets a line."""
    folder = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(folder)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "held"
    yield proc, folder
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)


def _entries(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def test_a_second_process_is_refused_with_the_holders_pid_and_command(holder) -> None:
    proc, folder = holder
    with pytest.raises(FolderLockedError) as err:
        with folder_lock(folder):
            pytest.fail("took a lock another process holds")
    message = str(err.value)
    assert f"pid {proc.pid}" in message
    assert f"holder --out {folder}" in message
    assert str(folder) in message and "choose another --out" in message
    assert err.value.holder["pid"] == proc.pid
    assert isinstance(err.value, ValueError)


def test_released_on_normal_exit_of_the_holder(holder) -> None:
    proc, folder = holder
    proc.communicate("\n", timeout=30)
    assert proc.returncode == 0
    assert not folder.exists()  # it created the folder and wrote nothing else: both removed
    with folder_lock(folder, command="second"):
        assert read_holder(folder)["pid"] == os.getpid()


def test_released_when_the_holder_is_killed(holder) -> None:
    proc, folder = holder
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    stale = read_holder(folder)
    assert stale is not None and stale["pid"] == proc.pid  # left behind, but not held
    with folder_lock(folder, command="taker"):
        now = read_holder(folder)
        assert (now["pid"], now["command"]) == (os.getpid(), "taker")
    assert not (folder / LOCK_FILE).exists()


def test_released_when_the_holder_raises(tmp_path: Path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "results.csv").write_text("kept\n")
    with pytest.raises(RuntimeError, match="boom"):
        with folder_lock(folder):
            raise RuntimeError("boom")
    assert _entries(folder) == {"results.csv": b"kept\n"}  # lock file gone, content kept
    with folder_lock(folder):
        pass


def test_a_holder_process_that_raises_releases_it(tmp_path: Path) -> None:
    folder = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(folder), "raise"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "held"
    _, stderr = proc.communicate("\n", timeout=30)
    assert proc.returncode == 1 and "the holder failed" in stderr
    with folder_lock(folder):
        pass


def test_the_lock_is_per_open_file_so_one_process_cannot_take_it_twice(tmp_path: Path) -> None:
    with folder_lock(tmp_path / "out", command="first"):
        with pytest.raises(FolderLockedError, match=f"pid {os.getpid()}.*first"):
            with folder_lock(tmp_path / "out"):
                pass
        assert read_holder(tmp_path / "out")["command"] == "first"  # the refusal wrote nothing


def test_folders_the_lock_made_are_removed_when_nothing_was_written(tmp_path: Path) -> None:
    with folder_lock(tmp_path / "a" / "b" / "out") as folder:
        assert folder.is_dir() and (folder / LOCK_FILE).is_file()
    assert list(tmp_path.iterdir()) == []
    with folder_lock(tmp_path / "a" / "b" / "out") as folder:
        (folder.parent / "notes.txt").write_text("mine")
    assert sorted(p.name for p in (tmp_path / "a" / "b").iterdir()) == ["notes.txt"]


def test_a_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "results.csv"
    path.write_text("x")
    with pytest.raises(ValueError, match="is a file, not a folder"):
        with folder_lock(path):
            pass
    assert path.read_text() == "x"


def test_a_stale_lock_file_is_not_content(tmp_path: Path) -> None:
    """The foreign-folder checks of scate-collect and scate-rl train see a folder holding only
    a ``.lock`` as empty."""
    from scate_gym.collect.pipeline import CollectConfig, _check_folder

    folder = tmp_path / "out"
    folder.mkdir()
    (folder / LOCK_FILE).write_text(json.dumps({"pid": 1, "command": "killed"}))
    assert folder_entries(folder) == []
    assert _check_folder(folder, CollectConfig(vehicle="suv", scene="train")) is None
    (folder / "notes.txt").write_text("mine")
    assert folder_entries(folder) == [folder / "notes.txt"]
    with pytest.raises(ValueError, match="not a scate-collect dataset"):
        _check_folder(folder, CollectConfig(vehicle="suv", scene="train"))


def test_a_stale_lock_file_does_not_make_a_foreign_rl_run_folder(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    from scate_model.rl.artifacts import check_resume
    from scate_model.rl.config import make_train_config

    folder = tmp_path / "run"
    folder.mkdir()
    (folder / LOCK_FILE).write_text("")
    assert check_resume(folder, make_train_config(vehicle="suv", steps=8), seed=0) is None


# --- the commands: a second run into a held folder exits 2 at once, writing nothing ----------


def _refused(main, argv: list[str], folder: Path, capsys) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "results.csv").write_text("earlier rows\n")
    with folder_lock(folder, command="the first run"):
        before = _entries(folder)
        assert main(argv) == 2
        assert _entries(folder) == before
    err = capsys.readouterr().err
    assert f"pid {os.getpid()}" in err and "the first run" in err, err
    return err


def test_scate_bench_run_and_adopt_refuse_a_held_folder(tmp_path: Path, capsys) -> None:
    from scate_gym.cli.bench import main

    out = tmp_path / "bench"
    err = _refused(main, ["--suite", "quick", "--out", str(out), "--quiet"], out, capsys)
    assert err.startswith("scate-bench: error:")
    err = _refused(
        main, ["adopt", str(tmp_path / "old"), "--suite", "quick", "--out", str(out)], out, capsys
    )
    assert err.startswith("scate-bench adopt: error:")


def test_scate_collect_refuses_a_held_folder(tmp_path: Path, capsys) -> None:
    from scate_gym.cli.collect import main

    out = tmp_path / "data"
    argv = ["--vehicle", "suv", "--scene", "train", "--out", str(out), "--runs", "1", "--quiet"]
    assert _refused(main, argv, out, capsys).startswith("scate-collect: error:")


def test_scate_train_refuses_a_held_run_folder(tmp_path: Path, capsys) -> None:
    pytest.importorskip("torch")
    from scate_model.cli.train import main

    out = tmp_path / "scate.pt"
    argv = ["--data", str(tmp_path / "data"), "--method", "scate", "--out", str(out), "--quiet"]
    # the default run folder <out>.run, then an explicit --work
    _refused(main, argv, tmp_path / "scate.run", capsys)
    _refused(main, [*argv, "--work", str(tmp_path / "w")], tmp_path / "w", capsys)
    assert not out.exists()


def test_scate_rl_train_refuses_a_held_folder(tmp_path: Path, capsys) -> None:
    pytest.importorskip("stable_baselines3")
    from scate_model.rl.cli import main

    out = tmp_path / "run"
    argv = ["train", "--vehicle", "suv", "--steps", "8", "--out", str(out), "--no-progress"]
    assert _refused(main, argv, out, capsys).startswith("scate-rl train: error:")
