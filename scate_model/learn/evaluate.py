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

Per-vehicle ground truth (``truth=``, :class:`TerrainTruth`): the semantic answer is the same
for every vehicle, but whether a vehicle can drive a bump depends on the vehicle. With a truth,
every point also gets its own vehicle's label (:func:`scate_gym.ground_truth.point_labels` on
the terrain the point was collected on, rebuilt from the dataset's manifest: obstacle points
are never traversable), and the result adds ``auroc_gt`` and ``mean_tpr_gt`` (the paper's mean
TPR on those labels: mean of the rates of truly traversable points scored >= threshold and of
truly non-traversable points scored < threshold), and per semantic class the share of points
the map calls traversable beside the share the truth does (``class_shares``). A dataset of
several terrains is scored pooled and per terrain (``per_terrain``).

Regression: on the eval dataset's positives (the vehicle's own wheel contacts on the eval
scene, never seen in training), per labelled (point, wheel): Gaussian NLL of the label / static
load, mean absolute error of the mean relative to the static wheel load, and the coverage of the
one-sigma interval (0.683 for a calibrated Gaussian).
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from scipy.stats import rankdata

from scate_gym.io import atomic_write_bytes
from scate_gym.progress import progress_bar
from scate_gym.semantics import SemanticClass
from scate_model.learn.data import TrainingData
from scate_model.learn.losses import gaussian_nll
from scate_model.learn.predictor import Predictor

if TYPE_CHECKING:
    from scate_gym.terrain import Terrain
    from scate_gym.vehicle import VehicleSpec

__all__ = [
    "NEGATIVE_CLASSES",
    "POSITIVE_CLASSES",
    "CloudPrediction",
    "EvalResult",
    "PointTruth",
    "TerrainTruth",
    "auroc",
    "class_shares",
    "classification_rates",
    "dataset_label",
    "evaluate",
    "plot_cloud",
    "truth_rates",
]

PointTruth = Callable[[int, np.ndarray, np.ndarray], np.ndarray]
"""``truth(terrain_seed, points_xyz (N, 3) world frame [m], semantic (N,)) -> (N,) bool``: is
each point traversable for the evaluated vehicle (obstacle-class points: False)."""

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
    threshold: float = 0.5
    """Score at or above which a point is called traversable."""
    scene: str = ""
    """The dataset's label: its scene, and for a procedural scene its split and terrain seeds
    (:func:`dataset_label`)."""
    split: str = ""
    """The dataset's seed split (``train``, ``val``, ``test``); empty for a fixed scene."""
    terrain_seeds: list[int] = field(default_factory=list)
    auroc_gt: float = float("nan")
    """AUROC against the vehicle's own ground truth (NaN without a truth or with one class)."""
    mean_tpr_gt: float = float("nan")
    """The paper's mean TPR against the vehicle's own ground truth."""
    tpr_gt_traversable: float = float("nan")
    """Share of the points the vehicle's truth calls traversable scored >= threshold."""
    tpr_gt_non_traversable: float = float("nan")
    """Share of the points the vehicle's truth calls non-traversable scored < threshold."""
    class_shares: dict[str, dict[str, float]] = field(default_factory=dict)
    """Per semantic class: ``points``, ``map_traversable`` (share scored >= threshold) and,
    with a truth, ``truth_traversable`` (share the vehicle's truth calls traversable)."""
    per_terrain: dict[str, dict[str, float]] = field(default_factory=dict)
    """Per terrain seed (a string): ``points``, ``auroc``, ``mean_tpr``, ``auroc_gt``,
    ``mean_tpr_gt`` (NaN where a class is missing on that terrain)."""
    group: int = -1
    """Index of the group of training draws this result is pooled with in the tables; -1:
    a row of its own (:mod:`scate_model.learn.table`)."""


@dataclass
class CloudPrediction:
    """Per core point of the eval cloud: xyz (N, 3) world frame [m], semantic (N,), score (N,),
    predicted mean force / static load averaged over wheels at the reference state (N,), the
    terrain seed of each point (N,) int64 and, with a truth, its label (N,) bool."""

    xyz: np.ndarray
    semantic: np.ndarray
    score: np.ndarray
    force_rel: np.ndarray
    terrain_seed: np.ndarray | None = None
    truth: np.ndarray | None = None


def _auroc_or_nan(score: np.ndarray, label: np.ndarray) -> float:
    label = np.asarray(label, dtype=bool)
    return auroc(score, label) if label.any() and not label.all() else float("nan")


def truth_rates(
    score: np.ndarray, truth: np.ndarray, semantic: np.ndarray, threshold: float = 0.5
) -> dict[str, float]:
    """Table I against a vehicle's own ground truth.

    Args:
        score: (N,) normal scores.
        truth: (N,) bool, traversable for the vehicle.
        semantic: (N,) classes; points of neither terrain nor obstacle classes are ignored.

    Returns:
        ``auroc_gt``, ``mean_tpr_gt`` (mean of the two rates below), ``tpr_gt_traversable``
        (truly traversable points scored >= threshold), ``tpr_gt_non_traversable`` (the
        others scored < threshold); NaN where a side has no point.

    Raises:
        ValueError: the arrays differ in length.
    """
    score = np.asarray(score, dtype=np.float64)
    truth, semantic = np.asarray(truth, dtype=bool), np.asarray(semantic)
    if not len(score) == len(truth) == len(semantic):
        raise ValueError(
            f"score, truth and semantic must be of one length, got {len(score)}, {len(truth)} "
            f"and {len(semantic)}"
        )
    known = np.isin(semantic, [int(c) for c in (*POSITIVE_CLASSES, *NEGATIVE_CLASSES)])
    s, t = score[known], truth[known]
    trav = float((s[t] >= threshold).mean()) if t.any() else float("nan")
    non = float((s[~t] < threshold).mean()) if (~t).any() else float("nan")
    return {
        "auroc_gt": _auroc_or_nan(s, t),
        "mean_tpr_gt": 0.5 * (trav + non),
        "tpr_gt_traversable": trav,
        "tpr_gt_non_traversable": non,
    }


def class_shares(
    score: np.ndarray,
    semantic: np.ndarray,
    truth: np.ndarray | None = None,
    threshold: float = 0.5,
) -> dict[str, dict[str, float]]:
    """Per semantic class present: ``points``, ``map_traversable`` (the share of its points
    scored >= threshold) and, given ``truth`` (N,) bool, ``truth_traversable`` (the share the
    vehicle's ground truth calls traversable). "The compact car's map rejects bumps the 6x6's
    accepts" reads as BUMP ``map_traversable`` of the two vehicles."""
    score, semantic = np.asarray(score, dtype=np.float64), np.asarray(semantic)
    out: dict[str, dict[str, float]] = {}
    for c in (*POSITIVE_CLASSES, *NEGATIVE_CLASSES):
        sel = semantic == int(c)
        if not sel.any():
            continue
        entry = {
            "points": int(sel.sum()),
            "map_traversable": float((score[sel] >= threshold).mean()),
        }
        if truth is not None:
            entry["truth_traversable"] = float(np.asarray(truth, dtype=bool)[sel].mean())
        out[c.name] = entry
    return out


class TerrainTruth:
    """The per-vehicle ground truth of a dataset's points (a :data:`PointTruth`).

    Rebuilds each terrain of the dataset from its manifest
    (:func:`scate_gym.collect.terrains.dataset_terrain`, digest checked) once, and labels points
    with ``labeller(terrain, spec, points_xyz, semantic)``, by default
    :func:`scate_gym.ground_truth.point_labels`.

    Args:
        manifest: the dataset's manifest.
        spec: the vehicle to label for (default: the manifest's vehicle, the one that drove).
        labeller: replaces :func:`scate_gym.ground_truth.point_labels` (tests, other truths).

    Raises:
        ValueError: the manifest records no scene that can be rebuilt.
        ImportError: no ``labeller`` given and :mod:`scate_gym.ground_truth` is missing.
    """

    def __init__(
        self,
        manifest: dict[str, Any],
        spec: VehicleSpec | None = None,
        labeller: Callable[[Terrain, VehicleSpec, np.ndarray, np.ndarray], np.ndarray]
        | None = None,
    ) -> None:
        from scate_gym.config import from_dict
        from scate_gym.vehicle import VehicleSpec

        if "scene" not in manifest or "scene" not in manifest.get("config", {}):
            raise ValueError(
                "the dataset's manifest records no scene and terrain seed (not a scate-collect "
                "dataset of a scene): no ground truth can be built for it"
            )
        if labeller is None:
            from scate_gym.ground_truth import ground_truth, point_labels

            grids: dict[int, Any] = {}  # one GroundTruth per terrain, reused for every call

            def labeller(terrain: Terrain, spec: VehicleSpec, xyz: np.ndarray, sem: np.ndarray):
                if terrain.seed not in grids:
                    grids[terrain.seed] = ground_truth(terrain, spec)
                return point_labels(terrain, spec, xyz, sem, truth=grids[terrain.seed])

        self.manifest = manifest
        self.spec = spec if spec is not None else from_dict(VehicleSpec, manifest["vehicle"])
        self.labeller = labeller
        self._terrains: dict[int, Terrain] = {}
        self._labels: dict[tuple[int, str], np.ndarray] = {}

    def terrain(self, seed: int) -> Terrain:
        """The rebuilt terrain of ``seed`` (cached)."""
        from scate_gym.collect.terrains import dataset_terrain

        if seed not in self._terrains:
            self._terrains[seed] = dataset_terrain(self.manifest, seed)
        return self._terrains[seed]

    def __call__(self, seed: int, points_xyz: np.ndarray, semantic: np.ndarray) -> np.ndarray:
        """(N,) bool labels of ``points_xyz`` (N, 3) world frame [m] with classes ``semantic``
        (N,) on terrain ``seed``; the same points again (every checkpoint of a vehicle scores
        the same cloud) come from a cache."""
        import hashlib

        points_xyz, semantic = np.asarray(points_xyz), np.asarray(semantic)
        digest = hashlib.sha256(points_xyz.tobytes() + semantic.tobytes()).hexdigest()
        key = (int(seed), digest)
        if key not in self._labels:
            labels = np.asarray(
                self.labeller(self.terrain(int(seed)), self.spec, points_xyz, semantic)
            )
            if labels.shape != (len(points_xyz),):
                raise ValueError(
                    f"the ground truth gave labels of shape {labels.shape} for "
                    f"{len(points_xyz)} points; expected one bool per point"
                )
            self._labels[key] = labels.astype(bool)
        return self._labels[key]


def dataset_label(manifest: dict[str, Any]) -> str:
    """A dataset's name in the tables: its scene (``eval``), and for a procedural scene its
    split and terrain seeds (``random test 1000000-1000004``)."""
    from scate_gym.collect.terrains import format_seeds

    scene = manifest.get("scene", {})
    name = scene.get("name") or manifest.get("config", {}).get("scene", "")
    if "terrain_seeds" in scene:
        return f"{name} {scene['split']} {format_seeds(scene['terrain_seeds'])}"
    return str(name)


def evaluate(
    predictor: Predictor,
    data: TrainingData,
    *,
    truth: PointTruth | None = None,
    threshold: float = 0.5,
    ref_speed_mps: float = 3.0,
    progress: bool = False,
) -> tuple[EvalResult, CloudPrediction]:
    """Classification and regression figures of ``predictor`` on ``data`` (module docstring).

    ``truth`` adds the figures against the vehicle's own ground truth (:class:`TerrainTruth`);
    ``threshold`` is the score at or above which a point counts as traversable.
    ``ref_speed_mps`` (heading 0, i.e. +x) is the state of the per-point force map of fig. 6(c).

    Raises:
        ValueError: ``threshold`` outside [0, 1]; the cloud lacks terrain or obstacle points.
    """
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"threshold must lie in [0, 1], got {threshold}")
    xyz, sem, score, force, seeds = [], [], [], [], []
    nll, err, cover = [], [], []
    wheels = predictor.num_wheels
    has_scene = "scene" in data.manifest
    bar = progress_bar(len(data.tiles), "eval tiles", "tile", enabled=progress)
    for i in range(len(data.tiles)):
        bar.update(1)
        tile = data.tiles[i]
        core = data.dataset.load_tile(data.tile_index[i])["core"]
        if core.sum() == 0 or len(tile.points) < predictor.min_points:
            continue
        feats = predictor.features(tile.points - tile.points.mean(axis=0))
        s = predictor.score(feats).cpu().numpy()
        xyz.append(tile.points[core])
        sem.append(tile.semantic[core])
        score.append(s[core])
        seeds.append(
            np.full(
                int(core.sum()),
                data.dataset.tile_terrain_seed(data.tile_index[i]) if has_scene else -1,
            )
        )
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
    if not xyz:
        raise ValueError(
            f"no tile of {data.folder} has the {predictor.min_points} points the network needs "
            "(or any core point); collect with more runs or a denser LiDAR"
        )
    pred = CloudPrediction(
        np.concatenate(xyz),
        np.concatenate(sem),
        np.concatenate(score),
        np.concatenate(force),
        terrain_seed=np.concatenate(seeds).astype(np.int64),
    )
    if truth is not None:
        labels = np.zeros(len(pred.xyz), bool)
        for seed in np.unique(pred.terrain_seed).tolist():
            sel = pred.terrain_seed == seed
            labels[sel] = truth(int(seed), pred.xyz[sel], pred.semantic[sel])
        pred.truth = labels
    nll_a = np.concatenate(nll) if nll else np.zeros(0)
    result = EvalResult(
        method=predictor.method,
        vehicle=predictor.vehicle,
        **score_cloud(pred, threshold),
        reg_pairs=len(nll_a),
        reg_nll=float(nll_a.mean()) if len(nll_a) else float("nan"),
        reg_mae_rel=float(np.concatenate(err).mean()) if err else float("nan"),
        reg_coverage_1sigma=float(np.concatenate(cover).mean()) if cover else float("nan"),
        data=str(data.folder),
        threshold=threshold,
        scene=dataset_label(data.manifest),
        split=str(data.manifest.get("scene", {}).get("split") or ""),
        terrain_seeds=sorted(int(v) for v in np.unique(pred.terrain_seed)) if has_scene else [],
    )
    if has_scene and len(result.terrain_seeds) > 1:
        result.per_terrain = {
            str(seed): _terrain_figures(pred, pred.terrain_seed == seed, threshold)
            for seed in result.terrain_seeds
        }
    return result, pred


def score_cloud(pred: CloudPrediction, threshold: float = 0.5) -> dict[str, Any]:
    """The classification fields of :class:`EvalResult` for a whole cloud: ``auroc`` and
    :func:`classification_rates` on the semantic answer, ``class_shares``, and with
    ``pred.truth`` the :func:`truth_rates`.

    Raises:
        ValueError: no terrain or no obstacle point.
    """
    positive = np.isin(pred.semantic, [int(c) for c in POSITIVE_CLASSES])
    known = positive | np.isin(pred.semantic, [int(c) for c in NEGATIVE_CLASSES])
    out: dict[str, Any] = classification_rates(pred.score, pred.semantic, threshold)
    out["auroc"] = auroc(pred.score[known], positive[known])
    if pred.truth is not None:
        out.update(truth_rates(pred.score, pred.truth, pred.semantic, threshold))
    out["class_shares"] = class_shares(pred.score, pred.semantic, pred.truth, threshold)
    return out


def _terrain_figures(pred: CloudPrediction, sel: np.ndarray, threshold: float) -> dict[str, float]:
    """``points``, ``auroc``, ``mean_tpr`` (NaN without both classes) and, with a truth,
    ``auroc_gt`` and ``mean_tpr_gt`` of the points ``sel`` of the cloud."""
    score, sem = pred.score[sel], pred.semantic[sel]
    positive = np.isin(sem, [int(c) for c in POSITIVE_CLASSES])
    negative = np.isin(sem, [int(c) for c in NEGATIVE_CLASSES])
    known = positive | negative
    figures = {"points": int(sel.sum()), "auroc": _auroc_or_nan(score[known], positive[known])}
    if positive.any() and negative.any():
        figures["mean_tpr"] = classification_rates(score, sem, threshold)["mean_tpr"]
    else:
        figures["mean_tpr"] = float("nan")
    if pred.truth is not None:
        rates = truth_rates(score, pred.truth[sel], sem, threshold)
        figures.update(auroc_gt=rates["auroc_gt"], mean_tpr_gt=rates["mean_tpr_gt"])
    return figures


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
