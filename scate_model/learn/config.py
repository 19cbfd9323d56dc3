"""Model and training configuration: frozen dataclasses with a strict TOML loader.

A training config file is a TOML table of :class:`TrainConfig` fields with a ``[model]``
sub-table of :class:`ModelConfig` fields; unknown keys are rejected with a message naming them
(``scate_gym.config.from_dict``). The shipped recipes, one per method, travel in the package
(``scate_model/learn/configs/<method>.toml``, :data:`CONFIG_DIR`) and load by name:
``load_train_config("nnpu")``. The defaults of :class:`TrainConfig` and :class:`ModelConfig`
are the shipped ScaTE recipe, ``TrainConfig() == load_train_config("scate")``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from scate_gym.config import from_dict, load_toml

__all__ = [
    "CONFIG_DIR",
    "METHODS",
    "NUM_INPUT_FEATURES",
    "ModelConfig",
    "TrainConfig",
    "load_train_config",
    "shipped_config_names",
    "shipped_config_path",
    "train_config_from_dict",
]

METHODS = ("scate", "svdd", "soft_svdd", "nnpu")
"""Classification methods: ScaTE (SVDD on positives + Sinkhorn clustering of unlabeled),
Deep SVDD (one-class, positives only), soft-boundary Deep SVDD (radius R, nu) and nnPU
(non-negative PU risk, sigmoid loss). All share the backbone and the regression heads."""

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
"""The shipped training recipes, ``<method>.toml`` (package data: the same in a source checkout
and in an installed wheel)."""

NUM_INPUT_FEATURES = 3
"""Input features per point (:func:`scate_model.learn.neighbours.input_features`): height above
the lowest of its K neighbours, height relative to their mean, and their height spread (std)
[m]; a fourth, the height above the local ground
(:func:`scate_model.learn.neighbours.ground_height`), when ``ModelConfig.ground_cell_m > 0``."""


def shipped_config_names(folder: str | Path = CONFIG_DIR) -> tuple[str, ...]:
    """Names (file stems, sorted) of the ``*.toml`` configs in ``folder``."""
    return tuple(sorted(p.stem for p in Path(folder).glob("*.toml")))


def shipped_config_path(
    name_or_path: str | Path, folder: str | Path = CONFIG_DIR, what: str = "training"
) -> Path:
    """The TOML file that ``name_or_path`` names: an existing file, or the stem of a shipped
    config in ``folder`` (``"scate"`` -> ``folder/scate.toml``).

    Raises:
        FileNotFoundError: neither an existing file nor a shipped name; the message lists the
            shipped names (``what`` says which kind of config, for the message).
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    text = str(name_or_path)
    if path.suffix != ".toml" and "/" not in text and "\\" not in text:
        shipped = Path(folder) / f"{text}.toml"
        if shipped.is_file():
            return shipped
    raise FileNotFoundError(
        f"no {what} config {text!r}: give a TOML file or one of the shipped names "
        f"{list(shipped_config_names(folder))}"
    )


@functools.cache
def _literal_fields(cls: type) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    """``(name, allowed values)`` of every ``Literal`` field of dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    return tuple(
        (f.name, typing.get_args(hints[f.name]))
        for f in dataclasses.fields(cls)
        if typing.get_origin(hints[f.name]) is Literal
    )


def _check_literals(obj: Any) -> None:
    """Raise ValueError naming the first ``Literal`` field of ``obj`` outside its values (the
    TOML loader checks them too; this covers direct construction)."""
    for name, allowed in _literal_fields(type(obj)):
        value = getattr(obj, name)
        if value not in allowed:
            raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")


@dataclass(frozen=True)
class ModelConfig:
    """Network shape and classification recipe; the defaults are the shipped ScaTE recipe
    (``scate_model/learn/configs/scate.toml``). The other methods' shipped recipes switch the
    ScaTE-only options off (``load_train_config("svdd")`` etc.).

    ``widths`` are RandLA-Net's encoder ``d_out`` per level; each level sub-samples by
    ``sub_ratio``, so a cloud needs at least ``k_neighbours * sub_ratio ** len(widths)`` points.
    """

    widths: tuple[int, ...] = (16, 32, 64, 128)
    sub_ratio: int = 4
    k_neighbours: int = 16
    feature_dim: int = 32
    """d, the per-point feature the heads read."""
    ground_cell_m: float = 1.0
    """> 0 adds a fourth input feature per point: its height above the lowest point of the
    3 x 3 block of ``ground_cell_m`` grid cells (in x, y) around its own cell, i.e. above the
    local ground within at least one cell on every side
    (:func:`scate_model.learn.neighbours.ground_height`). The three other features only see the
    K nearest neighbours, so the underside of a tree crown 4 m up looks locally like terrain;
    this one does not. 0: the three features only."""
    geometry_bias: bool = True
    """A bias in the backbone's layers that read metres (the input features and the neighbour
    offsets). Without it, Linear + per-point LayerNorm is blind to the size of its input
    (``LayerNorm(W a x) = LayerNorm(W x)`` for ``a > 0``,
    :class:`scate_model.learn.randlanet.SharedMLP`): inputs that differ by a factor look alike
    (a 0.1 m and a 1 m step of the same shape), and a fourth input much larger than the other
    three (``ground_cell_m``) gives nearly every point the same input direction; ScaTE runs with
    ``ground_cell_m`` but without this bias collapsed (the CE at the entropy of the Sinkhorn
    marginals)."""
    ground_squash_m: float = 1.0
    """With ``ground_cell_m``: > 0 feeds ``tanh(h / ground_squash_m)`` instead of the height
    ``h`` itself: bounded, about linear below this height, so a 7 m tree top is not 200 times
    a 3 cm ground ripple. With ``geometry_bias`` only the squashed form is trained."""
    state_dim: int = 3
    """Vehicle state concatenated to the point feature for regression: speed / top speed,
    cos and sin of the heading in the cloud's frame."""
    head_hidden: int = 32
    dropout: float = 0.3
    """Dropout between the two layers of each regression head (the paper's heads)."""
    classifier_dropout: float = 0.0
    """Dropout in the classification head. The paper puts dropout in every head, but on the unit
    sphere its noise dominates the SVDD distance (the positives' mean d^2 reached 0.4 with
    dropout on and the eval-mode embedding collapsed), so the default is none."""
    embed_dim: int = 16
    """d_C, the classification embedding (unit-normalised)."""
    num_prototypes: int = 8
    """K, learnable prototypes the unlabeled embeddings are clustered onto (ScaTE)."""
    temperature: float = 0.1
    """tau of the posterior softmax, and of the Sinkhorn-Knopp exponent unless
    ``code_temperature`` is set (the paper: 0.05 for both)."""
    sinkhorn_iters: int = 100
    """Upper bound on Sinkhorn-Knopp iterations; it stops early once the prototype marginals
    are within 0.1 % of n_u / K."""
    code_temperature: float = 0.05
    """Temperature of the Sinkhorn codes when different from ``temperature`` (0: the same).
    Sharper codes than posteriors, as SwAV (0.05 against 0.1)."""
    cluster_features: Literal["embedding", "backbone"] = "embedding"
    """What ScaTE clusters. The paper's eq. (5) writes the backbone feature x_j, but the SVDD
    term acts on the embedding g(x); clustering the same embedding (default) is what keeps it
    from collapsing. ``"backbone"`` clusters the normalised backbone feature instead, with
    prototypes of size ``feature_dim``."""
    assignment: Literal["soft", "hard", "sampled"] = "soft"
    """Sinkhorn codes used as CE targets: soft (the Sinkhorn rows themselves), one-hot argmax
    (``"hard"``, the paper's A in {0, 1}) or one-hot drawn from the rows (``"sampled"``). Soft
    codes at the posterior's own temperature give no CE gradient wherever the posterior is
    already balanced, collapse included (A = Q there); the shipped recipe pairs them with the
    sharper ``code_temperature`` and two ``views``."""
    centre_prototype: bool = True
    """ScaTE: the positive centre C_p is also one of the K prototypes the unlabeled points are
    clustered onto (with the share ``centre_share``; the other K - 1 are learned). False (the
    paper's layout): K free prototypes, C_p only in the SVDD term. With a single view the
    obstacles can fill C_p's share; the shipped recipe pairs it with ``views = 2``. Runs that
    collapse are detected from the objective by ``scate-train --restarts``."""
    views: int = 2
    """ScaTE: 2 clusters two augmentations of each crop (another rotation, scale and random
    sub-sampling of the same points) and takes the CE targets of one view from the Sinkhorn
    codes of the other (SwAV's swapped prediction); 1 as the paper."""
    relabel_every: int = 0
    """ScaTE self-labelling as in SeLa (the paper's clustering reference), an option: a new
    label is drawn from the point's Sinkhorn row the first time it is seen and kept for this
    many steps, and the CE targets are the stored labels; 0 (default) takes the codes from the
    batch itself. With stored labels the initial, nearly identical embeddings get random labels
    the network cannot fit, CE stays at the entropy of the shares and the embedding collapses
    onto C_p."""
    freeze_prototypes: bool = False
    """ScaTE, an option: the K (or K - 1) free prototypes stay at their random initial unit
    vectors instead of being learned. Learned prototypes can gather so that one point of the
    sphere has the posterior of the Sinkhorn marginals (the CE settles at the entropy of the
    marginals, every embedding on that point: the collapse); fixed random prototypes in
    ``embed_dim`` dimensions are nearly orthogonal to C_p, so with ``centre_prototype`` the
    positives, held at C_p by the SVDD term, cannot share the unlabeled points' posterior. It
    prevents the collapse but the embedding then separates the classes little. Off by
    default."""
    prototype_freeze_steps: int = 0
    """ScaTE, an option: the learned prototypes get no update for this many first steps (SwAV
    freezes its prototypes during the first epoch), so that the embedding spreads against the
    random ones before they can gather; 0 (default): learned from step 0."""
    centre_share: float = 0.5
    """With ``centre_prototype``: the share of the unlabeled points Sinkhorn assigns to C_p
    (the other K - 1 prototypes split the rest equally). Plain equipartition (1 / K) would push
    most of the unlabeled terrain, which looks like the positives, away from C_p; 0.5 is the
    class prior the paper gives nnPU, i.e. the same assumption on how much of the unlabeled data
    is like the positives."""
    radius_quantile: float = 0.95
    """scate and svdd: after training, R^2 is set to this quantile of the training positives'
    d^2 (the sphere that holds that fraction of the vehicle's own contacts), so that 0.5 sits
    where the positives end; 0 keeps R^2 = 2 (the hemisphere around C_p). soft_svdd uses its
    own learned R either way."""
    svdd_embedding: Literal["unit", "euclidean"] = "unit"
    """svdd and soft_svdd: the classification embedding. ``"unit"`` is ScaTE's head, two linear
    layers with biases and a unit-normalised output. That head admits Deep SVDD's trivial
    solution (Ruff et al. 2018, Prop. 2): a bias, or a rank-one last layer, which the
    normalisation makes exact, maps every point onto one spot near C_p. ``"euclidean"`` (the
    shipped SVDD recipes) is Ruff et al.'s network: both head layers without a bias, no
    normalisation, C_p the mean embedding of the first batch's positives with components
    below 0.1 in size pushed out to +-0.1. It does not rule the collapse out: the backbone's
    LayerNorm can still feed the head a constant."""
    score_midpoint: Literal["positives", "otsu"] = "otsu"
    """scate and svdd with ``score = "radius"``: where the score is 0.5 (the traversable
    threshold). ``"positives"``: the sphere holding ``radius_quantile`` of the training
    positives' embeddings. ``"otsu"``: after that, R^2 is rescaled so that 0.5 falls at Otsu's
    threshold of the scores of *every* point of whole training tiles, the unlabeled ones
    included (:func:`scate_model.learn.calibrate.otsu_radius2`): the split that best separates
    the vehicle's own training cloud into two groups of scores. A monotone change of the
    score: the ranking, hence AUROC, is the same. ``scate-diag thresholds`` compares it with
    other label-free rules on a labelled dataset."""
    score: Literal["radius", "cosine", "posterior"] = "radius"
    """Normal score from the squared distance d2 of the unit embedding to the centre:
    ``"radius"`` is 2 ** (-d2 / R2), 0.5 on the sphere of radius R (R2 from
    ``radius_quantile``, or 2, for scate and svdd; the learned R for soft_svdd); ``"cosine"`` is
    (1 + cos) / 2 = 1 - d2 / 4; ``"posterior"`` (scate only) is the softmax posterior of C_p
    among C_p and the prototypes (it ranks worse than the distance). nnPU's score is its
    sigmoid output whatever this says."""

    def __post_init__(self) -> None:
        if not self.widths or any(w < 2 or w % 2 for w in self.widths):
            raise ValueError(f"widths must be even integers >= 2, got {self.widths}")
        for name in ("sub_ratio", "k_neighbours", "feature_dim", "embed_dim", "head_hidden"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.num_prototypes < 2:
            raise ValueError(f"num_prototypes must be >= 2, got {self.num_prototypes}")
        for name in ("dropout", "classifier_dropout"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)}")
        if self.views not in (1, 2):
            raise ValueError(f"views must be 1 or 2, got {self.views}")
        if self.prototype_freeze_steps < 0:
            raise ValueError(
                f"prototype_freeze_steps must be >= 0, got {self.prototype_freeze_steps}"
            )
        if not 0 < self.centre_share < 1:
            raise ValueError(f"centre_share must be in (0, 1), got {self.centre_share}")
        if not 0 <= self.radius_quantile < 1:
            raise ValueError(f"radius_quantile must be in [0, 1), got {self.radius_quantile}")
        _check_literals(self)
        if self.score_midpoint == "otsu" and self.score != "radius":
            raise ValueError(
                f"score_midpoint 'otsu' rescales R^2, so it needs score = 'radius', got "
                f"{self.score!r}"
            )
        if self.temperature <= 0:
            raise ValueError(f"temperature must be > 0, got {self.temperature}")
        if not (self.ground_cell_m >= 0 and math.isfinite(self.ground_cell_m)):
            raise ValueError(f"ground_cell_m must be >= 0 [m], got {self.ground_cell_m}")

    @property
    def num_input_features(self) -> int:
        """F, input features per point (:func:`scate_model.learn.neighbours.input_features`)."""
        return NUM_INPUT_FEATURES + (1 if self.ground_cell_m > 0 else 0)

    @property
    def min_points(self) -> int:
        """Fewest points a cloud may have."""
        return self.k_neighbours * self.sub_ratio ** len(self.widths)


@dataclass(frozen=True)
class TrainConfig:
    """One training run. Lengths in points, steps in optimiser steps. The defaults are the
    shipped ScaTE recipe (``load_train_config("scate")``)."""

    method: Literal["scate", "svdd", "soft_svdd", "nnpu"] = "scate"
    steps: int = 500
    batch_size: int = 4
    crop_points: int = 4096
    """Points per crop: the nearest ``crop_points`` to a centre drawn on the driven path."""
    centre_jitter_m: float = 6.0
    """Crop centres lie uniformly within this radius of a wheel-contact sample, so that crops
    hold the obstacles beside the path as well as the path (a crop of 4096 points at 0.1 m
    voxels spans about 7 m)."""
    lr: float = 0.01
    lr_decay: float = 0.95
    """Multiplicative learning-rate decay every 50 steps."""
    weight_decay: float = 0.0
    rotate: bool = True
    """Random rotation about z per crop (points and heading)."""
    scale_range: tuple[float, float] = (0.9, 1.1)
    """Random isotropic scaling per crop."""
    regression_target: Literal["force_peak_n", "force_mean_n"] = "force_peak_n"
    """Wheel label regressed, divided by the static wheel load."""
    regression_weight: float = 1.0
    nu: float = 0.1
    """soft_svdd: fraction of positives allowed outside the sphere."""
    radius_warmup_steps: int = 100
    """soft_svdd: R is fixed at the (1 - nu) quantile after these steps, then every 50."""
    svdd_warmup_steps: int = 0
    """scate and svdd: the SVDD term is off for this many steps and C_p is fixed only after them,
    at the normalised mean embedding of that step's positives (Ruff et al. 2018 fix the centre
    after pre-training, not at initialisation). 0 (default): C_p from the first batch and SVDD
    from step 0. With the two-view ScaTE recipe the clustering can collapse during the
    warm-up, without any SVDD term (the CE at log K)."""
    class_prior: float = 0.5
    """nnpu: pi, the class prior of positives among unlabeled points (paper: 0.5)."""
    nnpu_beta: float = 0.0
    nnpu_gamma: float = 1.0
    checkpoint_every: int = 50
    seed: int = 0
    ema_decay: float = 0.0
    """Exponential moving average of the weights (Polyak averaging), updated after every
    step with this decay; the checkpoint holds the average. 0 (default): the last weights.
    Clustering objectives can drift from step to step; the average smooths that drift."""
    model: ModelConfig = field(default_factory=ModelConfig)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method {self.method!r} is not one of {list(METHODS)}")
        _check_literals(self)
        for name in ("steps", "batch_size", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.crop_points < self.model.min_points:
            raise ValueError(
                f"crop_points={self.crop_points} is below the {self.model.min_points} points "
                "this network needs (k_neighbours * sub_ratio ** levels)"
            )
        if not 0 < self.nu <= 1:
            raise ValueError(f"nu must be in (0, 1], got {self.nu}")
        if self.model.score_midpoint == "otsu" and self.method not in ("scate", "svdd"):
            raise ValueError(
                f"score_midpoint 'otsu' is for scate and svdd, not {self.method!r} (soft_svdd "
                "learns its radius, nnpu's 0.5 is its own); ModelConfig's defaults are the "
                f"ScaTE recipe: load_train_config({self.method!r}) gives the shipped "
                f"{self.method} recipe, or set score_midpoint = 'positives'"
            )
        if not 0 < self.class_prior < 1:
            raise ValueError(f"class_prior must be in (0, 1), got {self.class_prior}")
        if not 0 <= self.svdd_warmup_steps < self.steps:
            raise ValueError(
                f"svdd_warmup_steps must be in [0, steps={self.steps}), got "
                f"{self.svdd_warmup_steps}"
            )
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        lo, hi = self.scale_range
        if not 0 < lo <= hi:
            raise ValueError(f"scale_range must be 0 < low <= high, got {self.scale_range}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)


def train_config_from_dict(data: dict[str, Any], where: str = "TrainConfig") -> TrainConfig:
    """Strictly build a :class:`TrainConfig` (nested ``model`` table included)."""
    return from_dict(TrainConfig, data, where=where)


def load_train_config(name_or_path: str | Path, **overrides: Any) -> TrainConfig:
    """Read a training config: a shipped recipe by name (``"scate"``, ``"svdd"``,
    ``"soft_svdd"``, ``"nnpu"``: :func:`shipped_config_names`) or a TOML file;
    ``overrides`` that are not None (e.g. ``method="svdd"``) win over the file.

    Raises:
        FileNotFoundError: neither a file nor a shipped name (the message lists the names).
        ValueError: an unknown key or a bad value (the message names it).
    """
    path = shipped_config_path(name_or_path)
    data = load_toml(path)
    data.update({k: v for k, v in overrides.items() if v is not None})
    return train_config_from_dict(data, where=str(path))
