"""Strict construction of frozen config dataclasses from TOML tables or kwargs.

Every config in ScaTE-Gym is a frozen dataclass. :func:`from_dict` builds one from a plain
mapping (a parsed TOML table, or keyword arguments) and rejects unknown keys, missing keys and
values of the wrong type with a :class:`ValueError` that names the offending key, where it came
from and what is accepted. Nested dataclasses, tuples and lists of dataclasses are built
recursively. :class:`Bound` and :func:`check_bounds` check every numeric field of a config
against a per-field table of accepted ranges (finite, sign, range), naming the field, the bad
value and the range.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

__all__ = [
    "Bound",
    "at_least",
    "between",
    "check_bounds",
    "check_keys",
    "finite",
    "from_dict",
    "load_toml",
    "non_negative",
    "numeric_fields",
    "positive",
]


def load_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file, turning syntax errors into a ``ValueError`` naming the file."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"malformed TOML file {path}: {exc}") from exc


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp)


def _convert(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where)
            except ValueError as exc:
                errors.append(str(exc))
        raise ValueError(f"{where}: {value!r} matches none of {[_type_name(a) for a in args]}")
    if origin is typing.Literal:
        if value not in args:
            raise ValueError(f"{where}: {value!r} is not one of {list(args)}")
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ValueError(f"{where}: expected a table for {tp.__name__}, got {value!r}")
        return from_dict(tp, value, where=where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ValueError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(
            _convert(v, a, f"{where}[{i}]")
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def check_keys(data: Mapping[str, Any], valid: Iterable[str], where: str) -> None:
    """Reject keys of ``data`` outside ``valid``.

    Raises:
        ValueError: ``"{where}: unknown key(s) [...]; valid keys are [...]"``.
    """
    valid = set(valid)
    unknown = sorted(set(data) - valid)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; valid keys are {sorted(valid)}")


def from_dict(cls: type[T], data: Mapping[str, Any], *, where: str | None = None) -> T:
    """Build the frozen dataclass ``cls`` from ``data``, rejecting unknown or mistyped keys.

    Args:
        cls: a dataclass type.
        data: mapping of field name to value (TOML table or kwargs).
        where: a human-readable location used in error messages (file name, table).

    Raises:
        ValueError: an unknown key (the message lists the valid ones), a missing required key,
            or a value of the wrong type; also whatever ``cls.__post_init__`` rejects.
    """
    where = where or cls.__name__
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    check_keys(data, fields, where)
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, field in fields.items():
        if name not in data:
            if (
                field.default is dataclasses.MISSING
                and field.default_factory is dataclasses.MISSING
            ):
                raise ValueError(f"{where}: missing required key {name!r}")
            continue
        kwargs[name] = _convert(data[name], hints[name], f"{where}.{name}")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc


@dataclasses.dataclass(frozen=True)
class Bound:
    """The accepted values of one numeric config field (of each element, for a tuple field).

    Every bound rejects NaN and infinities; ``lo``/``hi`` of ``-inf``/``inf`` mean no limit on
    that side.
    """

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    """``lo`` itself is rejected (``> lo`` rather than ``>= lo``)."""
    hi_open: bool = False
    """``hi`` itself is rejected (``< hi`` rather than ``<= hi``)."""
    none: str | None = None
    """What ``None`` means, where the field accepts it (shown in the error); ``None``: the
    field does not accept ``None``."""

    def __post_init__(self) -> None:
        if math.isnan(self.lo) or math.isnan(self.hi) or not self.lo <= self.hi:
            raise ValueError(f"Bound needs lo <= hi, got lo={self.lo!r}, hi={self.hi!r}")

    @property
    def bounded(self) -> bool:
        """Whether the bound limits more than finiteness."""
        return self.lo > -math.inf or self.hi < math.inf

    def contains(self, value: float) -> bool:
        """Whether ``value`` is finite and inside the range."""
        if not math.isfinite(value):
            return False
        above = value > self.lo if self.lo_open else value >= self.lo
        below = value < self.hi if self.hi_open else value <= self.hi
        return above and below

    def describe(self, integer: bool = False) -> str:
        """The accepted values in words, e.g. ``"> 0 (or None for the scene default)"``."""
        if self.lo > -math.inf and self.hi < math.inf:
            text = (
                f"in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
                f"{')' if self.hi_open else ']'}"
            )
        elif self.lo > -math.inf:
            text = f"{'>' if self.lo_open else '>='} {self.lo:g}"
        elif self.hi < math.inf:
            text = f"{'<' if self.hi_open else '<='} {self.hi:g}"
        else:
            text = ""
        if integer:
            text = f"an integer {text}".rstrip()
        elif not text:
            text = "a finite number"
        if self.none is not None:
            text += f" (or None for {self.none})"
        return text


def positive(none: str | None = None) -> Bound:
    """``> 0``."""
    return Bound(0.0, lo_open=True, none=none)


def non_negative(none: str | None = None) -> Bound:
    """``>= 0``."""
    return Bound(0.0, none=none)


def at_least(lo: float, none: str | None = None) -> Bound:
    """``>= lo``."""
    return Bound(lo, none=none)


def between(
    lo: float,
    hi: float,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    none: str | None = None,
) -> Bound:
    """``lo <= x <= hi`` (either end open on request)."""
    return Bound(lo, hi, lo_open, hi_open, none)


def finite(none: str | None = None) -> Bound:
    """Any finite number (for fields whose every finite value means something)."""
    return Bound(none=none)


def _numeric_kind(tp: Any) -> tuple[type, bool] | None:
    """``(int or float, is_tuple)`` for a numeric annotation, else ``None``."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _numeric_kind(args[0]) if len(args) == 1 else None
    if tp in (int, float):
        return tp, False
    if origin is tuple:
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        if args and all(a in (int, float) for a in args):
            return (int if all(a is int for a in args) else float), True
    return None


@functools.cache
def numeric_fields(cls: type) -> dict[str, tuple[type, bool]]:
    """The numeric fields of the dataclass ``cls``: name -> ``(int or float, is_tuple)``, for
    fields annotated ``int``, ``float``, a tuple of those, or one of these or ``None``."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        kind = _numeric_kind(hints[f.name])
        if kind is not None:
            out[f.name] = kind
    return out


def _check_number(name: str, value: Any, integer: bool, bound: Bound) -> None:
    ok = not isinstance(value, bool) and isinstance(
        value, numbers.Integral if integer else numbers.Real
    )
    if not (ok and bound.contains(float(value))):
        raise ValueError(f"{name} must be {bound.describe(integer)}, got {value!r}")


def check_bounds(config: Any, bounds: Mapping[str, Bound]) -> None:
    """Check every numeric field of the dataclass instance ``config`` against ``bounds``.

    Args:
        config: a dataclass instance (call this from its ``__post_init__``).
        bounds: field name -> :class:`Bound`; must name every numeric field (see
            :func:`numeric_fields`) and nothing else. A tuple field's bound holds for each
            element.

    Raises:
        ValueError: a value outside its bound, NaN, an infinity, ``None`` where the field
            does not accept it, or a non-integer in an integer field; the message names the
            field (``noise_sigma[1]`` for a tuple element), the accepted values and the value.
        TypeError: ``bounds`` misses a numeric field or names another one (a programming
            error in the config class).
    """
    fields = numeric_fields(type(config))
    if set(fields) != set(bounds):
        raise TypeError(
            f"{type(config).__name__}: bounds table must name exactly the numeric fields "
            f"{sorted(fields)}; missing {sorted(set(fields) - set(bounds))}, extra "
            f"{sorted(set(bounds) - set(fields))}"
        )
    for name, bound in bounds.items():
        kind, is_tuple = fields[name]
        integer = kind is int
        value = getattr(config, name)
        if value is None:
            if bound.none is None:
                what = f"a sequence of numbers each {bound.describe(integer)}" if is_tuple else None
                raise ValueError(f"{name} must be {what or bound.describe(integer)}, got None")
            continue
        if is_tuple:
            if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)):
                raise ValueError(
                    f"{name} must be a sequence of numbers each {bound.describe(integer)}, "
                    f"got {value!r}"
                )
            for i, item in enumerate(value):
                _check_number(f"{name}[{i}]", item, integer, bound)
        else:
            _check_number(name, value, integer, bound)
