"""Tables and plots of a results folder: ``summary.md``, ``summary.json``, PNGs.

Rates are over a cell's episodes with 95 % Wilson score intervals (exact enough for the 5-100
episodes of a cell, and never outside [0, 1]); means are over the episodes that have the
metric (time to goal over successes only). ``error`` episodes count in the denominator of every
rate, as failures.

- ``summary.md``: per vehicle, methods as rows (all scenes pooled); then per scene, vehicle x
  method rows with the quantities the paper's findings are about (collisions, rollovers, wheel
  impacts, speed, share of the path over bumps).
- ``summary.md`` then compares every method with a reference (default ``scate``; the suite's
  ``[compare]`` table: ``reference``, ``alpha``) on the same episodes, per vehicle and per
  scene, by the exact McNemar test (:mod:`scate_gym.bench.compare`), and checks the findings
  of the suite's ``[[findings]]`` rules (default: the paper's,
  :data:`scate_gym.bench.findings.DEFAULT_RULES`); ``summary.json`` has both (``paired``,
  ``findings``).
- :func:`update_readme` rewrites README.md's results block (between :data:`README_BEGIN` and
  :data:`README_END`) from a folder's ``summary.json`` (``scate-bench readme DIR``).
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
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from scate_gym.bench.compare import compare_markdown, comparison_settings, paired_comparisons
from scate_gym.bench.digests import DigestAudit, audit_digests
from scate_gym.bench.findings import evaluate_findings, finding_lines
from scate_gym.bench.stats import STRIKE_FREE, CellStats, cell_stats, wilson_interval
from scate_gym.bench.store import (
    MANIFEST,
    ResultsStore,
    path_file,
    suite_from_manifest,
)
from scate_gym.io import atomic_write_bytes
from scate_gym.semantics import SemanticClass

if TYPE_CHECKING:
    from collections.abc import Callable

__all__ = [
    "README_BEGIN",
    "README_END",
    "CellStats",
    "MixedDigestsError",
    "audit_folder",
    "cell_stats",
    "comparison_settings",
    "folder_readme_block",
    "paper_findings",
    "readme_block",
    "readme_source",
    "update_readme",
    "wilson_interval",
    "write_report",
]


class MixedDigestsError(ValueError):
    """Rows of one method were made with different checkpoints or policies."""


def _fmt(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _rate(stats: CellStats, outcome: str) -> str:
    lo, hi = stats.interval(outcome)
    return f"{stats.rate(outcome):.2f} [{lo:.2f}, {hi:.2f}]"


def summary_markdown(
    rows: list[dict[str, str]],
    suite: dict[str, Any],
    *,
    commands: Sequence[str] = (),
    version: str | None = None,
    audit: DigestAudit | None = None,
) -> str:
    """The ``summary.md`` text of ``rows`` (``results.csv`` rows) of ``suite`` (its dict).

    ``commands``: the command lines that made the rows (each run of a resumed folder), named in
    the "Made by" line.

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
    if commands:
        made = ", then ".join(f"`{c}`" for c in commands)
        lines += [f"Made by {made}" + (f" with scate-gym {version}." if version else "."), ""]
    per_terrain = suite.get("random_seeds") or len(suite["seeds"])
    tiers = sum(
        len(t.get("terrain_seeds") or ()) * (t.get("seeds") or len(suite["seeds"]))
        for t in suite.get("procedural") or ()
    )
    total = (
        len(suite["vehicles"])
        * (
            len(suite["scenes"]) * len(suite["seeds"])
            + suite["random_scenes"] * per_terrain
            + tiers
        )
        * len(suite["methods"])
    )
    lines += [
        f"{len(rows)} of the suite's {total} episodes are in `results.csv`. Rates are over "
        "the episodes of a row with 95 % Wilson intervals; `error` episodes count as failures. "
        "Strike-free: successes without a chassis strike (an episode does not end on one). "
        "Time to goal is the mean over successes; forces are relative to the static wheel load; "
        "BARN = success x OT / clip(AT, 2 OT, 8 OT).",
        "",
    ]
    head = (
        "| method | episodes | success | strike-free | rollover | collision | "
        "stuck / timeout / out / error | time to goal [s] | path ratio | strikes / episode | "
        "mean abs roll [deg] | mean wheel force | peak wheel force | BARN |"
    )
    sep = "| " + " | ".join(["---"] * 14) + " |"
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
                f"| {label(v, m)} | {s.n} | {_rate(s, 'success')} | {_rate(s, STRIKE_FREE)} | "
                f"{_rate(s, 'rollover')} | {_rate(s, 'collision')} | {c['stuck']} / "
                f"{c['timeout']} / {c['out_of_bounds']} / {c['error']} | "
                f"{_fmt(s.means['time_to_goal_s'], 1)} | {_fmt(s.means['path_ratio'])} | "
                f"{_fmt(s.means['chassis_strikes'], 1)} | "
                f"{_fmt(s.means['mean_abs_roll_deg'], 1)} | "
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
    reference, alpha = comparison_settings(suite)
    comparisons = paired_comparisons(
        rows, reference=reference, methods=methods, vehicles=vehicles, alpha=alpha
    )
    lacking = [
        v
        for v in vehicles
        if any(r["vehicle"] == v for r in rows)
        and not any(r["vehicle"] == v and r["method"] == reference for r in rows)
    ]
    lines += compare_markdown(
        comparisons, reference=reference, alpha=alpha, vehicles_without_reference=lacking
    )
    findings = evaluate_findings(rows, suite.get("findings"))
    if findings:
        lines += [
            "## Findings, measured",
            "",
            "Each is a claim (the default ones: the paper's, Sec. IV-C, and Table I's order), "
            "the numbers from the rows above and the fixed rule of the suite's `[[findings]]` "
            "(`scate_gym.bench.findings`); impacts are mean peak vertical wheel force / static "
            "load, counts are over the episodes of a cell.",
            "",
            *finding_lines(findings),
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


def paper_findings(
    rows: list[dict[str, str]],
    rules: Sequence[dict[str, Any]] | None = None,
    *,
    table: str | Path | None = None,
) -> list[str]:
    """Markdown lines checking findings against ``rows``: the suite's ``rules`` (default the
    paper's, :data:`scate_gym.bench.findings.DEFAULT_RULES`), each stated, measured and
    marked *reproduced* or *not reproduced* by its rule (:mod:`scate_gym.bench.findings`);
    a finding whose cells are missing is left out. ``table``: the Table I JSON of
    ``table_order`` rules (default: each rule's ``table`` path)."""
    return finding_lines(evaluate_findings(rows, rules, table=table))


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


def recorded_commands(manifest: dict[str, Any]) -> list[str]:
    """The distinct command lines of the runs recorded in a results folder's manifest that ran
    episodes, in order (runs recorded without one, made before the manifest kept it, are left
    out)."""
    runs = manifest.get("runs") or []
    found = [r["command"] for r in runs if r.get("command") and r.get("episodes_run", 0) > 0]
    return list(dict.fromkeys(found))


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
    plots: bool = True,
    allow_mixed_digests: bool = False,
    on_warning: Callable[[str], None] | None = None,
) -> list[Path]:
    """Write ``summary.md``, ``summary.json`` and (``plots``) the PNGs of the results folder
    ``out``; the files written.

    The "Made by" line names the commands the manifest's runs recorded
    (:func:`recorded_commands`). The tables come first: a chart that fails to draw is skipped
    with a warning, the tables stay. ``on_warning`` gets one line per warning (methods of stale
    or unknown digest, charts not drawn); default: none reported.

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
        rows,
        suite_dict,
        commands=recorded_commands(manifest),
        version=manifest.get("package_version"),
        audit=audit,
    )
    atomic_write_bytes(out / "summary.md", (text + "\n").encode())
    written.append(out / "summary.md")

    reference, alpha = comparison_settings(suite_dict)

    def with_mark(stats: CellStats, vehicle: str, method: str) -> dict[str, Any]:
        return {**stats.as_dict(), "provenance": audit.mark(vehicle, method) or "current"}

    summary = {
        "suite": suite_dict["name"],
        "digest": manifest["digest"],
        "package_version": manifest.get("package_version"),
        "episodes": len(rows),
        "vehicles": list(suite_dict["vehicles"]),
        "methods": list(suite_dict["methods"]),
        "by_vehicle_method": {
            f"{v}/{m}": with_mark(s, v, m)
            for (v, m), s in cell_stats(rows, ("vehicle", "method")).items()
        },
        "by_scene_vehicle_method": {
            "/".join(k): with_mark(s, k[1], k[2])
            for k, s in cell_stats(rows, ("scene", "vehicle", "method")).items()
        },
        "paired": {
            "reference": reference,
            "alpha": alpha,
            "comparisons": [
                c.as_dict()
                for c in paired_comparisons(
                    rows,
                    reference=reference,
                    methods=list(suite_dict["methods"]),
                    vehicles=list(suite_dict["vehicles"]),
                    alpha=alpha,
                )
            ],
        },
        "findings": [f.as_dict() for f in evaluate_findings(rows, suite_dict.get("findings"))],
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


README_BEGIN = "<!-- results:begin -->"
README_END = "<!-- results:end -->"
_SOURCE = re.compile(r"^<!-- source: (\S+) -->$")


def readme_block(summary: dict[str, Any], source: str) -> str:
    """The README's results block (markers included) from a results folder's ``summary.json``
    (``summary``) at ``source`` (the folder, relative to the README, POSIX separators).

    Its first line names ``source``; then the success counts per method (rows) and vehicle
    (columns) over every scene of the suite, with the strike-free ones among them, each marked
    better or worse than the paired comparisons' reference where the exact McNemar test says
    so (``summary["paired"]``, absent in summaries written before it: counts only), and the
    findings' verdicts.

    Raises:
        ValueError: ``summary`` is not a scate-bench ``summary.json`` (no
            ``by_vehicle_method``).
    """
    cells = summary.get("by_vehicle_method")
    if not isinstance(cells, dict):
        raise ValueError(
            f"{source}/summary.json has no by_vehicle_method; not a scate-bench summary"
        )
    keys = [k.split("/", 1) for k in cells]
    seen_v = list(dict.fromkeys(v for v, _ in keys))
    seen_m = list(dict.fromkeys(m for _, m in keys))
    # the suite's order where the summary records it, else the order of the cells
    vehicles = [v for v in summary.get("vehicles", []) if v in seen_v] or seen_v
    methods = [m for m in summary.get("methods", []) if m in seen_m] or seen_m
    paired = summary.get("paired") or {}
    reference = paired.get("reference")
    verdicts = {
        (c["vehicle"], c["method"]): c
        for c in paired.get("comparisons", [])
        if c.get("scene") == "all"
    }
    if reference in methods:
        methods = [reference] + [m for m in methods if m != reference]
    lines = [
        README_BEGIN,
        f"<!-- source: {source} -->",
        f"Suite `{summary.get('suite')}` ({summary.get('episodes')} episodes, scate-gym "
        f"{summary.get('package_version')}),",
        f"from [{source}/]({source}/README.md): episodes that reach the goal, all scenes pooled",
        "(strike-free: of those, the ones without a chassis strike).",
        "",
        "| method | " + " | ".join(vehicles) + " |",
        "| " + " | ".join(["---"] * (len(vehicles) + 1)) + " |",
    ]
    for m in methods:
        row = []
        for v in vehicles:
            cell = cells.get(f"{v}/{m}")
            if cell is None:
                row.append("–")
                continue
            text = f"{cell['counts']['success']} / {cell['episodes']}"
            if STRIKE_FREE in cell["counts"]:
                text += f" ({cell['counts'][STRIKE_FREE]} strike-free)"
            c = verdicts.get((v, m))
            if c is not None and c.get("winner"):
                word = "better" if c["winner"] == m else "worse"
                text += f" ({word}, p = {c['p_value']:.2g})"
            if cell.get("provenance", "current") != "current":
                text += f" ({cell['provenance']})"
            row.append(text)
        lines.append(f"| {m} | " + " | ".join(row) + " |")
    lines.append("")
    if reference:
        lines += [
            f"*better* / *worse*: than `{reference}` on the same episodes, exact McNemar test at",
            f"p < {paired.get('alpha', 0.05):g} (`summary.md` has the counts per scene).",
        ]
    else:
        lines += [
            "No paired comparisons in this summary: `scate-bench report` writes them, then",
            "rerun `scate-bench readme`.",
        ]
    findings = summary.get("findings") or []
    if findings:
        lines += ["", "Findings (rules in `scate_gym.bench.findings`):", ""]
        for f in findings:
            count = f" ({f['held']} of {f['units']})" if f.get("units", 0) > 1 else ""
            lines.append(f"- `{f['id']}`: {f['verdict']}{count}")
    lines.append(README_END)
    return "\n".join(lines)


def folder_readme_block(results_dir: str | Path, source: str) -> str:
    """:func:`readme_block` of ``results_dir/summary.json``; the vehicles' and methods' order
    from ``results_dir/suite.json`` where the summary lacks it.

    Raises:
        ValueError: no ``summary.json`` in ``results_dir``, or a corrupt one.
    """
    results_dir = Path(results_dir)
    path = results_dir / "summary.json"
    if not path.is_file():
        raise ValueError(f"{path} does not exist; run `scate-bench report {results_dir}` first")
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"corrupt {path}: {exc}") from exc
    manifest = results_dir / MANIFEST
    if ("methods" not in summary or "vehicles" not in summary) and manifest.is_file():
        try:
            suite = json.loads(manifest.read_text()).get("suite", {})
        except json.JSONDecodeError:
            suite = {}
        summary = {
            "vehicles": list(suite.get("vehicles", [])),
            "methods": list(suite.get("methods", [])),
            **summary,
        }
    return readme_block(summary, source)


def readme_source(readme_text: str) -> str | None:
    """The results folder the README's results block names on its first line (None: no
    block)."""
    begin = readme_text.find(README_BEGIN)
    if begin < 0:
        return None
    first = readme_text[begin + len(README_BEGIN) :].lstrip("\n").split("\n", 1)[0]
    m = _SOURCE.match(first.strip())
    return m.group(1) if m else None


def update_readme(results_dir: str | Path, readme: str | Path = "README.md") -> bool:
    """Rewrite the block between :data:`README_BEGIN` and :data:`README_END` of ``readme``
    from ``results_dir/summary.json``; True when the file changed.

    Raises:
        ValueError: no ``summary.json`` in ``results_dir``, a corrupt one, or ``readme`` lacks
            the two markers (in this order, once each).
    """
    results_dir, readme = Path(results_dir), Path(readme)
    if not readme.is_file():
        raise ValueError(f"{readme} does not exist")
    text = readme.read_text(encoding="utf-8")
    if (
        text.count(README_BEGIN) != 1
        or text.count(README_END) != 1
        or text.index(README_BEGIN) > text.index(README_END)
    ):
        raise ValueError(
            f"{readme} must hold the markers {README_BEGIN} and {README_END} once each, in "
            "this order, around the results block"
        )
    try:
        source = results_dir.resolve().relative_to(readme.resolve().parent).as_posix()
    except ValueError:
        source = results_dir.resolve().as_posix()
    head, rest = text.split(README_BEGIN, 1)
    tail = rest.split(README_END, 1)[1]
    new = head + folder_readme_block(results_dir, source) + tail
    if new == text:
        return False
    atomic_write_bytes(readme, new.encode("utf-8"))
    return True
