"""Diagnostics of a trained model on labelled data: the logic behind ``scate-diag``.

Each function reads the simulator's semantic classes (labels the training never reads), so
its figures describe a checkpoint or a dataset; they are not results (Table I is
``scate-eval``'s). Every function returns a JSON-able dict; :mod:`scate_model.cli.diag` prints
it as Markdown tables or writes it with ``--json``.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Terrain, generate, load_scene
from scate_model.learn.calibrate import otsu_threshold, sample_tiles, sampled_tile_scores
from scate_model.learn.calibrate import tile_scores as _tile_scores
from scate_model.learn.config import TrainConfig
from scate_model.learn.data import TrainingData
from scate_model.learn.evaluate import (
    NEGATIVE_CLASSES,
    POSITIVE_CLASSES,
    auroc,
    classification_rates,
    evaluate,
)
from scate_model.learn.predictor import Predictor

__all__ = [
    "HEIGHT_EDGES_M",
    "SLOPE_EDGES_DEG",
    "balanced_accuracy",
    "class_scores",
    "crop_prior",
    "ground_slope_deg",
    "height_above_ground",
    "pu_auc",
    "scene_terrain",
    "seed_rows",
    "seed_summary",
    "threshold_rules",
    "weights_hash",
]

HEIGHT_EDGES_M = (-np.inf, 0.1, 0.3, 0.6, 1.0, 2.0, 4.0, np.inf)
"""Bins of height above the true ground [m] of :func:`class_scores`' obstacle table."""
SLOPE_EDGES_DEG = (0, 5, 10, 15, 20, 25, 30, 40, 90)
"""Bins of true ground slope [deg] of :func:`class_scores`' terrain table."""
GRID = np.linspace(0.0, 1.0, 1001)
"""Thresholds searched for the best single threshold on the data (a bound that reads labels)."""

_TERRAIN = [int(c) for c in POSITIVE_CLASSES]
_OBSTACLE = [int(c) for c in NEGATIVE_CLASSES]


def _bin_name(lo: float, hi: float) -> str:
    if not np.isfinite(lo):
        return f"< {hi:g}"
    if not np.isfinite(hi):
        return f">= {lo:g}"
    return f"{lo:g}-{hi:g}"


def balanced_accuracy(
    score: np.ndarray, semantic: np.ndarray, thresholds: np.ndarray
) -> np.ndarray:
    """(T,) the paper's mean TPR: the mean of the terrain rate (score >= t) and the obstacle
    rate (score < t) for each threshold ``t`` of ``thresholds`` (T,), on scores (N,) with
    semantic classes (N,).

    Raises:
        ValueError: no terrain or no obstacle point.
    """
    pos = np.sort(score[np.isin(semantic, _TERRAIN)])
    neg = np.sort(score[np.isin(semantic, _OBSTACLE)])
    if len(pos) == 0 or len(neg) == 0:
        raise ValueError(f"need terrain and obstacle points, got {len(pos)} and {len(neg)}")
    thresholds = np.asarray(thresholds, dtype=np.float64)
    trav = 1.0 - np.searchsorted(pos, thresholds, side="left") / len(pos)
    non = np.searchsorted(neg, thresholds, side="left") / len(neg)
    return 0.5 * (trav + non)


def _rates(score: np.ndarray, semantic: np.ndarray, t: float) -> dict[str, float]:
    """A rule's row: its threshold and :func:`~scate_model.learn.evaluate.classification_rates`
    at it (compared in float64, as :func:`balanced_accuracy` does)."""
    r = classification_rates(score, semantic, t)
    keys = ("tpr_traversable", "tpr_non_traversable", "mean_tpr")
    return {"threshold": float(t), **{k: r[k] for k in keys}}


def scene_terrain(scene: str | Path) -> Terrain:
    """The terrain of a fixed-layout scene (a shipped name or a scene TOML), as the env builds
    it: generated from its ``layout_seed`` (0 for a procedural scene)."""
    spec = load_scene(scene)
    return generate(spec, spec.layout_seed if spec.layout_seed is not None else 0)


def height_above_ground(terrain: Terrain, xyz: np.ndarray) -> np.ndarray:
    """(N,) height [m] of (N, 3) points [m] in the scene's frame above ``terrain``'s ground."""
    return xyz[:, 2] - terrain.height_at(xyz[:, 0].astype(float), xyz[:, 1].astype(float))


def ground_slope_deg(
    terrain: Terrain, x: np.ndarray, y: np.ndarray, step_m: float = 0.15
) -> np.ndarray:
    """(N,) slope [deg] of ``terrain``'s heightfield at (N,) points x, y [m] (scene frame):
    central differences over +-``step_m``."""
    if not step_m > 0:
        raise ValueError(f"step_m must be > 0 [m], got {step_m}")
    gx = (terrain.height_at(x + step_m, y) - terrain.height_at(x - step_m, y)) / (2 * step_m)
    gy = (terrain.height_at(x, y + step_m) - terrain.height_at(x, y - step_m)) / (2 * step_m)
    return np.degrees(np.arctan(np.hypot(gx, gy)))


def _binned_pass_rates(
    value: np.ndarray, score: np.ndarray, select: dict[str, np.ndarray], edges: Sequence[float]
) -> dict[str, Any]:
    """Per row of ``select`` (name -> mask) and bin of ``value``: point count and the share
    scored >= 0.5 (None for an empty bin)."""
    bins = list(itertools.pairwise(edges))
    rows = {}
    for name, sel in select.items():
        cells = []
        for lo, hi in bins:
            m = sel & (value >= lo) & (value < hi)
            n = int(m.sum())
            cells.append({"points": n, "share_traversable": float((score[m] >= 0.5).mean())
                          if n else None})  # fmt: skip
        rows[name] = cells
    return {"bins": [_bin_name(lo, hi) for lo, hi in bins], "rows": rows}


def class_scores(
    predictor: Predictor,
    data: TrainingData,
    percentiles: Sequence[float] = (5, 25, 50, 75, 95),
    *,
    scene: str | Path | None = None,
    slope_step_m: float = 0.15,
    progress: bool = False,
) -> dict[str, Any]:
    """Where ``predictor``'s normal scores fall, per semantic class, on every core point of
    ``data`` (an eval or val dataset) as ``scate-eval`` scores them.

    Returns ``vehicle``, ``method``, ``auroc``, ``mean_tpr`` (at 0.5), ``classes`` (per class
    name: ``points`` and ``percentiles``, a list aligned with ``percentiles``), ``best`` (the
    best single threshold on this data and its mean TPR: an upper bound for any
    re-thresholding, it reads the labels). With ``scene`` (the scene ``data`` was collected
    on), also ``obstacle_heights`` (per obstacle class and bin of :data:`HEIGHT_EDGES_M`
    above the true ground: count and share scored >= 0.5, plus ``low_share``, the share of the
    obstacle points scored traversable that lie < 0.3 m above the ground) and
    ``terrain_slopes`` (per terrain class and bin of :data:`SLOPE_EDGES_DEG` of the true ground
    slope over +-``slope_step_m``: count and share scored >= 0.5).
    """
    result, cloud = evaluate(predictor, data, progress=progress)
    score, semantic = cloud.score, cloud.semantic
    classes = {}
    for c in (*POSITIVE_CLASSES, *NEGATIVE_CLASSES):
        s = score[semantic == int(c)]
        if len(s):
            classes[SemanticClass(c).name] = {
                "points": len(s),
                "percentiles": [float(v) for v in np.percentile(s, percentiles)],
            }
    ba = balanced_accuracy(score, semantic, GRID)
    best = int(ba.argmax())
    out: dict[str, Any] = {
        "vehicle": predictor.vehicle,
        "method": predictor.method,
        "data": str(data.folder),
        "auroc": float(result.auroc),
        "mean_tpr": float(result.mean_tpr),
        "percentile_levels": [float(q) for q in percentiles],
        "classes": classes,
        "best": {"threshold": float(GRID[best]), "mean_tpr": float(ba[best])},
    }
    if scene is not None:
        terrain = scene_terrain(scene)
        height = height_above_ground(terrain, cloud.xyz)
        obstacle = {SemanticClass(c).name: semantic == int(c) for c in NEGATIVE_CLASSES}
        out["obstacle_heights"] = _binned_pass_rates(height, score, obstacle, HEIGHT_EDGES_M)
        missed = np.isin(semantic, _OBSTACLE) & (score >= 0.5)
        out["obstacle_heights"]["missed"] = int(missed.sum())
        out["obstacle_heights"]["low_share"] = (
            float((height[missed] < 0.3).mean()) if missed.any() else None
        )
        xy = cloud.xyz[:, :2].astype(np.float64)
        slope = ground_slope_deg(terrain, xy[:, 0], xy[:, 1], slope_step_m)
        terrain_sel = {SemanticClass(c).name: semantic == int(c) for c in POSITIVE_CLASSES}
        terrain_sel["all terrain"] = np.isin(semantic, _TERRAIN)
        out["terrain_slopes"] = _binned_pass_rates(slope, score, terrain_sel, SLOPE_EDGES_DEG)
        out["terrain_slopes"]["step_m"] = float(slope_step_m)
    return out


def _logit(s: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    s = np.clip(s, eps, 1.0 - eps)
    return np.log(s / (1.0 - s))


def threshold_rules(
    predictor: Predictor,
    data: TrainingData,
    *,
    train_data: TrainingData | None = None,
    tiles: int = 8,
    shares: Sequence[float] = (0.99, 0.95, 0.9, 0.8),
    progress: bool = False,
) -> dict[str, Any]:
    """Label-free rules for ``predictor``'s traversable threshold, scored on the labelled
    ``data`` (every core point, as ``scate-eval``).

    The rules: the score 0.5 itself (the checkpoint's own midpoint); for each ``share`` of
    ``shares``, the score that this share of the training positives reach (the threshold of
    ``SMPPIAgent(contact_share=share)``, from the checkpoint's stored quantiles, where it has
    them); with ``train_data``, Otsu's threshold of the scores, and of their logit, of every
    point of ``tiles`` whole training tiles (the tiles
    :func:`scate_model.learn.calibrate.sample_tiles` draws, as ``score_midpoint = "otsu"``
    calibrates). Returns ``auroc`` and ``rules``: a list of ``{"rule", "threshold",
    "tpr_traversable", "tpr_non_traversable", "mean_tpr"}``, then ``best``: the best single
    threshold on ``data``, which reads the labels (a bound, not a rule).
    """
    for s in shares:
        if not 0.0 < s < 1.0:
            raise ValueError(f"a contact share must be in (0, 1), got {s}")
    result, cloud = evaluate(predictor, data, progress=progress)
    rules: dict[str, float] = {"0.5": 0.5}
    has_quantiles = predictor.meta.get("positive_score_quantiles") is not None
    if has_quantiles:
        for s in shares:
            rules[f"contact share {s:g}"] = float(predictor.positive_score_quantile(1.0 - s))
    train_points = None
    if train_data is not None:
        per_tile, drawn = sampled_tile_scores(predictor.checkpoint, train_data, max_tiles=tiles)
        train_scores = np.concatenate(per_tile)
        lt = _logit(train_scores)
        logit_t = otsu_threshold(lt, value_range=(float(lt.min()), float(lt.max())))
        rules["Otsu, training tiles' scores"] = float(otsu_threshold(train_scores))
        rules["Otsu, their logit"] = float(1.0 / (1.0 + np.exp(-logit_t)))
        train_points = {"tiles": [int(t) for t in drawn], "points": len(train_scores)}
    rows = [{"rule": name, **_rates(cloud.score, cloud.semantic, t)} for name, t in rules.items()]
    ba = balanced_accuracy(cloud.score, cloud.semantic, GRID)
    return {
        "vehicle": predictor.vehicle,
        "method": predictor.method,
        "auroc": float(result.auroc),
        "stored_quantiles": has_quantiles,
        "training_tiles": train_points,
        "rules": rows,
        "best": {"threshold": float(GRID[ba.argmax()]), "mean_tpr": float(ba.max())},
    }


def pu_auc(predictor: Predictor, train_data: TrainingData, tiles: int = 8) -> dict[str, Any]:
    """Whether the label-free PU-AUC could select checkpoints: on the core points of ``tiles``
    whole tiles of the training dataset ``train_data`` (drawn with seed 0 among those with
    positives, as :mod:`scate_model.learn.calibrate` draws them), ``pu_auc`` is the AUROC of
    the normal score between the positives (wheel contacts) and the unlabeled points (no
    class label), ``train_pn_auc`` the AUROC between terrain and obstacle points by the
    simulator's classes (what Table I measures, here on the training scene). Under PU
    learning's "selected completely at random" assumption the first is an increasing affine
    function of the second; here the positives are the driven track, not a random sample.
    """
    if tiles < 1:
        raise ValueError(f"tiles must be >= 1, got {tiles}")
    scores, positive, semantic = [], [], []
    for i in sample_tiles(train_data, predictor.min_points, tiles):
        core = train_data.dataset.load_tile(train_data.tile_index[i])["core"]
        scores.append(_tile_scores(predictor, train_data, i)[core])
        positive.append(train_data.tiles[i].positive[core])
        semantic.append(train_data.tiles[i].semantic[core])
    if not scores:
        raise ValueError("the training dataset has no tile with positives large enough")
    s, p, sem = (np.concatenate(a) for a in (scores, positive, semantic))
    terrain = np.isin(sem, _TERRAIN)
    known = terrain | np.isin(sem, _OBSTACLE)
    return {
        "vehicle": predictor.vehicle,
        "method": predictor.method,
        "points": len(s),
        "pu_auc": float(auroc(s, p)),
        "train_pn_auc": float(auroc(s[known], terrain[known])),
        "positive_share": float(p.mean()),
    }


def crop_prior(
    data: TrainingData, config: TrainConfig, batches: int = 40, seed: int = 0
) -> dict[str, Any]:
    """The class prior nnPU assumes, measured: training crops drawn as ``scate-train`` draws
    them for ``config`` (``batches`` batches, generator seeded with ``seed``) and, with the
    semantic classes, ``terrain_share_of_unlabeled`` (the share of terrain among the unlabeled
    crop points: the true ``class_prior``) and ``labelled_share`` (positives among all crop
    points)."""
    from scate_model.learn.train import draw_crops

    if batches < 1:
        raise ValueError(f"batches must be >= 1, got {batches}")
    rng = np.random.default_rng(seed)
    n_terrain = n_unlabeled = n_positive = 0
    for _ in range(batches):
        for crop in draw_crops(data, config, rng):
            unlabeled = ~crop.positive
            n_terrain += int(np.isin(crop.semantic[unlabeled], _TERRAIN).sum())
            n_unlabeled += int(unlabeled.sum())
            n_positive += int(crop.positive.sum())
    return {
        "vehicle": data.vehicle_name,
        "batches": batches,
        "terrain_share_of_unlabeled": n_terrain / max(n_unlabeled, 1),
        "labelled_share": n_positive / max(n_unlabeled + n_positive, 1),
        "class_prior": config.class_prior,
    }


def weights_hash(state: dict[str, Any]) -> str:
    """sha256 over a ``state_dict``'s tensors (names, shapes, dtypes and bytes, in key order):
    the same weights in two files give the same hash."""
    h = hashlib.sha256()
    for name in sorted(state):
        t = state[name].detach().cpu().contiguous()
        h.update(f"{name}:{tuple(t.shape)}:{t.dtype}".encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def seed_rows(eval_dirs: Sequence[str | Path]) -> list[dict[str, Any]]:
    """One row per checkpoint evaluated in the ``scate-eval --out`` folders ``eval_dirs``
    (their ``results.json``): vehicle, method, seed and steps (from the checkpoint's config),
    ``data_sha256`` (the training manifest's hash), ``objective`` (the label-free restart
    objective ``scate-train --restarts`` minimises, :func:`scate_model.learn.train.final_objective`,
    from the ``losses.csv`` of the checkpoint's run or the ``restarts`` record of its
    metadata; None without either), the Table I figures and ``weights_sha256``. A checkpoint
    evaluated twice (the same weights in two files or folders) gives one row, the last.

    Raises:
        FileNotFoundError: a folder without ``results.json``.
    """
    from scate_model.learn.checkpoint import load_checkpoint
    from scate_model.learn.train import final_objective

    out: dict[str, dict[str, Any]] = {}
    for folder in map(Path, eval_dirs):
        path = folder / "results.json"
        if not path.is_file():
            raise FileNotFoundError(f"{folder} is not a scate-eval --out folder: no results.json")
        for r in json.loads(path.read_text())["results"]:
            ckpt = Path(r["checkpoint"])
            checkpoint = load_checkpoint(ckpt)
            # a seed run's work folder: <work>/model.pt, or <work>.pt written with --out
            found = [
                f
                for f in (ckpt.parent / "losses.csv", ckpt.with_suffix("") / "losses.csv")
                if f.exists()
            ]
            objective = None
            restarts = checkpoint.meta.get("restarts")
            if found:
                objective = final_objective(found[0])
            elif restarts is not None:
                objective = restarts["objective"].get(str(checkpoint.config.seed))
            weights = weights_hash(checkpoint.model)
            out[weights] = {
                "vehicle": r["vehicle"],
                "method": r["method"],
                "seed": checkpoint.config.seed,
                "data_sha256": checkpoint.meta.get("dataset", {}).get("manifest_sha256"),
                "steps": checkpoint.config.steps,
                "class_prior": (
                    checkpoint.config.class_prior if checkpoint.method == "nnpu" else None
                ),
                "objective": objective,
                "auroc": r["auroc"],
                "mean_tpr": r["mean_tpr"],
                "tpr_traversable": r["tpr_traversable"],
                "tpr_non_traversable": r["tpr_non_traversable"],
                "weights_sha256": weights,
                "checkpoint": str(ckpt),
                "eval": str(folder),
            }
    return list(out.values())


def seed_summary(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (vehicle, method) of :func:`seed_rows`' rows: the seeds, the mean, smallest and
    largest AUROC and mean TPR; then per vehicle ``paper_order`` (whether the means are
    ScaTE > nnPU > both SVDDs; None when a method is missing) on each summary row."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["vehicle"], r["method"]), []).append(r)
    out = []
    for (vehicle, method), runs in sorted(groups.items()):
        au = [r["auroc"] for r in runs]
        tpr = [r["mean_tpr"] for r in runs]
        out.append(
            {
                "vehicle": vehicle,
                "method": method,
                "seeds": sorted(r["seed"] for r in runs),
                "auroc_mean": sum(au) / len(au),
                "auroc_min": min(au),
                "auroc_max": max(au),
                "mean_tpr_mean": sum(tpr) / len(tpr),
                "mean_tpr_min": min(tpr),
                "mean_tpr_max": max(tpr),
            }
        )
    for r in out:
        of = {s["method"]: s for s in out if s["vehicle"] == r["vehicle"]}
        r["paper_order"] = {k: _in_paper_order(of, k) for k in ("auroc_mean", "mean_tpr_mean")}
    return out


def _in_paper_order(by_method: dict[str, dict[str, Any]], key: str) -> bool | None:
    if not {"scate", "nnpu", "svdd", "soft_svdd"} <= by_method.keys():
        return None
    m = {k: v[key] for k, v in by_method.items()}
    return m["scate"] > m["nnpu"] > max(m["svdd"], m["soft_svdd"])
