"""Evaluation on a held-out scene with ground-truth classes (the paper's Table I and fig. 6).

Classification: every point of the eval dataset's tiles (each tile's own core points, the
network run over the whole tile with its margin for context) with its true semantic class:
terrain surface classes (ground, trail, rough, bump, pothole, slope) are positive, obstacles
(tree, bush, pillar, rock) negative. Reported: AUROC of the normal score and, at the 0.5
threshold, the rate of points put on the right side (traversable for terrain, non-traversable
for obstacles):

- ``mean_tpr``, the paper's "mean of each class's true positive rate": the mean of the two
  classes' rates, traversable (all terrain points) and non-traversable (all obstacle points),
  i.e. the balanced accuracy at 0.5. The paper's Table I gives exactly 0.5000 for the collapsed
  SVDDs on both datasets, which is this mean when every point falls on one side; a mean over
  semantic classes would give the share of classes on that side instead.
- ``tpr``, the same rate per semantic class, and ``mean_class_tpr``, its mean over the ten
  classes (a collapse onto "traversable" gives 0.6 there). This is the diagnostic: it shows
  which terrain a vehicle rates non-traversable (bumps, potholes and slopes it never drove).

Regression: on the eval dataset's positives (the vehicle's own wheel contacts on the eval
scene, never seen in training), per labelled (point, wheel): Gaussian NLL of the label / static
load, mean absolute error of the mean relative to the static wheel load, and the coverage of the
one-sigma interval (0.683 for a calibrated Gaussian).
"""

from __future__ import annotations

import csv
import io
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.stats import rankdata

from scate_gym.io import atomic_write_bytes
from scate_gym.progress import progress_bar
from scate_gym.semantics import SemanticClass
from scate_model.learn.data import TrainingData
from scate_model.learn.losses import gaussian_nll
from scate_model.learn.predictor import Predictor

__all__ = [
    "NEGATIVE_CLASSES",
    "POSITIVE_CLASSES",
    "EvalResult",
    "auroc",
    "classification_rates",
    "evaluate",
    "plot_cloud",
    "write_table",
]

POSITIVE_CLASSES = (
    SemanticClass.GROUND,
    SemanticClass.TRAIL,
    SemanticClass.ROUGH,
    SemanticClass.BUMP,
    SemanticClass.POTHOLE,
    SemanticClass.SLOPE,
)
NEGATIVE_CLASSES = (
    SemanticClass.TREE,
    SemanticClass.BUSH,
    SemanticClass.PILLAR,
    SemanticClass.ROCK,
)


def auroc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve: P(score of a positive > score of a negative), ties count half
    (the Mann-Whitney U statistic)."""
    label = np.asarray(label, dtype=bool)
    n_pos, n_neg = int(label.sum()), int((~label).sum())
    if n_pos == 0 or n_neg == 0:
        raise ValueError(f"AUROC needs both classes, got {n_pos} positives and {n_neg} negatives")
    ranks = rankdata(score)
    return float((ranks[label].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def classification_rates(
    score: np.ndarray, semantic: np.ndarray, threshold: float = 0.5
) -> dict[str, Any]:
    """Rates of points on the right side of ``threshold`` (module docstring).

    Args:
        score: (N,) normal scores in [0, 1].
        semantic: (N,) :class:`~scate_gym.semantics.SemanticClass` values; classes that are
            neither terrain nor obstacle are ignored.

    Returns:
        The :class:`EvalResult` fields ``mean_tpr``, ``tpr_traversable``,
        ``tpr_non_traversable``, ``mean_class_tpr``, ``tpr`` and ``points`` (per class name).

    Raises:
        ValueError: no terrain or no obstacle point.
    """
    # float64: NumPy compares a float32 array with a Python float in float32, which would move
    # a threshold that lies between two float32 values (0.5 itself is exact either way)
    score, semantic = np.asarray(score, dtype=np.float64), np.asarray(semantic)
    positive = np.isin(semantic, [int(c) for c in POSITIVE_CLASSES])
    negative = np.isin(semantic, [int(c) for c in NEGATIVE_CLASSES])
    if not positive.any() or not negative.any():
        raise ValueError(
            f"the rates need terrain and obstacle points, got {int(positive.sum())} terrain "
            f"and {int(negative.sum())} obstacle points"
        )
    tpr, points = {}, {}
    for c in (*POSITIVE_CLASSES, *NEGATIVE_CLASSES):
        sel = semantic == int(c)
        if not sel.any():
            continue
        right = score[sel] >= threshold if c in POSITIVE_CLASSES else score[sel] < threshold
        tpr[c.name] = float(right.mean())
        points[c.name] = int(sel.sum())
    trav = float((score[positive] >= threshold).mean())
    non = float((score[negative] < threshold).mean())
    return {
        "mean_tpr": 0.5 * (trav + non),
        "tpr_traversable": trav,
        "tpr_non_traversable": non,
        "mean_class_tpr": float(np.mean(list(tpr.values()))),
        "tpr": tpr,
        "points": points,
    }


@dataclass
class EvalResult:
    """Figures of one checkpoint on one eval dataset."""

    method: str
    vehicle: str
    auroc: float
    mean_tpr: float
    """The paper's mean TPR: (traversable rate + non-traversable rate) / 2 at 0.5."""
    tpr_traversable: float
    """Share of the terrain points scored >= 0.5."""
    tpr_non_traversable: float
    """Share of the obstacle points scored < 0.5."""
    mean_class_tpr: float
    """Mean of ``tpr`` over the semantic classes present (a diagnostic, not the paper's)."""
    tpr: dict[str, float]
    points: dict[str, int]
    reg_pairs: int
    reg_nll: float
    reg_mae_rel: float
    reg_coverage_1sigma: float
    checkpoint: str = ""
    data: str = ""
    extra: dict[str, float] = field(default_factory=dict)


@dataclass
class CloudPrediction:
    """Per core point of the eval cloud: xyz (N, 3) [m], semantic (N,), score (N,), predicted
    mean force / static load averaged over wheels at the reference state (N,)."""

    xyz: np.ndarray
    semantic: np.ndarray
    score: np.ndarray
    force_rel: np.ndarray


def evaluate(
    predictor: Predictor, data: TrainingData, *, ref_speed_mps: float = 3.0, progress: bool = False
) -> tuple[EvalResult, CloudPrediction]:
    """Classification and regression figures of ``predictor`` on ``data`` (module docstring).

    ``ref_speed_mps`` (heading 0, i.e. +x) is the state of the per-point force map of fig. 6(c).
    """
    xyz, sem, score, force = [], [], [], []
    nll, err, cover = [], [], []
    wheels = predictor.num_wheels
    bar = progress_bar(len(data.tiles), "eval tiles", "tile", enabled=progress)
    for i in range(len(data.tiles)):
        bar.update(1)
        tile = data.tiles[i]
        core = data.dataset.load_tile(i)["core"]
        if core.sum() == 0 or len(tile.points) < predictor.min_points:
            continue
        feats = predictor.features(tile.points - tile.points.mean(axis=0))
        s = predictor.score(feats).cpu().numpy()
        xyz.append(tile.points[core])
        sem.append(tile.semantic[core])
        score.append(s[core])
        fc = feats[torch.from_numpy(core)]
        n = len(fc)
        f_sum = torch.zeros(n)
        for w in range(wheels):
            mu, _ = predictor.wheel_force(
                fc,
                torch.full((n,), ref_speed_mps),
                torch.zeros(n),
                torch.full((n,), w, dtype=torch.int64),
            )
            f_sum += mu.cpu()
        force.append((f_sum / wheels / predictor.static_wheel_load_n).numpy())
        # regression on this tile's core positives
        for w in range(wheels):
            mask = core & np.isfinite(tile.target[:, w])
            if not mask.any():
                continue
            fm = feats[torch.from_numpy(mask)]
            mu, sd = predictor.wheel_force(
                fm,
                torch.from_numpy(tile.speed[mask, w]).float(),
                torch.from_numpy(tile.heading[mask, w]).float(),
                torch.full((int(mask.sum()),), w, dtype=torch.int64),
            )
            mu = mu.cpu() / predictor.static_wheel_load_n
            sd = sd.cpu() / predictor.static_wheel_load_n
            t = torch.from_numpy(tile.target[mask, w])
            nll.append(gaussian_nll(mu, sd, t).numpy())
            err.append(torch.abs(mu - t).numpy())
            cover.append((torch.abs(mu - t) <= sd).numpy())
    bar.close()
    pred = CloudPrediction(
        np.concatenate(xyz), np.concatenate(sem), np.concatenate(score), np.concatenate(force)
    )
    positive = np.isin(pred.semantic, [int(c) for c in POSITIVE_CLASSES])
    known = positive | np.isin(pred.semantic, [int(c) for c in NEGATIVE_CLASSES])
    rates = classification_rates(pred.score, pred.semantic)
    nll_a = np.concatenate(nll) if nll else np.zeros(0)
    result = EvalResult(
        method=predictor.method,
        vehicle=predictor.vehicle,
        auroc=auroc(pred.score[known], positive[known]),
        **rates,
        reg_pairs=len(nll_a),
        reg_nll=float(nll_a.mean()) if len(nll_a) else float("nan"),
        reg_mae_rel=float(np.concatenate(err).mean()) if err else float("nan"),
        reg_coverage_1sigma=float(np.concatenate(cover).mean()) if cover else float("nan"),
        data=str(data.folder),
    )
    return result, pred


def row_labels(results: list[EvalResult]) -> list[str]:
    """One row name per result: its method, or ``method (checkpoint)`` where more than one
    result has the same vehicle and method (seeds or recipes of one method side by side), so
    that no row of the Markdown tables stands for two checkpoints."""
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


def write_table(results: list[EvalResult], out_dir: str | Path, command: str = "") -> None:
    """Table I as ``table_I.md`` and ``table_I.csv`` (one row per checkpoint, with per-class
    TPRs and the regression figures; in the Markdown summary one row per method, or per
    checkpoint where a vehicle has several of one method, see :func:`row_labels`)."""
    out = Path(out_dir)
    classes = [c.name for c in (*POSITIVE_CLASSES, *NEGATIVE_CLASSES)]
    buf = io.StringIO()
    writer = csv.writer(buf)
    head = ["vehicle", "method", "auroc", "mean_tpr", "tpr_traversable", "tpr_non_traversable"]
    head += ["mean_class_tpr"] + [f"tpr_{c}" for c in classes]
    head += ["reg_pairs", "reg_nll", "reg_mae_rel", "reg_coverage_1sigma", "checkpoint"]
    writer.writerow(head)
    for r in results:
        row = [r.vehicle, r.method, f"{r.auroc:.4f}", f"{r.mean_tpr:.4f}"]
        row += [f"{r.tpr_traversable:.4f}", f"{r.tpr_non_traversable:.4f}"]
        row += [f"{r.mean_class_tpr:.4f}"]
        row += [f"{r.tpr[c]:.4f}" if c in r.tpr else "" for c in classes]
        row += [r.reg_pairs, f"{r.reg_nll:.4f}", f"{r.reg_mae_rel:.4f}"]
        row += [f"{r.reg_coverage_1sigma:.4f}", r.checkpoint]
        writer.writerow(row)
    atomic_write_bytes(out / "table_I.csv", buf.getvalue().encode())
    vehicles = list(dict.fromkeys(r.vehicle for r in results))
    labels = row_labels(results)
    lines = ["# Table I: traversability classification on the eval scene", ""]
    if command:
        lines += ["Made by:", "", f"    {command}", ""]
    lines += ["| method | " + " | ".join(f"{v} AUROC | {v} mean TPR" for v in vehicles) + " |"]
    lines += ["| --- |" + " --- | --- |" * len(vehicles)]
    by = {(r.vehicle, label): r for r, label in zip(results, labels, strict=True)}
    for label in dict.fromkeys(labels):
        cells = []
        for v in vehicles:
            r = by.get((v, label))
            cells += [f"{r.auroc:.4f}", f"{r.mean_tpr:.4f}"] if r else ["", ""]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Mean TPR is the paper's: the mean of the traversable rate (terrain points scored >= 0.5)",
        "and the non-traversable rate (obstacle points scored < 0.5).",
        "",
        "Per-class TPR at 0.5 (terrain classes: traversable; obstacles: not), and their mean over",
        "the classes:",
        "",
    ]
    lines += [
        "| vehicle | method | traversable | non-traversable | "
        + " | ".join(classes)
        + " | class mean |"
    ]
    lines += ["| --- | --- | --- | --- |" + " --- |" * len(classes) + " --- |"]
    for r, label in zip(results, labels, strict=True):
        cells = [f"{r.tpr_traversable:.3f}", f"{r.tpr_non_traversable:.3f}"]
        cells += [f"{r.tpr[c]:.3f}" if c in r.tpr else "" for c in classes]
        cells += [f"{r.mean_class_tpr:.3f}"]
        lines.append(f"| {r.vehicle} | {label} | " + " | ".join(cells) + " |")
    lines += ["", "Regression on the eval scene's positives (force / static wheel load):", ""]
    lines += ["| vehicle | method | pairs | NLL | MAE (x static load) | 1-sigma coverage |"]
    lines += ["| --- | --- | --- | --- | --- | --- |"]
    for r, label in zip(results, labels, strict=True):
        lines.append(
            f"| {r.vehicle} | {label} | {r.reg_pairs} | {r.reg_nll:.3f} | "
            f"{r.reg_mae_rel:.3f} | {r.reg_coverage_1sigma:.3f} |"
        )
    atomic_write_bytes(out / "table_I.md", ("\n".join(lines) + "\n").encode())


def plot_cloud(pred: CloudPrediction, path: str | Path, title: str, max_points: int = 200_000):
    """Bird's-eye PNG of the eval cloud: (a) true classes, (b) normal score, (c) predicted force
    / static load (the paper's fig. 6 (b) and (c))."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)
    idx = np.arange(len(pred.xyz))
    if len(idx) > max_points:
        idx = rng.choice(idx, max_points, replace=False)
    idx = idx[np.argsort(pred.xyz[idx, 2])]  # draw high points last
    x, y = pred.xyz[idx, 0], pred.xyz[idx, 1]
    obstacle = np.isin(pred.semantic[idx], [int(c) for c in NEGATIVE_CLASSES])
    fig, axes = plt.subplots(1, 3, figsize=(18, 6.3))
    axes[0].scatter(x, y, c=np.where(obstacle, 1.0, 0.0), s=0.2, cmap="coolwarm", vmin=0, vmax=1)
    axes[0].set_title("ground truth (red: obstacle classes)")
    im = axes[1].scatter(x, y, c=pred.score[idx], s=0.2, cmap="RdYlGn", vmin=0, vmax=1)
    axes[1].set_title("normal score (>= 0.5 traversable)")
    fig.colorbar(im, ax=axes[1], fraction=0.046)
    trav = pred.score[idx] >= 0.5
    im = axes[2].scatter(
        x[trav], y[trav], c=pred.force_rel[idx][trav], s=0.2, cmap="viridis", vmin=0.5, vmax=2.5
    )
    axes[2].scatter(x[~trav], y[~trav], c="lightgrey", s=0.2)
    axes[2].set_title("predicted peak force / static load (traversable points)")
    fig.colorbar(im, ax=axes[2], fraction=0.046)
    for ax in axes:
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.suptitle(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=72)
    plt.close(fig)
    atomic_write_bytes(Path(path), buf.getvalue())
