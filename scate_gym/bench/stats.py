"""Rates and means of groups of ``results.csv`` rows: 95 % Wilson intervals, cell statistics.

Rates are over a group's episodes (``error`` episodes count in the denominator, as failures);
means are over the episodes that have the metric (time to goal over successes only).

Besides the outcomes, a group counts its *strike-free* successes (:data:`STRIKE_FREE`): episodes
that reach the goal without a single chassis strike (``chassis_strikes == 0``). An episode does
not end on a strike, so ``success`` rewards a vehicle that scrapes its underbody over bumps it
cannot clear; the vehicle-aware oracle avoids those by construction, so the strike-free rate
is the one to compare it on.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from scate_gym.bench.fields import METRIC_FIELDS

__all__ = ["OUTCOMES", "RATES", "STRIKE_FREE", "CellStats", "cell_stats", "wilson_interval"]


OUTCOMES = ("success", "rollover", "collision", "stuck", "timeout", "out_of_bounds", "error")

STRIKE_FREE = "strike_free"
"""Count of :class:`CellStats`: successes without a chassis strike (module docstring)."""

RATES = ("success", STRIKE_FREE, "rollover", "collision")
"""The rates ``CellStats.as_dict`` reports with their intervals."""


def wilson_interval(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a rate ``k / n`` (``(0, 1)`` for ``n = 0``).

    The interval always holds the rate itself and lies in ``[0, 1]`` (rounding would otherwise
    put the upper bound of ``k = n`` a hair below 1).
    """
    if n <= 0:
        return (0.0, 1.0)
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half)))


def _num(row: dict[str, str], key: str) -> float | None:
    text = row.get(key, "")
    if text in ("", None):
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


class CellStats:
    """Rates and means of a group of rows (one cell, or a pooled group)."""

    def __init__(self, rows: Sequence[dict[str, str]]) -> None:
        self.n = len(rows)
        self.counts = {o: sum(r["outcome"] == o for r in rows) for o in OUTCOMES}
        self.counts["other"] = self.n - sum(self.counts[o] for o in OUTCOMES)
        self.counts[STRIKE_FREE] = sum(
            r["outcome"] == "success" and _num(r, "chassis_strikes") == 0 for r in rows
        )
        self.means: dict[str, float | None] = {}
        skip = ("outcome", "success", "steps", "time_s", "barn_score")  # barn: below
        keys = [k for k in METRIC_FIELDS if k not in skip]
        for key in keys:
            values = [v for r in rows if (v := _num(r, key)) is not None]
            self.means[key] = float(np.mean(values)) if values else None
        speeds = [
            p / t
            for r in rows
            if (p := _num(r, "path_length_m")) is not None and (t := _num(r, "time_s"))
        ]
        self.means["mean_speed_mps"] = float(np.mean(speeds)) if speeds else None
        barn = [_num(r, "barn_score") or 0.0 for r in rows]  # error rows score 0
        self.means["barn_score"] = float(np.mean(barn)) if barn else None

    def rate(self, outcome: str) -> float:
        return self.counts[outcome] / self.n if self.n else 0.0

    def interval(self, outcome: str) -> tuple[float, float]:
        return wilson_interval(self.counts[outcome], self.n)

    def as_dict(self) -> dict[str, Any]:
        return {
            "episodes": self.n,
            "counts": dict(self.counts),
            "rates": {o: self.rate(o) for o in RATES},
            "ci95": {o: list(self.interval(o)) for o in RATES},
            "means": dict(self.means),
        }


def cell_stats(
    rows: Iterable[dict[str, str]], by: Sequence[str]
) -> dict[tuple[str, ...], CellStats]:
    """Group ``rows`` by the columns ``by`` (e.g. ``("vehicle", "method")``)."""
    groups: dict[tuple[str, ...], list[dict[str, str]]] = defaultdict(list)
    for r in rows:
        groups[tuple(r[k] for k in by)].append(r)
    return {k: CellStats(v) for k, v in groups.items()}
