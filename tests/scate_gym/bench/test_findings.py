"""Finding rules: the default rules give the verdicts of the hard-coded checks they replace,
on the committed quick results and on random made-up rows; rule syntax errors are named; the
Table I order rule reads a JSON or says it skipped."""

from __future__ import annotations

import csv
import json
import random
import re
from pathlib import Path

import pytest

from scate_gym.bench.findings import DEFAULT_RULES, evaluate_findings, parse_rules
from scate_gym.bench.report import CellStats, _fmt
from tests.scate_gym.bench.test_report import row

ROOT = Path(__file__).resolve().parents[3]
RESULTS = ROOT / "benchmarks" / "results"
NAV_RULES = [r for r in DEFAULT_RULES if r.get("kind", "compare") == "compare"]
ORDER = {
    "no_classification_collides": 1,
    "no_regression_impacts": 2,
    "wheel_impact_gentler": 3,
    "vehicles_differ_on_bumps": 4,
}

# ---- reference: the paper's findings as hand-written checks (the code the default rules
# stand for), kept verbatim so the declarative rules are tested against an independent version


def _cell(rows: list[dict[str, str]], vehicle: str, scene: str, method: str) -> CellStats | None:
    got = [
        r for r in rows if r["vehicle"] == vehicle and r["scene"] == scene and r["method"] == method
    ]
    return CellStats(got) if got else None


def _counts(s: CellStats | None, outcome: str) -> str:
    return "–" if s is None else f"{s.counts[outcome]}/{s.n}"


def legacy_paper_findings(rows: list[dict[str, str]]) -> list[str]:
    """Markdown lines checking the paper's qualitative findings (Sec. IV-C) against ``rows``.

    Each finding is stated, measured and marked *reproduced* or *not reproduced* by a fixed
    rule given in the text; a finding whose cells are missing is skipped. Impacts are the mean
    over episodes of the peak vertical wheel force / static load (``peak_wheel_force_rel``).
    """
    out: list[str] = []
    car = "compact_car"
    scenes = ("scenario_1", "scenario_2", "scenario_3", "scenario_4")

    # 1. no classification: collisions with bushes and shrubs (every start, and scenario 2)
    pairs = [
        (sc, _cell(rows, car, sc, "no_classification"), _cell(rows, car, sc, "scate"))
        for sc in scenes
    ]
    pairs = [(sc, a, b) for sc, a, b in pairs if a is not None and b is not None]
    if pairs:
        nc = sum(a.counts["collision"] for _, a, _ in pairs)
        sc_ = sum(b.counts["collision"] for _, _, b in pairs)
        n_a = sum(a.n for _, a, _ in pairs)
        n_b = sum(b.n for _, _, b in pairs)
        ok = nc > sc_
        detail = ", ".join(
            f"{sc}: {_counts(a, 'collision')} vs {_counts(b, 'collision')}" for sc, a, b in pairs
        )
        out.append(
            f"1. *Without classification the compact car collides with the bushes or shrubs "
            f"(at the start and in scenario 2) where ScaTE does not.* Collisions "
            f"`no_classification` vs `scate`: {nc}/{n_a} vs {sc_}/{n_b} ({detail}). Rule: more "
            f"collisions without classification. **{'Reproduced' if ok else 'Not reproduced'}.**"
        )
    # 2. no regression: rollover or much larger impacts on scenarios 1 and 3
    parts, verdicts = [], []
    for sc in ("scenario_1", "scenario_3"):
        a, b = _cell(rows, car, sc, "no_regression"), _cell(rows, car, sc, "scate")
        if a is None or b is None:
            continue
        pa, pb = a.means["peak_wheel_force_rel"], b.means["peak_wheel_force_rel"]
        bigger = pa is not None and pb is not None and pa > 1.1 * pb
        verdicts.append(a.counts["rollover"] > b.counts["rollover"] or bigger)
        parts.append(
            f"{sc}: rollovers {_counts(a, 'rollover')} vs {_counts(b, 'rollover')}, peak wheel "
            f"force {_fmt(pa)} vs {_fmt(pb)}"
        )
    if parts:
        ok = all(verdicts)
        out.append(
            "2. *Without regression the compact car rolls over or takes much larger impacts on "
            f"scenarios 1 and 3.* `no_regression` vs `scate`: {'; '.join(parts)}. Rule: more "
            "rollovers or a mean peak force over 1.1 x ScaTE's, on both scenarios. "
            f"**{'Reproduced' if ok else 'Not reproduced'}.**"
        )
    # 3. wheel impact: lower impacts than scate on scenario 4, at a lower speed
    parts, verdicts = [], []
    for v in dict.fromkeys(r["vehicle"] for r in rows):
        a, b = _cell(rows, v, "scenario_4", "wheel_impact"), _cell(rows, v, "scenario_4", "scate")
        if a is None or b is None:
            continue
        pa, pb = a.means["peak_wheel_force_rel"], b.means["peak_wheel_force_rel"]
        va, vb = a.means["mean_speed_mps"], b.means["mean_speed_mps"]
        if None in (pa, pb, va, vb):
            continue
        verdicts.append(pa < pb and va < vb)
        parts.append(
            f"{v}: peak force {_fmt(pa)} vs {_fmt(pb)}, speed {_fmt(va)} vs {_fmt(vb)} m/s"
        )
    if parts:
        n_ok = sum(verdicts)
        out.append(
            "3. *`wheel_impact` takes lower wheel impacts than `scate` on scenario 4, at a lower "
            f"speed.* `wheel_impact` vs `scate`: {'; '.join(parts)}. Rule: both lower. "
            f"**Reproduced for {n_ok} of {len(verdicts)} vehicles.**"
        )
    # 4. the vehicles take different paths on scenario 1 (the 6x6 over the bumps)
    fractions = {}
    for v in dict.fromkeys(r["vehicle"] for r in rows):
        s = _cell(rows, v, "scenario_1", "scate")
        if s is not None and s.means["bump_fraction"] is not None:
            fractions[v] = (s.means["bump_fraction"], s.means["path_ratio"])
    if len(fractions) >= 2:
        text = ", ".join(f"{v} {f:.3f} (path ratio {_fmt(r)})" for v, (f, r) in fractions.items())
        big, small = fractions.get("offroad_6x6"), fractions.get(car)
        ok = big is not None and small is not None and big[0] > small[0] + 0.02
        out.append(
            "4. *The vehicles take different paths on scenario 1: the 6x6 crosses the tough bumps "
            "the compact car goes around.* Share of the `scate` path over BUMP cells: "
            f"{text}. Rule: the 6x6's share exceeds the compact car's by more than 0.02. "
            f"**{'Reproduced' if ok else 'Not reproduced'}.**"
        )
    return out


def _legacy_verdicts(rows: list[dict[str, str]]) -> dict[int, str]:
    """Finding number -> "reproduced" / "not reproduced" / "n of m" of the legacy checks."""
    out = {}
    for line in legacy_paper_findings(rows):
        number = int(line.split(".", 1)[0])
        m = re.search(r"\*\*Reproduced for (\d+) of (\d+) vehicles\.\*\*", line)
        if m:
            out[number] = f"{m.group(1)} of {m.group(2)}"
        elif line.endswith("**Not reproduced.**"):
            out[number] = "not reproduced"
        else:
            assert line.endswith("**Reproduced.**"), line
            out[number] = "reproduced"
    return out


def _verdicts(rows: list[dict[str, str]]) -> dict[int, str]:
    out = {}
    for f in evaluate_findings(rows, NAV_RULES):
        out[ORDER[f.id]] = f"{f.held} of {f.units}" if f.id == "wheel_impact_gentler" else f.verdict
    return out


@pytest.mark.parametrize("folder", ["quick"])
def test_default_rules_agree_with_the_legacy_checks_on_committed_results(folder: str) -> None:
    path = RESULTS / folder / "results.csv"
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows, f"{path} has no rows"
    legacy = _legacy_verdicts(rows)
    assert len(legacy) >= 3  # both suites have scenario cells of scate and its ablations
    assert _verdicts(rows) == legacy


_METHODS = ("scate", "no_classification", "no_regression", "wheel_impact")
_VEHICLES = ("compact_car", "suv", "offroad_6x6")
_SCENES = ("scenario_1", "scenario_2", "scenario_3", "scenario_4")
_OUTCOMES = ("success", "success", "collision", "rollover", "stuck")


def _random_rows(rng: random.Random) -> list[dict[str, str]]:
    rows = []
    for v in _VEHICLES:
        for sc in _SCENES:
            for m in _METHODS:
                if rng.random() < 0.25:
                    continue  # an absent cell
                for seed in range(rng.randint(1, 3)):
                    rows.append(
                        row(
                            v,
                            sc,
                            m,
                            seed,
                            rng.choice(_OUTCOMES),
                            peak_wheel_force_rel=rng.choice((1.2, 1.4, 1.5, 1.6, 1.7)),
                            bump_fraction=rng.choice((0.0, 0.01, 0.03, 0.1)),
                            time_s=rng.choice((8.0, 10.0, 12.0)),
                        )
                    )
    return rows


@pytest.mark.parametrize("draw", range(60))
def test_default_rules_agree_with_the_legacy_checks_on_made_up_rows(draw: int) -> None:
    rows = _random_rows(random.Random(draw))
    legacy, new = _legacy_verdicts(rows), _verdicts(rows)
    both = all(_cell(rows, v, "scenario_1", "scate") for v in ("compact_car", "offroad_6x6"))
    if not both:
        # one deliberate difference: the legacy check called finding 4 "not reproduced" when
        # the 6x6's or the car's cell was missing; the rule leaves a finding without its cells out
        legacy.pop(4, None)
        assert 4 not in new
    assert new == legacy


def test_a_rule_reports_its_figures_and_a_count_rule_says_n_of_m() -> None:
    rows = []
    for v, peak in (("suv", 1.2), ("offroad_6x6", 1.8)):
        rows += [
            row(
                v,
                "scenario_4",
                "wheel_impact",
                0,
                "success",
                peak_wheel_force_rel=peak,
                time_s=12.0,
            ),
            row(v, "scenario_4", "scate", 0, "success", peak_wheel_force_rel=1.5, time_s=10.0),
        ]
    (f,) = evaluate_findings(rows, [r for r in NAV_RULES if r["id"] == "wheel_impact_gentler"])
    assert (f.held, f.units, f.verdict) == (1, 2, "partly reproduced")
    text = f.markdown()
    assert "**Reproduced for 1 of 2 vehicles.**" in text
    assert "peak_wheel_force_rel 1.2 vs 1.5" in text and "mean_speed_mps 4.17 vs 5" in text


def test_custom_rules_with_rates_margins_and_any() -> None:
    rows = [row("suv", "random", "geometric", s, "success" if s < 3 else "stuck") for s in range(4)]
    rows += [row("suv", "random", "scate", s, "success" if s < 1 else "stuck") for s in range(2)]
    rule = {
        "id": "geometric_solves_more",
        "statement": "The geometric planner solves more random terrains.",
        "scenes": ["random"],
        "a": {"method": "geometric", "vehicle": "suv"},
        "b": {"method": "scate", "vehicle": "suv"},
        "tests": [{"metric": "success_rate", "op": ">", "margin": 0.2}],
    }
    (f,) = evaluate_findings(rows, [rule])  # 0.75 > 0.5 + 0.2
    assert f.verdict == "reproduced" and "success_rate 0.75 vs 0.5" in f.markdown()
    rule["tests"] = [{"metric": "success_rate", "op": ">", "margin": 0.3}]
    assert evaluate_findings(rows, [rule])[0].verdict == "not reproduced"
    rule["combine"] = "any"
    rule["tests"].append({"metric": "success", "op": ">="})  # 3 >= 1
    assert evaluate_findings(rows, [rule])[0].verdict == "reproduced"
    rule["scenes"] = ["scenario_9"]
    assert evaluate_findings(rows, [rule]) == []  # no cells: not reported


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"colour": "red"}, r"unknown key\(s\) \['colour'\]; valid keys are"),
        ({"per": "terrain"}, r"per = 'terrain'; valid values are \['pooled', 'scene', 'vehicle'\]"),
        ({"tests": [{"metric": "collision", "op": "=="}]}, r"op = '=='; valid values"),
        ({"tests": [{"metric": "collision", "factor": "big"}]}, "factor must be a finite number"),
        ({"a": {"method": "scate"}}, r"a.vehicle is required unless per = 'vehicle'"),
        ({"scenes": []}, "scenes must be a non-empty list"),
        ({"kind": "table"}, r"kind = 'table'; valid values are \['compare', 'table_order'\]"),
    ],
)
def test_malformed_rules_are_named(change: dict, message: str) -> None:
    rule = {**DEFAULT_RULES[0], **change}
    with pytest.raises(ValueError, match=message):
        parse_rules([rule])
    with pytest.raises(ValueError, match="used twice"):
        parse_rules([DEFAULT_RULES[0], DEFAULT_RULES[0]])


def test_an_unknown_metric_lists_the_valid_ones() -> None:
    rows = [row("suv", "s", "a", 0, "success"), row("suv", "s", "b", 0, "success")]
    rule = {
        "id": "x",
        "statement": "x",
        "scenes": ["s"],
        "a": {"method": "a", "vehicle": "suv"},
        "b": {"method": "b", "vehicle": "suv"},
        "tests": [{"metric": "smoothness", "op": ">"}],
    }
    with pytest.raises(ValueError, match=r"unknown finding metric 'smoothness'.*peak_wheel"):
        evaluate_findings(rows, [rule])


def _table_rule() -> dict:
    return next(r for r in DEFAULT_RULES if r.get("kind") == "table_order")


def test_table_order_reads_a_table_i_json_and_skips_without_one(tmp_path: Path) -> None:
    figures = {
        "compact_car": {"scate": 0.95, "nnpu": 0.9, "soft_svdd": 0.8, "svdd": 0.5},
        "suv": {"scate": 0.9, "nnpu": 0.95, "soft_svdd": 0.8, "svdd": 0.5},
    }
    entries = [
        {"vehicle": v, "method": m, "auroc_gt": x, "auroc": 0.5}
        for v, ms in figures.items()
        for m, x in ms.items()
    ]
    entries.append({"vehicle": "suv", "method": "svdd", "auroc_gt": float("nan")})
    table = tmp_path / "results.json"
    table.write_text(json.dumps({"results": entries}))
    (f,) = evaluate_findings([], [_table_rule()], table=table)
    assert (f.held, f.units, f.verdict) == (1, 2, "partly reproduced")
    assert "compact_car: scate 0.950, nnpu 0.900" in f.markdown()
    (f,) = evaluate_findings([], [_table_rule()], table=tmp_path / "absent.json")
    assert f.verdict == "skipped" and "no Table I JSON at" in f.markdown()
    table.write_text(json.dumps({"results": [{"vehicle": "suv", "method": "scate", "auroc": 1}]}))
    (f,) = evaluate_findings([], [_table_rule()], table=table)
    assert f.verdict == "skipped" and "has no auroc_gt of every method" in f.markdown()
