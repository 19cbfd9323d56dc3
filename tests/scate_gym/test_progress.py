"""scate_gym.progress: a tqdm bar on stderr, or a silent stand-in with the same methods."""

from __future__ import annotations

import io

import pytest

from scate_gym.progress import NoBar, progress_bar


def test_a_disabled_bar_prints_nothing_and_counts(capsys) -> None:
    bar = progress_bar(10, "collect", "sim s", enabled=False, initial=2)
    assert isinstance(bar, NoBar)
    bar.update(3)
    bar.set_postfix(loss="0.1")
    bar.set_postfix_str("ok")
    bar.close()
    assert bar.n == 5
    assert capsys.readouterr() == ("", "")


def test_an_enabled_bar_draws_on_stderr(capsys) -> None:
    with progress_bar(4, "train suv", "step", initial=1) as bar:
        bar.update(3)
    out, err = capsys.readouterr()
    assert out == ""
    assert "train suv" in err and "4/4" in err and "step" in err


@pytest.mark.parametrize(("tty", "shown"), [(False, False), (True, True)])
def test_enabled_none_shows_the_bar_only_on_a_terminal(monkeypatch, tty, shown) -> None:
    class Stream(io.StringIO):
        def isatty(self) -> bool:
            return tty

    stream = Stream()
    monkeypatch.setattr("sys.stderr", stream)
    bar = progress_bar(2, "eval", "episode", enabled=None)
    bar.update(2)
    bar.close()
    assert isinstance(bar, NoBar) is not shown
    assert ("eval" in stream.getvalue()) is shown
