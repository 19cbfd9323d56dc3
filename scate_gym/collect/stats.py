"""Summaries of a PU dataset: counts per class and label, force statistics, a bird's-eye PNG.

Reads one tile at a time. Semantic classes are used here, for reporting only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from scate_gym.collect.dataset import PUDataset
from scate_gym.io import atomic_write
from scate_gym.semantics import SemanticClass

__all__ = ["dataset_stats", "format_stats", "plot_birds_eye"]


def dataset_stats(data: PUDataset) -> dict[str, Any]:
    """Counts per semantic class (all / positive), positives per wheel, and per class the
    distribution of the largest per-wheel peak force relative to the static wheel load."""
    vehicle = data.manifest["vehicle"]
    n_wheels = data.num_wheels
    static = vehicle["mass_kg"] * 9.81 / n_wheels
    per_class: dict[str, dict[str, float]] = {}
    rel_by_class: dict[str, list[np.ndarray]] = {}
    per_wheel = np.zeros(n_wheels, np.int64)
    total = positives = 0
    for i in range(len(data)):
        tile, sem = data.load_tile(i), data.load_semantic(i)
        core = tile["core"]
        sem, pos = sem[core], tile["positive"][core]
        peak = tile["force_peak_n"][core]
        total += int(core.sum())
        positives += int(pos.sum())
        per_wheel += np.isfinite(peak).sum(axis=0)
        rel = np.nanmax(np.where(np.isfinite(peak), peak, -np.inf), axis=1) / static
        for c in np.unique(sem).tolist():
            name = SemanticClass(c).name
            entry = per_class.setdefault(name, {"points": 0, "positives": 0})
            mine = sem == c
            entry["points"] += int(mine.sum())
            entry["positives"] += int((mine & pos).sum())
            if (mine & pos).any():
                rel_by_class.setdefault(name, []).append(rel[mine & pos])
    for name, parts in rel_by_class.items():
        r = np.concatenate(parts)
        per_class[name].update(
            peak_rel_median=float(np.median(r)),
            peak_rel_p90=float(np.percentile(r, 90)),
            peak_rel_max=float(r.max()),
        )
    return {
        "vehicle": vehicle["name"],
        "scene": data.manifest["scene"]["name"],
        "points": total,
        "positives": positives,
        "positive_fraction": positives / total if total else 0.0,
        "positives_per_wheel": per_wheel.tolist(),
        "per_class": per_class,
    }


def format_stats(stats: dict[str, Any]) -> str:
    """Human-readable table of :func:`dataset_stats`."""
    lines = [
        f"{stats['vehicle']} on {stats['scene']}: {stats['points']} points, "
        f"{stats['positives']} positive ({100 * stats['positive_fraction']:.2f} %), "
        f"positives per wheel {stats['positives_per_wheel']}",
        f"{'class':<8} {'points':>10} {'positive':>9}  peak force / static load "
        "(median, p90, max over positives)",
    ]
    for name, e in sorted(stats["per_class"].items(), key=lambda kv: SemanticClass[kv[0]]):
        force = ""
        if "peak_rel_median" in e:
            force = (
                f"  {e['peak_rel_median']:.2f}  {e['peak_rel_p90']:.2f}  {e['peak_rel_max']:.2f}"
            )
        lines.append(f"{name:<8} {e['points']:>10} {e['positives']:>9}{force}")
    return "\n".join(lines)


def plot_birds_eye(data: PUDataset, path: Path, max_unlabeled: int = 400_000) -> None:
    """Bird's-eye PNG: unlabeled points grey, positives coloured by peak force relative to the
    static wheel load (the paper's figure 1, second row)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vehicle = data.manifest["vehicle"]
    static = vehicle["mass_kg"] * 9.81 / data.num_wheels
    fig, ax = plt.subplots(figsize=(9, 9), dpi=120)
    total = sum(t["points"] for t in data.tiles)
    keep_every = max(1, total // max_unlabeled)
    pos_xy, pos_val = [], []
    for i in range(len(data)):
        tile = data.load_tile(i)
        core = tile["core"]
        pts, pos = tile["points"][core], tile["positive"][core]
        un = pts[~pos][::keep_every]
        ax.scatter(un[:, 0], un[:, 1], s=0.2, c="0.75", linewidths=0, rasterized=True)
        peak = tile["force_peak_n"][core][pos]
        pos_xy.append(pts[pos, :2])
        pos_val.append(np.nanmax(np.where(np.isfinite(peak), peak, -np.inf), axis=1) / static)
    if pos_xy:
        xy, val = np.concatenate(pos_xy), np.concatenate(pos_val)
        sc = ax.scatter(xy[:, 0], xy[:, 1], s=1.0, c=val, cmap="inferno", vmin=0.5,
                        vmax=max(2.0, float(np.percentile(val, 99)) if len(val) else 2.0),
                        linewidths=0, rasterized=True)  # fmt: skip
        fig.colorbar(sc, ax=ax, shrink=0.7, label="peak wheel force / static load")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{vehicle['name']} on {data.manifest['scene']['name']}: positives by force")
    try:
        atomic_write(path, fig.savefig)
    finally:
        plt.close(fig)
