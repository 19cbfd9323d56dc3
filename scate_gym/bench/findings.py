"""Findings: claims about a results folder, checked by rules a suite file can carry.

A rule is a table of the suite's ``[[findings]]`` array (or one of :data:`DEFAULT_RULES`, the
paper's four navigation findings and Table I's order, used when the suite names none). Two
kinds:

``kind = "compare"`` (the default): cell A against cell B on some scenes::

    [[findings]]
    id = "no_regression_impacts"
    statement = "Without regression the compact car rolls over or takes much larger impacts."
    scenes = ["scenario_1", "scenario_3"]
    a = { method = "no_regression", vehicle = "compact_car" }
    b = { method = "scate", vehicle = "compact_car" }
    per = "scene"            # "pooled" (default), "scene" or "vehicle": the units judged
    require = "all"          # "all" (default): every unit holds; "count": "n of m" reported
    combine = "any"          # "all" (default) or "any" of the tests, per unit
    tests = [
      { metric = "rollover", op = ">" },
      { metric = "peak_wheel_force_rel", op = ">", factor = 1.1 },
    ]

A cell is the rows of one vehicle and method on the unit's scenes (``scene`` of
``results.csv``: a fixed scene or a procedural one, ``random`` or a tier, all its terrains).
``a.vehicle`` / ``b.vehicle`` may be left out only with ``per = "vehicle"``: then each vehicle
of the rows is a unit. A test holds when ``A op factor * B + margin`` (``op`` one of ``>``,
``>=``, ``<``, ``<=``). A metric is an outcome (``success``, ``collision``, ``rollover``, ...:
the count over the cell's episodes), ``<outcome>_rate`` (the share), or a mean of
:class:`~scate_gym.bench.stats.CellStats` (``peak_wheel_force_rel``, ``mean_speed_mps``,
``bump_fraction``, ...). ``per = "pooled"`` pools the scenes where both cells have rows. A unit
whose cells lack rows or whose metric is undefined is skipped; a rule with no unit left is not
reported.

``kind = "table_order"``: the methods' order on a figure of a Table I JSON
(``scate-eval``'s ``results.json``: ``{"results": [{"vehicle", "method", <figure>: value}]}``)
per vehicle, strictly decreasing (``higher = false``: increasing); draws of one vehicle and
method are averaged::

    [[findings]]
    id = "table_i_order_vehicle_aware"
    kind = "table_order"
    statement = "Table I's order holds on the vehicle-aware labels."
    table = "benchmarks/results/model/results.json"   # relative to the working directory
    metric = "auroc_gt"
    order = ["scate", "nnpu", "soft_svdd", "svdd"]

Without the file, the rule reports one line saying it was skipped.
"""

from __future__ import annotations

import itertools
import json
import math
import operator
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scate_gym.bench.stats import CellStats
from scate_gym.config import check_keys

__all__ = [
    "DEFAULT_RULES",
    "FindingResult",
    "evaluate_findings",
    "finding_lines",
    "parse_rules",
    "resolve_table",
]

_OPS = {">": operator.gt, ">=": operator.ge, "<": operator.lt, "<=": operator.le}
_PER = ("pooled", "scene", "vehicle")
_REQUIRE = ("all", "count")
_COMBINE = ("all", "any")
_COMPARE_KEYS = {
    "id",
    "kind",
    "statement",
    "scenes",
    "a",
    "b",
    "per",
    "require",
    "combine",
    "tests",
}
_TABLE_KEYS = {"id", "kind", "statement", "table", "metric", "order", "higher", "vehicles"}
_TEST_KEYS = {"metric", "op", "factor", "margin"}
_SCENARIOS = ["scenario_1", "scenario_2", "scenario_3", "scenario_4"]

DEFAULT_RULES: tuple[dict[str, Any], ...] = (
    {
        "id": "no_classification_collides",
        "statement": "Without classification the compact car collides with the bushes or "
        "shrubs (at the start and in scenario 2) where ScaTE does not.",
        "scenes": _SCENARIOS,
        "a": {"method": "no_classification", "vehicle": "compact_car"},
        "b": {"method": "scate", "vehicle": "compact_car"},
        "tests": [{"metric": "collision", "op": ">"}],
    },
    {
        "id": "no_regression_impacts",
        "statement": "Without regression the compact car rolls over or takes much larger "
        "impacts on scenarios 1 and 3.",
        "scenes": ["scenario_1", "scenario_3"],
        "a": {"method": "no_regression", "vehicle": "compact_car"},
        "b": {"method": "scate", "vehicle": "compact_car"},
        "per": "scene",
        "combine": "any",
        "tests": [
            {"metric": "rollover", "op": ">"},
            {"metric": "peak_wheel_force_rel", "op": ">", "factor": 1.1},
        ],
    },
    {
        "id": "wheel_impact_gentler",
        "statement": "`wheel_impact` takes lower wheel impacts than `scate` on scenario 4, at a "
        "lower speed.",
        "scenes": ["scenario_4"],
        "a": {"method": "wheel_impact"},
        "b": {"method": "scate"},
        "per": "vehicle",
        "require": "count",
        "tests": [
            {"metric": "peak_wheel_force_rel", "op": "<"},
            {"metric": "mean_speed_mps", "op": "<"},
        ],
    },
    {
        "id": "vehicles_differ_on_bumps",
        "statement": "The vehicles take different paths on scenario 1: the 6x6 crosses the "
        "tough bumps the compact car goes around.",
        "scenes": ["scenario_1"],
        "a": {"method": "scate", "vehicle": "offroad_6x6"},
        "b": {"method": "scate", "vehicle": "compact_car"},
        "tests": [{"metric": "bump_fraction", "op": ">", "margin": 0.02}],
    },
    {
        "id": "table_i_order_vehicle_aware",
        "kind": "table_order",
        "statement": "Table I's order (ScaTE > nnPU > soft SVDD > SVDD on AUROC) holds on the "
        "vehicle-aware labels.",
        "table": "benchmarks/results/model/results.json",
        "metric": "auroc_gt",
        "order": ["scate", "nnpu", "soft_svdd", "svdd"],
    },
)
"""The rules used when a suite names none: the paper's navigation findings (Sec. IV-C) and
Table I's order on each vehicle's own ground truth."""


@dataclass(frozen=True)
class FindingResult:
    """One rule checked against the rows.

    Attributes:
        id, statement: the rule's.
        verdict: ``"reproduced"``, ``"not reproduced"``, ``"partly reproduced"`` (``require =
            "count"``, some units hold) or ``"skipped"`` (a table rule without its file).
        held, units: units that hold, units judged.
        details: one text per unit: the figures compared.
        rule_text: the rule in words (for a skipped rule: why it was skipped).
        unit_name: ``"vehicles"`` or ``"scenes"`` where the verdict is a count of units.
    """

    id: str
    statement: str
    verdict: str
    held: int
    units: int
    details: tuple[str, ...] = ()
    rule_text: str = ""
    unit_name: str = field(default="", compare=False)

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "statement": self.statement,
            "verdict": self.verdict,
            "held": self.held,
            "units": self.units,
            "details": list(self.details),
            "rule": self.rule_text,
        }

    def markdown(self) -> str:
        """The finding as one Markdown paragraph (no list number)."""
        if self.verdict == "skipped":
            return f"*{self.statement}* Skipped: {self.rule_text}."
        text = f"*{self.statement}* " + "; ".join(self.details)
        if self.unit_name:
            word = f"**Reproduced for {self.held} of {self.units} {self.unit_name}.**"
        else:
            word = f"**{self.verdict.capitalize()}.**"
        return f"{text}. Rule: {self.rule_text}. {word}"


def _choice(rule: Mapping[str, Any], key: str, valid: Sequence[str], where: str) -> str:
    value = rule.get(key, valid[0])
    if value not in valid:
        raise ValueError(f"{where}: {key} = {value!r}; valid values are {list(valid)}")
    return str(value)


def parse_rules(raw: Sequence[Mapping[str, Any]] | None, where: str = "findings") -> list[dict]:
    """Check and normalise finding rules (the suite's ``findings`` list; None: the defaults).

    Raises:
        ValueError: a rule with an unknown key, a missing or mistyped field, or a bad choice;
            the message names the rule and the valid keys or values.
    """
    rules = DEFAULT_RULES if raw is None else raw
    if not isinstance(rules, Sequence) or isinstance(rules, str):
        raise ValueError(f"{where} must be a list of tables ([[findings]])")
    out, ids = [], set()
    for i, rule in enumerate(rules):
        w = f"{where}[{i}]"
        if not isinstance(rule, Mapping):
            raise ValueError(f"{w} must be a table")
        for key in ("id", "statement"):
            if not isinstance(rule.get(key), str) or not rule[key]:
                raise ValueError(f"{w}: {key} must be a non-empty string")
        w = f"{where}[{i}] ({rule['id']})"
        if rule["id"] in ids:
            raise ValueError(f"{w}: id {rule['id']!r} is used twice")
        ids.add(rule["id"])
        kind = _choice(rule, "kind", ("compare", "table_order"), w)
        if kind == "table_order":
            check_keys(rule, _TABLE_KEYS, w)
            order = rule.get("order")
            if not (
                isinstance(order, list)
                and len(order) >= 2
                and all(isinstance(m, str) for m in order)
            ):
                raise ValueError(f"{w}: order must be a list of at least two method names")
            if not isinstance(rule.get("metric"), str):
                raise ValueError(f"{w}: metric must be a figure name of the Table I JSON")
            out.append({"kind": kind, "higher": True, "table": None, **rule})
            continue
        check_keys(rule, _COMPARE_KEYS, w)
        scenes = rule.get("scenes")
        if not (isinstance(scenes, list) and scenes and all(isinstance(s, str) for s in scenes)):
            raise ValueError(f"{w}: scenes must be a non-empty list of scene names")
        per = _choice(rule, "per", _PER, w)
        for side in ("a", "b"):
            cell = rule.get(side)
            if not isinstance(cell, Mapping) or not isinstance(cell.get("method"), str):
                raise ValueError(f"{w}: {side} must be a table with a method (and a vehicle)")
            check_keys(cell, {"method", "vehicle"}, f"{w}.{side}")
            if "vehicle" not in cell and per != "vehicle":
                raise ValueError(f"{w}: {side}.vehicle is required unless per = 'vehicle'")
        tests = rule.get("tests")
        if not (isinstance(tests, list) and tests):
            raise ValueError(f"{w}: tests must be a non-empty list of {{metric, op}} tables")
        norm_tests = []
        for j, t in enumerate(tests):
            tw = f"{w}.tests[{j}]"
            if not isinstance(t, Mapping):
                raise ValueError(f"{tw} must be a table")
            check_keys(t, _TEST_KEYS, tw)
            if not isinstance(t.get("metric"), str):
                raise ValueError(f"{tw}: metric must be a name")
            op = _choice(t, "op", tuple(_OPS), tw)
            factor, margin = t.get("factor", 1.0), t.get("margin", 0.0)
            for name, v in (("factor", factor), ("margin", margin)):
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise ValueError(f"{tw}: {name} must be a finite number, got {v!r}")
            norm_tests.append({"metric": t["metric"], "op": op, "factor": factor, "margin": margin})
        out.append(
            {
                "kind": kind,
                "id": rule["id"],
                "statement": rule["statement"],
                "scenes": list(scenes),
                "a": dict(rule["a"]),
                "b": dict(rule["b"]),
                "per": per,
                "require": _choice(rule, "require", _REQUIRE, w),
                "combine": _choice(rule, "combine", _COMBINE, w),
                "tests": norm_tests,
            }
        )
    return out


def _metric(stats: Any, name: str) -> float | None:
    if name in stats.counts:
        return float(stats.counts[name])
    if name.endswith("_rate") and name[: -len("_rate")] in stats.counts:
        return stats.rate(name[: -len("_rate")])
    if name in stats.means:
        return stats.means[name]
    valid = sorted({*stats.counts, *(f"{o}_rate" for o in stats.counts), *stats.means})
    raise ValueError(f"unknown finding metric {name!r}; valid metrics are {valid}")


def _fmt(v: float | None, metric: str) -> str:
    if v is None:
        return "–"
    return f"{v:.0f}" if float(v).is_integer() and not metric.endswith("_rate") else f"{v:.3g}"


def _rule_words(rule: dict) -> str:
    parts = []
    for t in rule["tests"]:
        rhs = "B"
        if t["factor"] != 1.0:
            rhs = f"{t['factor']:g} x B"
        if t["margin"]:
            rhs += f" {'+' if t['margin'] > 0 else '-'} {abs(t['margin']):g}"
        parts.append(f"{t['metric']}: A {t['op']} {rhs}")
    joined = (" and " if rule["combine"] == "all" else " or ").join(parts)
    a, b = rule["a"], rule["b"]
    side = " ".join(f"{k}={a.get(k, 'each')}" for k in ("vehicle", "method"))
    other = " ".join(f"{k}={b.get(k, 'each')}" for k in ("vehicle", "method"))
    scope = {"pooled": "pooled over", "scene": "on each of", "vehicle": "per vehicle on"}
    req = "" if rule["require"] == "all" or rule["per"] == "pooled" else ", counted"
    return (
        f"A = {side}, B = {other}, {scope[rule['per']]} {', '.join(rule['scenes'])}: {joined}{req}"
    )


def _compare(rows: list[dict[str, str]], rule: dict) -> FindingResult | None:
    def cell(vehicle: str, method: str, scenes: Sequence[str]) -> list[dict[str, str]]:
        return [
            r
            for r in rows
            if r["vehicle"] == vehicle and r["method"] == method and r["scene"] in scenes
        ]

    a, b = rule["a"], rule["b"]
    if rule["per"] == "vehicle":
        vehicles = list(dict.fromkeys(r["vehicle"] for r in rows))
        units = [((a.get("vehicle", v), b.get("vehicle", v)), rule["scenes"], v) for v in vehicles]
    elif rule["per"] == "scene":
        units = [((a["vehicle"], b["vehicle"]), [s], s) for s in rule["scenes"]]
    else:
        units = [((a["vehicle"], b["vehicle"]), rule["scenes"], "")]
    held, judged, details = 0, 0, []
    for (va, vb), scenes, name in units:
        if rule["per"] == "pooled":
            scenes = [
                s for s in scenes if cell(va, a["method"], [s]) and cell(vb, b["method"], [s])
            ]
        ra, rb = cell(va, a["method"], scenes), cell(vb, b["method"], scenes)
        if not ra or not rb:
            continue
        sa, sb = CellStats(ra), CellStats(rb)
        values = [(t, _metric(sa, t["metric"]), _metric(sb, t["metric"])) for t in rule["tests"]]
        defined = [x is not None and y is not None for _, x, y in values]
        # "all": a unit with an undefined figure is not judged; "any": an undefined test fails
        if not (all(defined) if rule["combine"] == "all" else any(defined)):
            continue
        oks = [
            d and _OPS[t["op"]](x, t["factor"] * y + t["margin"])
            for d, (t, x, y) in zip(defined, values, strict=True)
        ]
        ok = all(oks) if rule["combine"] == "all" else any(oks)
        judged += 1
        held += ok
        figures = ", ".join(
            f"{t['metric']} {_fmt(x, t['metric'])} vs {_fmt(y, t['metric'])}" for t, x, y in values
        )
        label = name or ", ".join(scenes)
        details.append(f"{label} ({sa.n} vs {sb.n} episodes): {figures}")
    if judged == 0:
        return None
    if rule["require"] == "count" and rule["per"] != "pooled":
        verdict = (
            "reproduced" if held == judged else "partly reproduced" if held else "not reproduced"
        )
        unit = "vehicles" if rule["per"] == "vehicle" else "scenes"
    else:
        verdict = "reproduced" if held == judged else "not reproduced"
        unit = ""
    lead = (
        f"`{a['method']}`"
        + (f" ({a['vehicle']})" if "vehicle" in a else "")
        + f" vs `{b['method']}`"
        + (f" ({b['vehicle']})" if "vehicle" in b else "")
    )
    return FindingResult(
        rule["id"],
        rule["statement"],
        verdict,
        held,
        judged,
        (f"{lead}: " + details[0], *details[1:]),
        _rule_words(rule),
        unit,
    )


def resolve_table(path: str | Path) -> Path:
    """A Table I JSON path: as given when absolute or found from the working directory, else
    relative to the source checkout (the folder above the ``scate_gym`` package)."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    return Path(__file__).resolve().parents[2] / p


def _table_order(rule: dict, table: str | Path | None) -> FindingResult:
    given = table if table is not None else rule.get("table")
    path = resolve_table(given) if given else Path("")
    order, metric = list(rule["order"]), rule["metric"]
    words = (
        f"per vehicle, {metric} {'decreasing' if rule['higher'] else 'increasing'} strictly along "
        + " > ".join(order)
    )
    if not given or not path.is_file():
        where = f"at {given}" if given else "given (set the rule's table)"
        return FindingResult(
            rule["id"], rule["statement"], "skipped", 0, 0, (), f"no Table I JSON {where}"
        )
    try:
        data = json.loads(path.read_text())
        entries = data["results"] if isinstance(data, dict) else data
        values: dict[tuple[str, str], list[float]] = {}
        for e in entries:
            v = e.get(metric)
            if isinstance(v, int | float) and math.isfinite(v):
                values.setdefault((e["vehicle"], e["method"]), []).append(float(v))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        return FindingResult(
            rule["id"], rule["statement"], "skipped", 0, 0, (), f"unreadable {given}: {exc}"
        )
    vehicles = rule.get("vehicles") or list(dict.fromkeys(v for v, _ in values))
    held, judged, details = 0, 0, []
    for v in vehicles:
        means = [sum(values[(v, m)]) / len(values[(v, m)]) for m in order if (v, m) in values]
        if len(means) < len(order):
            continue
        pairs = list(itertools.pairwise(means))
        ok = all((x > y) if rule["higher"] else (x < y) for x, y in pairs)
        judged += 1
        held += ok
        details.append(
            f"{v}: " + ", ".join(f"{m} {x:.3f}" for m, x in zip(order, means, strict=True))
        )
    if judged == 0:
        return FindingResult(
            rule["id"],
            rule["statement"],
            "skipped",
            0,
            0,
            (),
            f"`{given}` has no {metric} of every method {order} for any vehicle",
        )
    verdict = "reproduced" if held == judged else "partly reproduced" if held else "not reproduced"
    return FindingResult(
        rule["id"],
        rule["statement"],
        verdict,
        held,
        judged,
        (f"{metric} from `{given}`: " + details[0], *details[1:]),
        words,
        "vehicles",
    )


def evaluate_findings(
    rows: list[dict[str, str]],
    rules: Sequence[Mapping[str, Any]] | None = None,
    *,
    table: str | Path | None = None,
) -> list[FindingResult]:
    """Check ``rules`` (default :data:`DEFAULT_RULES`) against ``results.csv`` rows.

    Args:
        rows: the rows.
        rules: rule tables (module docstring); parsed with :func:`parse_rules`.
        table: the Table I JSON for ``table_order`` rules, instead of their ``table`` path.

    Returns:
        One result per rule that could be judged, in rule order: ``compare`` rules whose cells
        have no rows are left out; a ``table_order`` rule without its file is ``skipped``.

    Raises:
        ValueError: a malformed rule, or a metric no cell has (listing the valid ones).
    """
    out: list[FindingResult] = []
    for rule in parse_rules(rules):
        if rule["kind"] == "table_order":
            out.append(_table_order(rule, table))
            continue
        result = _compare(rows, rule)
        if result is not None:
            out.append(result)
    return out


def finding_lines(results: Sequence[FindingResult]) -> list[str]:
    """Numbered Markdown lines of ``results``, one per finding."""
    return [f"{i}. {r.markdown()}" for i, r in enumerate(results, start=1)]
