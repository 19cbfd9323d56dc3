"""Progress bars: the one helper every long job (collection, training, evaluation, benchmark)
shows its progress through.

:func:`progress_bar` returns a tqdm bar on stderr, or a :class:`NoBar` with the same methods
that does nothing, so a caller updates its bar the same way whether it is shown or not.
"""

from __future__ import annotations

import sys
from typing import Any, Protocol

__all__ = ["NoBar", "ProgressBar", "progress_bar"]


class ProgressBar(Protocol):
    """What callers use of a bar: tqdm's ``update``, ``set_postfix``, ``set_postfix_str`` and
    ``close`` (and the context-manager protocol)."""

    def update(self, n: float = 1) -> Any: ...

    def set_postfix(self, ordered_dict: Any = None, refresh: bool = True, **kwargs: Any) -> Any: ...

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> Any: ...

    def close(self) -> Any: ...


class NoBar:
    """A progress bar that shows nothing; counts what it is given in :attr:`n`."""

    def __init__(self, total: float | None = None, initial: float = 0) -> None:
        self.total = total
        self.n = initial

    def update(self, n: float = 1) -> None:
        self.n += n

    def set_postfix(self, ordered_dict: Any = None, refresh: bool = True, **kwargs: Any) -> None:
        pass

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> NoBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def progress_bar(
    total: float | None,
    desc: str,
    unit: str = "it",
    *,
    enabled: bool | None = True,
    initial: float = 0,
    **kwargs: Any,
) -> ProgressBar:
    """A progress bar on stderr of ``total`` ``unit`` s (``None``: unknown) labelled ``desc``.

    Args:
        total: how many ``unit`` s make the job (for example simulated seconds, steps or
            episodes); ``None`` when not known in advance.
        desc: the label in front of the bar.
        unit: what one step of :meth:`update` counts (``"sim s"``, ``"step"``, ``"episode"``).
        enabled: ``True`` shows the bar, ``False`` returns a :class:`NoBar`, ``None`` shows it
            only when stderr is a terminal (so a log file gets no bar lines).
        initial: the count already done (a resumed job).
        **kwargs: passed on to ``tqdm`` (``bar_format``, ``smoothing``, ...).

    Returns:
        A ``tqdm.auto.tqdm`` bar, or a :class:`NoBar` when disabled.
    """
    if enabled is None:
        isatty = getattr(sys.stderr, "isatty", None)
        enabled = bool(isatty is not None and isatty())
    if not enabled:
        return NoBar(total, initial)
    from tqdm.auto import tqdm

    kwargs.setdefault("dynamic_ncols", True)
    return tqdm(total=total, desc=desc, unit=unit, initial=initial, file=sys.stderr, **kwargs)
