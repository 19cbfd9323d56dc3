"""Paired comparisons: does method A solve more of the same episodes than method B?

Two methods of a suite run the same jobs: the same vehicle, scene, terrain seed and episode
seed. On the episodes both ran (the *pairs*), the counts ``b`` (A succeeds, B does not) and
``c`` (B succeeds, A does not) carry the difference; episodes both solve or both fail do not.
The exact two-sided McNemar test is the binomial sign test of ``b`` of ``b + c`` against 1/2
(:func:`scipy.stats.binomtest`); ``p = 1`` when ``b + c = 0``. "A beats B" is stated only where
``p < alpha`` (default 0.05) and ``b > c``. An episode only one of the two methods ran is
*unpaired*: left out of the test and counted.

Success is ``outcome == "success"``; an ``error`` row is a failure, as in the rate tables.
Groups: per vehicle, all scenes pooled (``scene = "all"``), and per vehicle and scene (each
fixed scene; each procedural scene, e.g. ``random`` or a difficulty tier, pools its terrains).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from scipy.stats import binomtest

from scate_gym.config import check_keys

__all__ = [
    "ALL_SCENES",
    "PairedComparison",
    "compare_markdown",
    "comparison_settings",
    "episode_id",
    "mcnemar_exact_p",
    "paired_comparisons",
]

ALL_SCENES = "all"
"""The ``scene`` of a comparison over every scene of a vehicle."""

EpisodeId = tuple[str, str, str, str]


def episode_id(row: dict[str, str]) -> EpisodeId:
    """``(vehicle, scene, terrain_seed, seed)`` of a ``results.csv`` row: what two methods'
    episodes share when they are the same episode."""
    return (row["vehicle"], row["scene"], row.get("terrain_seed", "") or "", row["seed"])


def mcnemar_exact_p(b: int, c: int) -> float:
    """Exact two-sided McNemar p-value of the discordant counts ``b`` and ``c`` (a binomial
    test of ``b`` successes in ``b + c`` trials at 1/2); 1.0 when ``b + c = 0``.

    Raises:
        ValueError: a negative or non-integer count.
    """
    for name, v in (("b", b), ("c", c)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
    if b + c == 0:
        return 1.0
    return float(min(1.0, binomtest(b, b + c, 0.5, alternative="two-sided").pvalue))


@dataclass(frozen=True)
class PairedComparison:
    """``method`` against ``reference`` on one vehicle's paired episodes of ``scene``.

    Attributes:
        pairs: episodes both methods ran; both + only_method + only_reference + neither.
        only_method: ``b``, episodes ``method`` solves and ``reference`` does not.
        only_reference: ``c``, episodes ``reference`` solves and ``method`` does not.
        unpaired_method, unpaired_reference: episodes only that method ran (left out).
        p_value: exact two-sided McNemar p of ``(b, c)``.
        alpha: the level the verdict used.
    """

    vehicle: str
    scene: str
    method: str
    reference: str
    pairs: int
    both: int
    only_method: int
    only_reference: int
    neither: int
    unpaired_method: int
    unpaired_reference: int
    p_value: float
    alpha: float

    @property
    def winner(self) -> str | None:
        """The method that solves more of the pairs, where ``p_value < alpha``; else None."""
        if self.p_value >= self.alpha or self.only_method == self.only_reference:
            return None
        return self.method if self.only_method > self.only_reference else self.reference

    @property
    def verdict(self) -> str:
        """``"A beats B"``, or ``"no difference at p < alpha"`` (Markdown-free)."""
        w = self.winner
        if w is None:
            return f"no difference at p < {self.alpha:g}"
        loser = self.reference if w == self.method else self.method
        return f"{w} beats {loser}"

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "winner": self.winner, "verdict": self.verdict}


def _success(row: dict[str, str]) -> bool:
    return row.get("outcome") == "success"


def paired_comparisons(
    rows: Iterable[dict[str, str]],
    *,
    reference: str = "scate",
    methods: Sequence[str] | None = None,
    vehicles: Sequence[str] | None = None,
    alpha: float = 0.05,
    by_scene: bool = True,
) -> list[PairedComparison]:
    """Every method against ``reference``, per vehicle (all scenes) and, with ``by_scene``,
    per vehicle and scene.

    Args:
        rows: ``results.csv`` rows (``vehicle``, ``scene``, ``terrain_seed``, ``method``,
            ``seed``, ``outcome``).
        reference: the method the others are compared with.
        methods: the methods to compare, in this order (default: every method of ``rows`` but
            the reference, in order of appearance); one without rows of a vehicle is left out
            for that vehicle.
        vehicles: the vehicles, in this order (default: order of appearance).
        alpha: level of the test, in (0, 1).
        by_scene: also one comparison per scene.

    Returns:
        One :class:`PairedComparison` per (vehicle, scene group, method) where both the method
        and the reference have rows; none for a vehicle without reference rows.

    Raises:
        ValueError: ``alpha`` outside (0, 1), or the same episode twice for one method.
    """
    if not (isinstance(alpha, float | int) and math.isfinite(alpha) and 0.0 < alpha < 1.0):
        raise ValueError(f"alpha must be a number in (0, 1), got {alpha!r}")
    outcome: dict[tuple[str, str], dict[EpisodeId, bool]] = defaultdict(dict)
    for r in rows:
        eid = episode_id(r)
        cell = outcome[(r["vehicle"], r["method"])]
        if eid in cell:
            raise ValueError(
                f"episode {eid} of method {r['method']!r} appears twice; rows must be one per "
                "episode (a results.csv of one folder)"
            )
        cell[eid] = _success(r)
    seen_vehicles = list(dict.fromkeys(v for v, _ in outcome))
    seen_methods = list(dict.fromkeys(m for _, m in outcome))
    vehicle_order = list(vehicles) if vehicles is not None else seen_vehicles
    method_order = list(methods) if methods is not None else seen_methods
    out: list[PairedComparison] = []
    for v in vehicle_order:
        ref = outcome.get((v, reference))
        if not ref:
            continue
        scenes = list(dict.fromkeys(e[1] for e in ref))
        for m in method_order:
            if m == reference or (v, m) not in outcome:
                continue
            mine = outcome[(v, m)]
            groups = [(ALL_SCENES, None)] + ([(s, s) for s in scenes] if by_scene else [])
            for label, scene in groups:
                a = {e: ok for e, ok in mine.items() if scene is None or e[1] == scene}
                b = {e: ok for e, ok in ref.items() if scene is None or e[1] == scene}
                if not a:
                    continue
                shared = a.keys() & b.keys()
                both = sum(a[e] and b[e] for e in shared)
                only_a = sum(a[e] and not b[e] for e in shared)
                only_b = sum(b[e] and not a[e] for e in shared)
                out.append(
                    PairedComparison(
                        vehicle=v,
                        scene=label,
                        method=m,
                        reference=reference,
                        pairs=len(shared),
                        both=both,
                        only_method=only_a,
                        only_reference=only_b,
                        neither=len(shared) - both - only_a - only_b,
                        unpaired_method=len(a.keys() - shared),
                        unpaired_reference=len(b.keys() - shared),
                        p_value=mcnemar_exact_p(only_a, only_b),
                        alpha=float(alpha),
                    )
                )
    return out


def compare_markdown(
    comparisons: Sequence[PairedComparison],
    *,
    reference: str,
    alpha: float,
    vehicles_without_reference: Sequence[str] = (),
) -> list[str]:
    """The ``## Paired comparisons`` section of ``summary.md`` (its lines; none without
    comparisons and without vehicles to name)."""
    if not comparisons and not vehicles_without_reference:
        return []
    lines = [
        f"## Paired comparisons against `{reference}`",
        "",
        f"Each method against `{reference}` on the episodes both ran (same vehicle, scene, "
        f"terrain and seed): `{reference} only` and `method only` count the pairs one of them "
        "solves and the other not, p is the exact two-sided McNemar test (binomial sign test) "
        f"of those two counts, and a method *beats* the other only where p < {alpha:g}. "
        "Unpaired episodes (one of the two lacks them) are left out and counted.",
        "",
    ]
    for v in vehicles_without_reference:
        lines += [f"- {v}: no `{reference}` rows, nothing compared.", ""]
    by_vehicle: dict[str, list[PairedComparison]] = defaultdict(list)
    for c in comparisons:
        by_vehicle[c.vehicle].append(c)
    for v, group in by_vehicle.items():
        lines += [
            f"### {v}",
            "",
            f"| method | scene | pairs | both | method only | {reference} only | neither | "
            "unpaired (method / ref) | p | verdict |",
            "| " + " | ".join(["---"] * 10) + " |",
        ]
        for c in group:
            verdict = f"**{c.verdict}**" if c.winner else c.verdict
            lines.append(
                f"| {c.method} | {c.scene} | {c.pairs} | {c.both} | {c.only_method} | "
                f"{c.only_reference} | {c.neither} | {c.unpaired_method} / "
                f"{c.unpaired_reference} | {c.p_value:.3g} | {verdict} |"
            )
        lines.append("")
    return lines


def comparison_settings(suite: dict[str, Any]) -> tuple[str, float]:
    """``(reference, alpha)`` of the paired comparisons: the suite's ``[compare]`` table
    (``reference``, ``alpha``), default ``("scate", 0.05)``.

    Raises:
        ValueError: an unknown key, a reference that is no string, alpha outside (0, 1).
    """
    table = suite.get("compare") or {}
    if not isinstance(table, dict):
        raise ValueError("the suite's compare must be a table: [compare] reference, alpha")
    check_keys(table, ("reference", "alpha"), "[compare]")
    reference = table.get("reference", "scate")
    alpha = table.get("alpha", 0.05)
    if not isinstance(reference, str) or not reference:
        raise ValueError(f"[compare] reference must be a method name, got {reference!r}")
    if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not 0.0 < alpha < 1.0:
        raise ValueError(f"[compare] alpha must be a number in (0, 1), got {alpha!r}")
    return reference, float(alpha)
