"""Table I files from :class:`~scate_model.learn.evaluate.EvalResult` s: rows, draws, sections.

A *row* is one checkpoint on one dataset, or a group of training draws of one (vehicle,
method) pooled (results with the same ``group`` index on the same dataset): its figures are the
mean over the draws, with the smallest and largest draw and their count beside it
(:func:`summarize_draws`), so a figure says how many draws stand behind it. The tables are
split in one section per dataset (``EvalResult.scene``: the fixed ``eval`` scene, a split of
``random`` terrains, ...).

Files written by :func:`write_table`:

- ``table_I.md``: per dataset, the semantic Table I (vehicles side by side), the same against
  each vehicle's own ground truth, per semantic class the share of points each vehicle's map
  and its ground truth call traversable, the per-class TPRs, the regression figures and, for a
  dataset of several terrains, the figures per terrain.
- ``table_I.csv``: one row per checkpoint and dataset, every figure.
- ``table_I_draws.csv``: one row per table row: mean, min and max of each figure over its draws,
  and the count.
- ``table_I_terrains.csv``: one row per checkpoint, dataset and terrain (datasets of several
  terrains).
"""

from __future__ import annotations

import csv
import io
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scate_gym.io import atomic_write_bytes
from scate_model.learn.evaluate import NEGATIVE_CLASSES, POSITIVE_CLASSES, EvalResult

__all__ = [
    "DRAW_METRICS",
    "Row",
    "figure_names",
    "row_labels",
    "summarize_draws",
    "table_rows",
    "write_table",
]

DRAW_METRICS = (
    "auroc",
    "mean_tpr",
    "tpr_traversable",
    "tpr_non_traversable",
    "mean_class_tpr",
    "auroc_gt",
    "mean_tpr_gt",
    "tpr_gt_traversable",
    "tpr_gt_non_traversable",
    "reg_nll",
    "reg_mae_rel",
    "reg_coverage_1sigma",
)
"""The scalar :class:`EvalResult` figures summarised over a row's draws."""
_CLASSES = [c.name for c in (*POSITIVE_CLASSES, *NEGATIVE_CLASSES)]


def summarize_draws(values: Sequence[float]) -> dict[str, float]:
    """``mean``, ``min``, ``max`` and ``n`` of one figure over the draws of a row.

    A NaN draw (a figure undefined for that checkpoint) makes ``mean``, ``min`` and ``max``
    NaN: a mean over the defined draws only would claim more than the draws show.

    Raises:
        ValueError: no value.
    """
    v = np.asarray(list(values), dtype=np.float64)
    if len(v) == 0:
        raise ValueError("a row needs at least one draw")
    if np.isnan(v).any():
        return {"mean": math.nan, "min": math.nan, "max": math.nan, "n": len(v)}
    return {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()), "n": len(v)}


@dataclass
class Row:
    """One row of the tables: the results of one checkpoint, or of a group of draws, on one
    dataset."""

    scene: str
    vehicle: str
    method: str
    results: list[EvalResult]
    label: str = ""

    def figure(self, name: str) -> dict[str, float]:
        """:func:`summarize_draws` of figure ``name`` over the row's results."""
        return summarize_draws([getattr(r, name) for r in self.results])

    def share(self, cls: str, key: str) -> dict[str, float]:
        """:func:`summarize_draws` of ``class_shares[cls][key]`` (NaN where absent)."""
        return summarize_draws(
            [r.class_shares.get(cls, {}).get(key, math.nan) for r in self.results]
        )

    def terrain(self, seed: str, key: str) -> dict[str, float]:
        """:func:`summarize_draws` of ``per_terrain[seed][key]`` (NaN where absent)."""
        return summarize_draws(
            [r.per_terrain.get(seed, {}).get(key, math.nan) for r in self.results]
        )


def table_rows(results: Sequence[EvalResult]) -> list[Row]:
    """The rows of the tables, in the order of their first result: results with the same
    ``group`` (>= 0) on the same dataset (``scene``) pool into one row, every other result is a
    row of its own. Labels: the method, or where a dataset has several rows of one vehicle and
    method, ``method (first checkpoint)``, with ``+k`` for the k further draws of a group.

    Raises:
        ValueError: a group mixes vehicles or methods.
    """
    rows: list[Row] = []
    by_group: dict[tuple[str, int], Row] = {}
    for r in results:
        key = (r.scene, r.group)
        if r.group >= 0 and key in by_group:
            row = by_group[key]
            if (row.vehicle, row.method) != (r.vehicle, r.method):
                raise ValueError(
                    f"group {r.group} mixes {row.vehicle} {row.method} "
                    f"({row.results[0].checkpoint}) and {r.vehicle} {r.method} "
                    f"({r.checkpoint}); a group holds draws of one vehicle and method"
                )
            row.results.append(r)
            continue
        row = Row(r.scene, r.vehicle, r.method, [r])
        rows.append(row)
        if r.group >= 0:
            by_group[key] = row
    count = Counter((row.scene, row.vehicle, row.method) for row in rows)
    for row in rows:
        first = row.results[0]
        if count[(row.scene, row.vehicle, row.method)] == 1:
            row.label = row.method
        else:
            more = f" +{len(row.results) - 1}" if len(row.results) > 1 else ""
            row.label = f"{row.method} ({first.checkpoint}{more})"
    return rows


def row_labels(results: list[EvalResult]) -> list[str]:
    """One row name per result, each result a row of its own: its method, or ``method
    (checkpoint)`` where more than one result has the same vehicle and method (seeds or recipes
    of one method side by side), so that no row of the Markdown tables stands for two
    checkpoints."""
    count = Counter((r.vehicle, r.method) for r in results)
    return [
        f"{r.method} ({r.checkpoint})" if count[(r.vehicle, r.method)] > 1 else r.method
        for r in results
    ]


def figure_names(results: list[EvalResult]) -> list[str]:
    """One PNG file name per result: ``<vehicle>_<method>.png``, with ``_2``, ``_3``, ... on the
    second and later results of the same vehicle and method (in the order given), so that no
    figure overwrites another."""
    seen: Counter[tuple[str, str]] = Counter()
    names = []
    for r in results:
        seen[(r.vehicle, r.method)] += 1
        n = seen[(r.vehicle, r.method)]
        names.append(f"{r.vehicle}_{r.method}" + (f"_{n}" if n > 1 else "") + ".png")
    return names


def _cell(s: dict[str, float], digits: int = 4) -> str:
    """A summary as a table cell: the value for one draw; ``mean (min-max, n=k)`` for more;
    empty where NaN."""
    if math.isnan(s["mean"]):
        return ""
    if s["n"] == 1:
        return f"{s['mean']:.{digits}f}"
    return f"{s['mean']:.{digits}f} ({s['min']:.{digits}f}-{s['max']:.{digits}f}, n={s['n']})"


def _num(v: float, digits: int = 4) -> str:
    return "" if v is None or math.isnan(v) else f"{v:.{digits}f}"


def _per_checkpoint_csv(results: Sequence[EvalResult]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf)
    head = ["vehicle", "method", "auroc", "mean_tpr", "tpr_traversable", "tpr_non_traversable"]
    head += ["mean_class_tpr"] + [f"tpr_{c}" for c in _CLASSES]
    head += ["reg_pairs", "reg_nll", "reg_mae_rel", "reg_coverage_1sigma", "checkpoint"]
    head += ["scene", "group", "threshold", "auroc_gt", "mean_tpr_gt", "tpr_gt_traversable"]
    head += ["tpr_gt_non_traversable"]
    head += [f"{k}_{c}" for c in _CLASSES for k in ("map_traversable", "truth_traversable")]
    writer.writerow(head)
    for r in results:
        row = [r.vehicle, r.method, _num(r.auroc), _num(r.mean_tpr)]
        row += [_num(r.tpr_traversable), _num(r.tpr_non_traversable), _num(r.mean_class_tpr)]
        row += [_num(r.tpr[c]) if c in r.tpr else "" for c in _CLASSES]
        row += [r.reg_pairs, _num(r.reg_nll), _num(r.reg_mae_rel)]
        row += [_num(r.reg_coverage_1sigma), r.checkpoint]
        row += [r.scene, r.group, r.threshold, _num(r.auroc_gt), _num(r.mean_tpr_gt)]
        row += [_num(r.tpr_gt_traversable), _num(r.tpr_gt_non_traversable)]
        for c in _CLASSES:
            share = r.class_shares.get(c, {})
            row += [_num(share.get(k, math.nan)) for k in ("map_traversable", "truth_traversable")]
        writer.writerow(row)
    return buf.getvalue().encode()


def _draws_csv(rows: Sequence[Row]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf)
    head = ["scene", "vehicle", "method", "row", "draws"]
    head += [f"{m}_{k}" for m in DRAW_METRICS for k in ("mean", "min", "max")]
    head += ["checkpoints"]
    writer.writerow(head)
    for row in rows:
        line: list[Any] = [row.scene, row.vehicle, row.method, row.label, len(row.results)]
        for m in DRAW_METRICS:
            s = row.figure(m)
            line += [_num(s["mean"]), _num(s["min"]), _num(s["max"])]
        line.append(" ".join(r.checkpoint for r in row.results))
        writer.writerow(line)
    return buf.getvalue().encode()


def _terrains_csv(results: Sequence[EvalResult]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf)
    keys = ("points", "auroc", "mean_tpr", "auroc_gt", "mean_tpr_gt")
    writer.writerow(["scene", "vehicle", "method", "checkpoint", "terrain_seed", *keys])
    for r in results:
        for seed, fig in r.per_terrain.items():
            values = [fig.get("points", "")]
            values += [_num(fig.get(k, math.nan)) for k in keys[1:]]
            writer.writerow([r.scene, r.vehicle, r.method, r.checkpoint, seed, *values])
    return buf.getvalue().encode()


def _vehicle_table(rows: Sequence[Row], pairs: Sequence[tuple[str, str]]) -> list[str]:
    """Vehicles side by side: one line per row label, two cells (``pairs``: figure, column
    title) per vehicle."""
    vehicles = list(dict.fromkeys(row.vehicle for row in rows))
    head = " | ".join(f"{v} {title}" for v in vehicles for _, title in pairs)
    lines = [f"| method | {head} |", "| --- |" + " --- |" * (len(vehicles) * len(pairs))]
    by = {(row.vehicle, row.label): row for row in rows}
    for label in dict.fromkeys(row.label for row in rows):
        cells = []
        for v in vehicles:
            row = by.get((v, label))
            cells += [_cell(row.figure(m)) if row else "" for m, _ in pairs]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def _section(rows: Sequence[Row], scene: str, titled: bool) -> list[str]:
    lines: list[str] = []
    if titled:
        lines += [f"## {scene}", ""]
        split = rows[0].results[0].split
        if split == "test":
            lines += ["Unseen terrain: the test split, never collected for training.", ""]
        elif split in ("train", "val"):
            lines += [
                f"Terrain of the {split} split (in-distribution for models trained on it).",
                "",
            ]
        else:
            lines += ["One fixed scene.", ""]
    threshold = rows[0].results[0].threshold
    lines += _vehicle_table(rows, (("auroc", "AUROC"), ("mean_tpr", "mean TPR")))
    lines += [
        "",
        f"Mean TPR is the paper's: the mean of the traversable rate (terrain points scored >= "
        f"{threshold:g})",
        f"and the non-traversable rate (obstacle points scored < {threshold:g}). A figure of "
        "several training draws",
        "reads `mean (min-max, n=draws)`; a figure without `n` is one checkpoint.",
        "",
    ]
    has_truth = any(not math.isnan(r.auroc_gt) for row in rows for r in row.results)
    if has_truth:
        lines += ["Against each vehicle's own ground truth (`scate_gym.ground_truth`):", ""]
        lines += _vehicle_table(
            rows, (("auroc_gt", "AUROC (own truth)"), ("mean_tpr_gt", "mean TPR (own truth)"))
        )
        lines += [""]
    present = [c for c in _CLASSES if any(c in r.class_shares for row in rows for r in row.results)]
    if present:
        what = "map / ground truth" if has_truth else "map"
        lines += [
            f"Share of each class's points called traversable ({what}; map: score >= "
            f"{threshold:g}, mean over draws):",
            "",
            "| vehicle | method | " + " | ".join(present) + " |",
            "| --- | --- |" + " --- |" * len(present),
        ]
        for row in rows:
            cells = []
            for c in present:
                m = _cell(row.share(c, "map_traversable"), 2).split(" ")[0]
                t = _cell(row.share(c, "truth_traversable"), 2).split(" ")[0]
                cells.append(f"{m} / {t}" if has_truth and t else m)
            lines.append(f"| {row.vehicle} | {row.label} | " + " | ".join(cells) + " |")
        lines += [""]
    lines += [
        f"Per-class TPR at {threshold:g} (terrain classes: traversable; obstacles: not), and "
        "their mean over the classes (mean over draws):",
        "",
        "| vehicle | method | traversable | non-traversable | "
        + " | ".join(_CLASSES)
        + " | class mean |",
        "| --- | --- | --- | --- |" + " --- |" * len(_CLASSES) + " --- |",
    ]
    for row in rows:
        cells = [_num(row.figure("tpr_traversable")["mean"], 3)]
        cells += [_num(row.figure("tpr_non_traversable")["mean"], 3)]
        for c in _CLASSES:
            cells.append(
                _num(summarize_draws([r.tpr.get(c, math.nan) for r in row.results])["mean"], 3)
            )
        cells += [_num(row.figure("mean_class_tpr")["mean"], 3)]
        lines.append(f"| {row.vehicle} | {row.label} | " + " | ".join(cells) + " |")
    lines += ["", "Regression on the dataset's positives (force / static wheel load):", ""]
    lines += ["| vehicle | method | pairs | NLL | MAE (x static load) | 1-sigma coverage |"]
    lines += ["| --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        lines.append(
            f"| {row.vehicle} | {row.label} | {row.results[0].reg_pairs} | "
            f"{_cell(row.figure('reg_nll'), 3)} | {_cell(row.figure('reg_mae_rel'), 3)} | "
            f"{_cell(row.figure('reg_coverage_1sigma'), 3)} |"
        )
    seeds = list(dict.fromkeys(s for row in rows for r in row.results for s in r.per_terrain))
    if seeds:
        lines += _terrain_lines(rows, seeds, has_truth)
    lines += [""]
    return lines


MAX_TERRAIN_LINES = 10
"""Up to this many terrains, ``table_I.md`` lists each; beyond, only their spread (the
figures of each terrain are in ``table_I_terrains.csv`` either way)."""


def _terrain_lines(rows: Sequence[Row], seeds: list[str], has_truth: bool) -> list[str]:
    cols = ["AUROC", "mean TPR"] + (["AUROC (own truth)", "mean TPR (own truth)"] * has_truth)
    keys = ["auroc", "mean_tpr"] + (["auroc_gt", "mean_tpr_gt"] * has_truth)
    lines = [""]
    if len(seeds) <= MAX_TERRAIN_LINES:
        lines += ["Per terrain (mean over draws):", ""]
        lines += ["| vehicle | method | terrain | points | " + " | ".join(cols) + " |"]
        lines += ["| --- | --- | --- | --- |" + " --- |" * len(cols)]
        for row in rows:
            for seed in seeds:
                points = row.results[0].per_terrain.get(seed, {}).get("points", "")
                cells = [_num(row.terrain(seed, k)["mean"]) for k in keys]
                lines.append(
                    f"| {row.vehicle} | {row.label} | {seed} | {points} | "
                    + " | ".join(cells)
                    + " |"
                )
        return lines
    lines += [
        f"Over the {len(seeds)} terrains (mean over draws per terrain; median, and the worst and "
        "best terrain; each terrain in table_I_terrains.csv):",
        "",
        "| vehicle | method | " + " | ".join(cols) + " |",
        "| --- | --- |" + " --- |" * len(cols),
    ]
    for row in rows:
        cells = []
        for k in keys:
            v = np.array([row.terrain(seed, k)["mean"] for seed in seeds])
            v = v[np.isfinite(v)]
            cells.append(f"{np.median(v):.4f} ({v.min():.4f}-{v.max():.4f})" if len(v) else "")
        lines.append(f"| {row.vehicle} | {row.label} | " + " | ".join(cells) + " |")
    return lines


def write_table(results: list[EvalResult], out_dir: str | Path, command: str = "") -> None:
    """Write ``table_I.md``, ``table_I.csv``, ``table_I_draws.csv`` and, where a dataset has
    several terrains, ``table_I_terrains.csv`` (module docstring) into ``out_dir``.

    Raises:
        ValueError: a group mixes vehicles or methods (:func:`table_rows`).
    """
    out = Path(out_dir)
    rows = table_rows(results)
    atomic_write_bytes(out / "table_I.csv", _per_checkpoint_csv(results))
    atomic_write_bytes(out / "table_I_draws.csv", _draws_csv(rows))
    if any(r.per_terrain for r in results):
        atomic_write_bytes(out / "table_I_terrains.csv", _terrains_csv(results))
    scenes = list(dict.fromkeys(row.scene for row in rows))
    title = "# Table I: traversability classification"
    if scenes == [""] or scenes == ["eval"]:
        title += " on the eval scene"
    lines = [title, ""]
    if command:
        lines += ["Made by:", "", f"    {command}", ""]
    titled = scenes != [""]
    for scene in scenes:
        lines += _section([row for row in rows if row.scene == scene], scene, titled)
    atomic_write_bytes(out / "table_I.md", ("\n".join(lines).rstrip("\n") + "\n").encode())
