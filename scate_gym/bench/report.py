"""Tables and plots of a results folder: ``summary.md``, ``summary.json``, PNGs.

Rates are over a cell's episodes with 95 % Wilson score intervals (exact enough for the 5-100
episodes of a cell, and never outside [0, 1]); means are over the episodes that have the
metric (time to goal over successes only). ``error`` episodes count in the denominator of every
rate, as failures.

- ``summary.md``: per vehicle, methods as rows (all scenes pooled); then per scene, vehicle x
  method rows with the quantities the paper's findings are about (collisions, rollovers, wheel
  impacts, speed, share of the path over bumps).
- ``paths_<scene>.png``: per fixed-layout scene, every method's and vehicle's paths over the
  terrain's semantic map (the paper's figure 5), one panel per vehicle.
- ``rates.png``: success, rollover and collision rate per method and vehicle, with intervals.

Provenance: every row names the sha256 of the checkpoint and policy its agent read
(:mod:`scate_gym.bench.digests`). Per vehicle and method the report compares them with the
shipped files: a method whose rows name another file is marked *stale* in the tables (a
warning), one whose rows name no digest (a ``results.csv`` from before the digest columns)
*digest unknown*; rows of one method made with different files are refused
(:class:`MixedDigestsError`) unless ``allow_mixed_digests``. The tables are written before the
charts, so a failing chart never loses them.
"""

from __future__ import annotations

import io
import json
import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from scate_gym.bench.digests import DigestAudit, audit_digests
from scate_gym.bench.store import (
    MANIFEST,
    METRIC_FIELDS,
    ResultsStore,
    path_file,
    suite_from_manifest,
)
from scate_gym.io import atomic_write_bytes
from scate_gym.semantics import SemanticClass

if TYPE_CHECKING:
    from collections.abc import Callable

__all__ = [
    "CellStats",
    "MixedDigestsError",
    "audit_folder",
    "cell_stats",
    "paper_findings",
    "wilson_interval",
    "write_report",
]


class MixedDigestsError(ValueError):
    """Rows of one method were made with different checkpoints or policies."""


OUTCOMES = ("success", "rollover", "collision", "stuck", "timeout", "out_of_bounds", "error")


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
            "rates": {o: self.rate(o) for o in ("success", "rollover", "collision")},
            "ci95": {o: list(self.interval(o)) for o in ("success", "rollover", "collision")},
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


def _fmt(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _rate(stats: CellStats, outcome: str) -> str:
    lo, hi = stats.interval(outcome)
    return f"{stats.rate(outcome):.2f} [{lo:.2f}, {hi:.2f}]"


def summary_markdown(
    rows: list[dict[str, str]],
    suite: dict[str, Any],
    *,
    command: str | None = None,
    version: str | None = None,
    audit: DigestAudit | None = None,
) -> str:
    """The ``summary.md`` text of ``rows`` (``results.csv`` rows) of ``suite`` (its dict).

    ``audit`` (default: :func:`~scate_gym.bench.digests.audit_digests` of ``rows``) marks the
    methods whose rows were made with files other than the shipped ones.
    """
    if audit is None:
        audit = audit_digests(rows, suite.get("methods"))

    def label(vehicle: str, method: str) -> str:
        mark = audit.mark(vehicle, method)
        return f"{method} ({mark})" if mark else method

    methods = list(suite["methods"])
    vehicles = list(suite["vehicles"])
    lines = [f"# scate-bench `{suite['name']}` results", ""]
    if suite.get("description"):
        lines += [suite["description"], ""]
    if command:
        lines += [f"Made by `{command}`" + (f" with scate-gym {version}." if version else "."), ""]
    per_terrain = suite.get("random_seeds") or len(suite["seeds"])
    total = (
        len(suite["vehicles"])
        * (len(suite["scenes"]) * len(suite["seeds"]) + suite["random_scenes"] * per_terrain)
        * len(suite["methods"])
    )
    lines += [
        f"{len(rows)} of the suite's {total} episodes are in `results.csv`. Rates are over "
        "the episodes of a row with 95 % Wilson intervals; `error` episodes count as failures. "
        "Time to goal is the mean over successes; forces are relative to the static wheel load; "
        "BARN = success x OT / clip(AT, 2 OT, 8 OT).",
        "",
    ]
    head = (
        "| method | episodes | success | rollover | collision | stuck / timeout / out / error "
        "| time to goal [s] | path ratio | mean abs roll [deg] | mean wheel force | "
        "peak wheel force | BARN |"
    )
    sep = "| " + " | ".join(["---"] * 12) + " |"
    by_vm = cell_stats(rows, ("vehicle", "method"))
    for v in vehicles:
        present = [m for m in methods if (v, m) in by_vm]
        if not present:
            continue
        lines += [f"## {v}", "", head, sep]
        for m in present:
            s = by_vm[(v, m)]
            c = s.counts
            lines.append(
                f"| {label(v, m)} | {s.n} | {_rate(s, 'success')} | {_rate(s, 'rollover')} | "
                f"{_rate(s, 'collision')} | {c['stuck']} / {c['timeout']} / "
                f"{c['out_of_bounds']} / {c['error']} | {_fmt(s.means['time_to_goal_s'], 1)} | "
                f"{_fmt(s.means['path_ratio'])} | {_fmt(s.means['mean_abs_roll_deg'], 1)} | "
                f"{_fmt(s.means['mean_wheel_force_rel'])} | "
                f"{_fmt(s.means['peak_wheel_force_rel'])} | {_fmt(s.means['barn_score'])} |"
            )
        lines.append("")
    by_svm = cell_stats(rows, ("scene", "vehicle", "method"))
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    from scate_gym.bench.suite import scene_id

    order = {s: i for i, s in enumerate([*map(scene_id, suite["scenes"]), "random"])}
    scenes.sort(key=lambda s: order.get(s, len(order)))
    lines += ["## By scene", ""]
    lines += [
        "Per scene (all `random` terrains pooled): success / rollover / collision counts over "
        "the episodes, mean and peak vertical wheel force / static load, mean speed (path "
        "length / episode time), share of the path over BUMP cells, path ratio.",
        "",
    ]
    for scene in scenes:
        lines += [
            f"### {scene}",
            "",
            "| vehicle | method | episodes | success | rollover | collision | mean wheel force | "
            "peak wheel force | mean speed [m/s] | over bumps | path ratio |",
            "| " + " | ".join(["---"] * 11) + " |",
        ]
        for v in vehicles:
            for m in methods:
                s = by_svm.get((scene, v, m))
                if s is None:
                    continue
                c = s.counts
                lines.append(
                    f"| {v} | {label(v, m)} | {s.n} | {c['success']} | {c['rollover']} | "
                    f"{c['collision']} | {_fmt(s.means['mean_wheel_force_rel'], 3)} | "
                    f"{_fmt(s.means['peak_wheel_force_rel'])} | "
                    f"{_fmt(s.means['mean_speed_mps'])} | {_fmt(s.means['bump_fraction'])} | "
                    f"{_fmt(s.means['path_ratio'])} |"
                )
        lines.append("")
    findings = paper_findings(rows)
    if findings:
        lines += [
            "## The paper's findings, measured",
            "",
            "Each is the paper's claim (Sec. IV-C), the numbers from the rows above and a fixed "
            "rule; impacts are mean peak vertical wheel force / static load, counts are over "
            "the episodes of a cell.",
            "",
            *findings,
            "",
        ]
    lines += _provenance_lines(audit, vehicles, methods)
    errors = [r for r in rows if r["outcome"] == "error"]
    if errors:
        lines += ["## Errors", ""]
        for r in errors[:20]:
            lines.append(f"- `{r['key']}`: {r['error']}")
        if len(errors) > 20:
            lines.append(f"- … and {len(errors) - 20} more (see `results.csv`)")
        lines.append("")
    return "\n".join(lines)


def _provenance_lines(audit: DigestAudit, vehicles: list[str], methods: list[str]) -> list[str]:
    """The ``## Checkpoints and policies`` section: per vehicle and method, the digests its
    rows name against the shipped files'."""
    got = [
        audit.methods[(v, m)]
        for v in vehicles
        for m in methods
        if (v, m) in audit.methods and audit.methods[(v, m)].digests
    ]
    if not got:
        return []
    lines = [
        "## Checkpoints and policies",
        "",
        "The sha256 (first 12 hex digits) of the files each method's rows were made with, and "
        "of the shipped file. *stale*: made with another file than the one shipped now; "
        "*digest unknown*: the rows name no file.",
        "",
        "| vehicle | method | rows | checkpoint sha256 | policy sha256 | shipped | status |",
        "| " + " | ".join(["---"] * 7) + " |",
    ]

    def named(counts: dict[str, int] | None) -> str:
        if not counts:
            return "–"
        return ", ".join(f"`{d[:12]}` x{n}" if d else f"none x{n}" for d, n in counts.items())

    for g in got:
        shipped = ", ".join(
            f"{col.split('_')[0]} `{d[:12]}`" if d else f"{col.split('_')[0]} missing"
            for col, d in g.shipped.items()
        )
        lines.append(
            f"| {g.vehicle} | {g.method} | {g.rows} | {named(g.digests.get('checkpoint_sha256'))}"
            f" | {named(g.digests.get('policy_sha256'))} | {shipped or '–'} | "
            f"{g.mark or 'current'} |"
        )
    lines.append("")
    return lines


def _cell(rows: list[dict[str, str]], vehicle: str, scene: str, method: str) -> CellStats | None:
    got = [
        r for r in rows if r["vehicle"] == vehicle and r["scene"] == scene and r["method"] == method
    ]
    return CellStats(got) if got else None


def _counts(s: CellStats | None, outcome: str) -> str:
    return "–" if s is None else f"{s.counts[outcome]}/{s.n}"


def paper_findings(rows: list[dict[str, str]]) -> list[str]:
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


def _save(fig: Any, path: Path, dpi: int = 110) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    atomic_write_bytes(path, buf.getvalue())


_CLASS_COLOURS = [  # indexed by SemanticClass id
    "#c8b99a",  # ground
    "#e8dcc0",  # trail
    "#9e8a6a",  # rough
    "#d08c3c",  # bump
    "#6b5a45",  # pothole
    "#b0a27a",  # slope
    "#1b5e20",  # tree
    "#7cb342",  # bush
    "#6d4c41",  # pillar
    "#616161",  # rock
]
assert len(_CLASS_COLOURS) == len(SemanticClass)


def paths_png(
    path: Path, scene: str, rows: list[dict[str, str]], out: Path, suite: dict[str, Any]
) -> Path | None:
    """Figure 5: every method's and vehicle's paths over ``scene``'s semantic map."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    from scate_gym.terrain import generate
    from scate_gym.terrain_spec import load_scene

    spec = load_scene(scene)
    if spec.layout_seed is None:
        return None
    terrain = generate(spec, spec.layout_seed)
    vehicles = [v for v in suite["vehicles"] if any(r["vehicle"] == v for r in rows)]
    methods = list(suite["methods"])
    if not vehicles:
        return None
    x0, x1, y0, y1 = terrain.extent()
    panel_h = max(2.5, 9.0 * (y1 - y0) / max(x1 - x0, 1e-6))
    fig = Figure(figsize=(10.5, panel_h * len(vehicles) + 0.6))
    FigureCanvasAgg(fig)
    cmap = ListedColormap(_CLASS_COLOURS)
    colours = {
        m: c
        for m, c in zip(methods, _method_colours(len(methods)), strict=True)  # stable per suite
    }
    shade = terrain.heights_m - np.median(terrain.heights_m)
    for i, v in enumerate(vehicles):
        ax = fig.add_subplot(len(vehicles), 1, i + 1)
        ax.imshow(
            terrain.classes,
            origin="lower",
            extent=(x0, x1, y0, y1),
            cmap=cmap,
            vmin=-0.5,
            vmax=len(_CLASS_COLOURS) - 0.5,
            interpolation="nearest",
        )
        ax.contour(
            np.linspace(x0, x1, shade.shape[1]),
            np.linspace(y0, y1, shade.shape[0]),
            shade,
            levels=8,
            colors="k",
            linewidths=0.3,
            alpha=0.4,
        )
        for ob in terrain.obstacles:
            colour = _CLASS_COLOURS[int(ob.semantic_class)]
            ax.add_patch(Circle(ob.position_m[:2], ob.footprint_radius_m, color=colour, lw=0))
        for m in methods:
            labelled = False
            for r in rows:
                if r["vehicle"] != v or r["method"] != m:
                    continue
                f = path_file(out, r["key"])
                if not f.is_file():
                    continue
                pos = np.load(f)
                ax.plot(
                    pos[:, 0],
                    pos[:, 1],
                    color=colours[m],
                    lw=1.2,
                    alpha=0.85,
                    label=None if labelled else f"{m}",
                )
                end = "x" if r["outcome"] in ("collision", "rollover") else None
                if end:
                    ax.plot(pos[-1, 0], pos[-1, 1], end, color=colours[m], ms=8, mew=2)
                labelled = True
        s, g = terrain.start, terrain.goal
        ax.plot(s.x_m, s.y_m, "o", color="white", mec="black", ms=8)
        ax.add_patch(Circle((g.x_m, g.y_m), terrain.goal_radius_m, fill=False, ec="k", lw=1.5))
        ax.plot(g.x_m, g.y_m, "*", color="white", mec="black", ms=12)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_title(f"{v}", fontsize=10, loc="left")
        ax.set_ylabel("y [m]")
        ax.legend(loc="upper left", fontsize=7, ncol=4, framealpha=0.7)
    fig.axes[-1].set_xlabel("x [m]  (x: collision or rollover; colours behind: semantic class)")
    fig.suptitle(f"{terrain.name}: paths of every method and vehicle (suite {suite['name']})")
    fig.tight_layout()
    _save(fig, path)
    return path


def _method_colours(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(n)]


def rates_png(path: Path, rows: list[dict[str, str]], suite: dict[str, Any]) -> Path | None:
    """Bar charts of the success, rollover and collision rates per method and vehicle."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    stats = cell_stats(rows, ("vehicle", "method"))
    vehicles = [v for v in suite["vehicles"] if any(k[0] == v for k in stats)]
    methods = [m for m in suite["methods"] if any(k[1] == m for k in stats)]
    if not vehicles:
        return None
    fig = Figure(figsize=(max(8.0, 0.9 * len(methods) * len(vehicles) ** 0.5 + 4), 8.5))
    FigureCanvasAgg(fig)
    width = 0.8 / len(vehicles)
    x = np.arange(len(methods))
    for i, outcome in enumerate(("success", "rollover", "collision")):
        ax = fig.add_subplot(3, 1, i + 1)
        for j, v in enumerate(vehicles):
            values, lo, hi = [], [], []
            for m in methods:
                s = stats.get((v, m))
                rate = s.rate(outcome) if s else np.nan
                a, b = s.interval(outcome) if s else (np.nan, np.nan)
                values.append(rate)
                lo.append(max(0.0, rate - a))
                hi.append(max(0.0, b - rate))
            ax.bar(
                x + (j - (len(vehicles) - 1) / 2) * width,
                values,
                width,
                yerr=[lo, hi],
                capsize=2,
                label=v,
                error_kw={"lw": 0.8},
            )
        ax.set_ylim(0, 1.05)
        ax.set_ylabel(f"{outcome} rate")
        ax.set_xticks(x)
        ax.set_xticklabels(methods if i == 2 else [""] * len(methods), rotation=30, ha="right")
        ax.grid(axis="y", alpha=0.3)
        if i == 0:
            ax.legend(fontsize=8, ncol=len(vehicles))
    fig.suptitle(f"suite {suite['name']}: rates per method and vehicle (95 % Wilson intervals)")
    fig.tight_layout()
    _save(fig, path)
    return path


def audit_folder(out: str | Path) -> DigestAudit:
    """The digests of the results folder ``out``'s rows against the shipped files.

    Raises:
        ValueError: ``out`` is not a scate-bench results folder.
    """
    rows, manifest = _load(Path(out))
    return audit_digests(rows, manifest["suite"]["methods"])


def _load(out: Path) -> tuple[list[dict[str, str]], dict[str, Any]]:
    manifest_path = out / MANIFEST
    if not manifest_path.is_file():
        raise ValueError(f"{out} is not a scate-bench results folder (no {MANIFEST})")
    try:
        manifest = json.loads(manifest_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"corrupt {manifest_path}: {exc}") from exc
    suite = suite_from_manifest(manifest, where=str(manifest_path))
    return list(ResultsStore(out, suite).rows.values()), manifest


def write_report(
    out: str | Path,
    *,
    command: str | None = None,
    plots: bool = True,
    allow_mixed_digests: bool = False,
    on_warning: Callable[[str], None] | None = None,
) -> list[Path]:
    """Write ``summary.md``, ``summary.json`` and (``plots``) the PNGs of the results folder
    ``out``; the files written.

    The tables come first: a chart that fails to draw is skipped with a warning, the tables
    stay. ``on_warning`` gets one line per warning (methods of stale or unknown digest, charts
    not drawn); default: none reported.

    Raises:
        ValueError: ``out`` is not a scate-bench results folder.
        MixedDigestsError: rows of one vehicle and method name different checkpoints or
            policies (nothing written), unless ``allow_mixed_digests``.
    """
    from scate_gym.bench.suite import scene_id

    warn = on_warning if on_warning is not None else (lambda message: None)
    out = Path(out)
    rows, manifest = _load(out)
    suite_dict = manifest["suite"]
    audit = audit_digests(rows, suite_dict["methods"])
    if audit.mixed and not allow_mixed_digests:
        lines = [m for m in audit.messages() if "different files" in m]
        raise MixedDigestsError(
            f"{out}: rows of one method were made with different checkpoints or policies, "
            "so its rates mix two models:\n  "
            + "\n  ".join(lines)
            + "\nrerun those episodes into another --out folder, or pass --allow-mixed-digests "
            "to report them pooled anyway"
        )
    for message in audit.messages():
        warn(message)
    written = []
    text = summary_markdown(
        rows, suite_dict, command=command, version=manifest.get("package_version"), audit=audit
    )
    atomic_write_bytes(out / "summary.md", (text + "\n").encode())
    written.append(out / "summary.md")

    def with_mark(stats: CellStats, vehicle: str, method: str) -> dict[str, Any]:
        return {**stats.as_dict(), "provenance": audit.mark(vehicle, method) or "current"}

    summary = {
        "suite": suite_dict["name"],
        "digest": manifest["digest"],
        "package_version": manifest.get("package_version"),
        "episodes": len(rows),
        "by_vehicle_method": {
            f"{v}/{m}": with_mark(s, v, m)
            for (v, m), s in cell_stats(rows, ("vehicle", "method")).items()
        },
        "by_scene_vehicle_method": {
            "/".join(k): with_mark(s, k[1], k[2])
            for k, s in cell_stats(rows, ("scene", "vehicle", "method")).items()
        },
        "digests": {f"{v}/{m}": g.as_dict() for (v, m), g in audit.methods.items()},
        "stale_rows": sorted(k for k, status in audit.row_status.items() if status == "stale"),
    }
    atomic_write_bytes(out / "summary.json", json.dumps(summary, indent=2).encode())
    written.append(out / "summary.json")
    if not (plots and rows):
        return written
    charts: list[tuple[str, Callable[[], Path | None]]] = []
    for scene in suite_dict["scenes"]:
        sid = scene_id(scene)
        scene_rows = [r for r in rows if r["scene"] == sid and r["outcome"] != "error"]
        if scene_rows:
            charts.append(
                (
                    f"paths_{sid}.png",
                    lambda scene=scene, sid=sid, scene_rows=scene_rows: paths_png(
                        out / f"paths_{sid}.png", scene, scene_rows, out, suite_dict
                    ),
                )
            )
    charts.append(("rates.png", lambda: rates_png(out / "rates.png", rows, suite_dict)))
    for name, draw in charts:
        try:
            p = draw()
        except Exception as exc:  # a chart is a view of the tables: never lose them for it
            warn(f"{out / name} not written: {type(exc).__name__}: {exc}")
            continue
        if p:
            written.append(p)
    return written
