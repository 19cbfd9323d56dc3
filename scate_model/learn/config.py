"""Model and training configuration: frozen dataclasses with a strict TOML loader.

A training config file is a TOML table of :class:`TrainConfig` fields with a ``[model]``
sub-table of :class:`ModelConfig` fields; unknown keys are rejected with a message naming them
(``scate_gym.config.from_dict``). The committed configs live in ``benchmarks/configs/model/``.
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
from scate_model.learn.neighbours import NUM_INPUT_FEATURES

__all__ = ["METHODS", "ModelConfig", "TrainConfig", "load_train_config"]

METHODS = ("scate", "svdd", "soft_svdd", "nnpu")
"""Classification methods: ScaTE (SVDD on positives + Sinkhorn clustering of unlabeled),
Deep SVDD (one-class, positives only), soft-boundary Deep SVDD (radius R, nu) and nnPU
(non-negative PU risk, sigmoid loss). All share the backbone and the regression heads."""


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
    """Network shape.

    ``widths`` are RandLA-Net's encoder ``d_out`` per level; each level sub-samples by
    ``sub_ratio``, so a cloud needs at least ``k_neighbours * sub_ratio ** len(widths)`` points.
    """

    widths: tuple[int, ...] = (16, 32, 64, 128)
    sub_ratio: int = 4
    k_neighbours: int = 16
    feature_dim: int = 32
    """d, the per-point feature the heads read."""
    ground_cell_m: float = 0.0
    """> 0 adds a fourth input feature per point: its height above the lowest point of the
    3 x 3 block of ``ground_cell_m`` grid cells (in x, y) around its own cell, i.e. above the
    local ground within at least one cell on every side
    (:func:`scate_model.learn.neighbours.ground_height`). The three default features only see the
    K nearest neighbours, so the underside of a tree crown 4 m up looks locally like terrain;
    this one does not. 0 (default, and every checkpoint before session 9): the three features
    only."""
    geometry_bias: bool = False
    """A bias in the backbone's layers that read metres (the input features and the neighbour
    offsets). Without it, Linear + per-point LayerNorm is blind to the size of its input
    (``LayerNorm(W a x) = LayerNorm(W x)`` for ``a > 0``, :class:`scate_model.learn.randlanet.SharedMLP`):
    inputs that differ by a factor look alike (a 0.1 m and a 1 m step of the same shape), and a
    fourth input much larger than the other three (``ground_cell_m``) gives nearly every point
    the same input direction. Measured on the compact car (500 steps, the shipped ScaTE config
    otherwise, AUROC on the ``val`` scene):

    - ``ground_cell_m = 1`` without this bias: collapsed on seeds 0 and 1 (the CE at the
      entropy of the Sinkhorn marginals from step 100 on), with the raw height and with
      ``ground_squash_m = 1``; the suv's seed 0 too (stopped at 150 steps);
    - this bias alone, three features: collapsed on seed 1 (the one seed tried);
    - both (the shipped configs since session 9): 0.993 / 0.997 (seeds 0 / 1), against 0.963 /
      0.969 for the three-feature network of session 8.

    False: every checkpoint before session 9."""
    ground_squash_m: float = 0.0
    """With ``ground_cell_m``: > 0 feeds ``tanh(h / ground_squash_m)`` instead of the height
    ``h`` itself: bounded, about linear below this height, so a 7 m tree top is not 200 times
    a 3 cm ground ripple (the shipped configs: 1 m). With ``geometry_bias`` only the squashed
    form was trained."""
    state_dim: int = 3
    """Vehicle state concatenated to the point feature for regression: speed / top speed,
    cos and sin of the heading in the cloud's frame."""
    head_hidden: int = 32
    dropout: float = 0.3
    """Dropout between the two layers of each regression head (the paper's heads)."""
    classifier_dropout: float = 0.0
    """Dropout in the classification head. The paper puts dropout in every head, but on the unit
    sphere its noise dominated the SVDD distance (measured: the positives' mean d^2 was 0.4
    with dropout on and the eval-mode embedding collapsed), so the default is none."""
    embed_dim: int = 16
    """d_C, the classification embedding (unit-normalised)."""
    num_prototypes: int = 8
    """K, learnable prototypes the unlabeled embeddings are clustered onto (ScaTE)."""
    temperature: float = 0.05
    """tau of the posterior softmax and of the Sinkhorn-Knopp exponent (paper: 0.05)."""
    sinkhorn_iters: int = 100
    """Upper bound on Sinkhorn-Knopp iterations; it stops early once the prototype marginals
    are within 0.1 % of n_u / K."""
    code_temperature: float = 0.0
    """Temperature of the Sinkhorn codes when different from ``temperature`` (0: the same).
    SwAV uses sharper codes (0.05) than posteriors (0.1)."""
    cluster_features: Literal["embedding", "backbone"] = "embedding"
    """What ScaTE clusters. The paper's eq. (5) writes the backbone feature x_j, but the SVDD
    term acts on the embedding g(x); clustering the same embedding (default) is what keeps it
    from collapsing. ``"backbone"`` clusters the normalised backbone feature instead, with
    prototypes of size ``feature_dim``."""
    assignment: Literal["soft", "hard", "sampled"] = "hard"
    """Sinkhorn codes used as CE targets: one-hot argmax (the paper's A in {0, 1}) or soft.
    With soft codes at the posterior's own temperature the CE gradient vanishes wherever the
    posterior is already balanced, collapse included (A = Q there); measured on the suv's train
    data, CE rose to log K and every point scored the same. One-hot codes keep a sharpening
    gradient."""
    centre_prototype: bool = False
    """ScaTE, an option: the positive centre C_p is also one of the K prototypes the unlabeled
    points are clustered onto (with the share ``centre_share``; the other K - 1 are learned).
    Default (the paper): K free prototypes, C_p only in the SVDD term. Measured on the suv
    (train data, eval scene), one view: AUROC 0.89 after 250 steps but 0.19 after 600, the
    obstacles filling C_p's share. With ``views = 2`` and soft codes (the shipped
    ``benchmarks/configs/model/scate.toml``, 250 steps) the runs that do not collapse reach
    0.958-0.984 on all three vehicles; half the seeds collapse, which ``scate-train
    --restarts`` detects from the objective. Off by default (the paper's layout)."""
    views: int = 1
    """ScaTE, an option: 2 clusters two augmentations of each crop (another rotation, scale and
    random sub-sampling of the same points) and takes the CE targets of one view from the
    Sinkhorn codes of the other (SwAV's swapped prediction); 1 (default) as the paper. The
    shipped ScaTE config uses 2, with ``centre_prototype``."""
    relabel_every: int = 0
    """ScaTE self-labelling as in SeLa (the paper's clustering reference), an option: a new
    label is drawn from the point's Sinkhorn row the first time it is seen and kept for this
    many steps, and the CE targets are the stored labels; 0 (default) takes the codes from the
    batch itself. Measured on the suv's train data (250 steps): with stored labels the initial,
    nearly identical embeddings got random labels the network could not fit, CE stayed at the
    entropy of the shares and the embedding collapsed onto C_p; the default did not collapse."""
    freeze_prototypes: bool = False
    """ScaTE, an option: the K (or K - 1) free prototypes stay at their random initial unit
    vectors instead of being learned. Learned prototypes can gather so that one point of the
    sphere has the posterior of the Sinkhorn marginals (measured: the CE settles at the
    entropy of the marginals, every embedding on that point, the collapse); fixed random
    prototypes in ``embed_dim`` dimensions are nearly orthogonal to C_p, so with
    ``centre_prototype`` the positives, held at C_p by the SVDD term, cannot share the
    unlabeled points' posterior and the network has to tell them apart. Measured with the
    shipped config + this option (seed 0): no collapse (CE about 1.0), but the embedding
    separates little: AUROC 0.789 / 0.829 / 0.460 (compact car / suv / 6x6). Off by default."""
    prototype_freeze_steps: int = 0
    """ScaTE, an option: the learned prototypes get no update for this many first steps (SwAV
    freezes its prototypes during the first epoch), so that the embedding spreads against the
    random ones before they can gather; 0 (default): learned from step 0. Trained once (suv,
    seed 0, 100 steps frozen: final objective 1.147, below a collapse's 1.666), not evaluated."""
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
    """svdd and soft_svdd: the classification embedding. ``"unit"`` (every checkpoint before
    session 12) is ScaTE's head, two linear layers with biases and a unit-normalised output.
    That head admits Deep SVDD's trivial solution (Ruff et al. 2018, Prop. 2): a bias, or a
    rank-one last layer, which the normalisation makes exact, maps every point onto one spot
    near C_p. Measured on the session-11 suv soft_svdd checkpoint (eval scene): the 5th-95th
    percentiles of every class's d^2 from C_p within 3.5e-4 - 3.8e-4, AUROC 0.115.
    ``"euclidean"`` is Ruff et al.'s network: both head layers without a bias, no
    normalisation, C_p the mean embedding of the first batch's positives with components
    below 0.1 in size pushed out to +-0.1. It does not stop the collapse everywhere (session
    12, Table I): the backbone's LayerNorm still feeds the head a constant, and two of the six
    retrained SVDD runs rank the obstacles above the terrain."""
    score_midpoint: Literal["positives", "otsu"] = "positives"
    """scate and svdd with ``score = "radius"``: where the score is 0.5 (the traversable
    threshold). ``"positives"`` (every checkpoint before session 12): the sphere holding
    ``radius_quantile`` of the training positives' embeddings. ``"otsu"``: after that, R^2 is
    rescaled so that 0.5 falls at Otsu's threshold of the scores of *every* point of whole
    training tiles, the unlabeled ones included (:func:`scate_model.learn.calibrate.otsu_radius2`):
    the split that best separates the vehicle's own training cloud into two groups of scores.
    A monotone change of the score: the ranking, hence AUROC, is the same. Chosen on the val
    scene among seven label-free rules (session 12, on the session-11 ScaTE checkpoints;
    ``benchmarks/diag_midpoint_rules.py``): mean TPR 0.890 / 0.929 / 0.934 (compact car /
    suv / 6x6) against 0.887 / 0.928 / 0.912 with ``"positives"``."""
    score: Literal["radius", "cosine", "posterior"] = "radius"
    """Normal score from the squared distance d2 of the unit embedding to the centre:
    ``"radius"`` is 2 ** (-d2 / R2), 0.5 on the sphere of radius R (R2 from
    ``radius_quantile``, or 2, for scate and svdd; the learned R for soft_svdd); ``"cosine"`` is
    (1 + cos) / 2 = 1 - d2 / 4; ``"posterior"`` (scate only) is the softmax posterior of C_p
    among C_p and the prototypes (measured on the suv's 600-step model: AUROC 0.08, worse than
    the distance). nnPU's score is its sigmoid output whatever this says."""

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
    """One training run. Lengths in points, steps in optimiser steps."""

    method: Literal["scate", "svdd", "soft_svdd", "nnpu"] = "scate"
    steps: int = 800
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
    from step 0. Measured with the two-view config (``scate_2v.toml`` + 100 warm-up steps, seed
    0): the clustering collapses without any SVDD term too (compact car: CE within 0.006 of
    log K from step 50 on), and the eval AUROCs were 0.249
    (compact car) and 0.549 (6x6), against 0.428 and 0.477 without the warm-up: no help."""
    class_prior: float = 0.5
    """nnpu: pi, the class prior of positives among unlabeled points (paper: 0.5)."""
    nnpu_beta: float = 0.0
    nnpu_gamma: float = 1.0
    checkpoint_every: int = 50
    seed: int = 0
    ema_decay: float = 0.0
    """Exponential moving average of the weights (Polyak averaging), updated after every
    step with this decay; the checkpoint holds the average. 0 (default): the last weights.
    Clustering objectives drift from step to step (measured: the two-view ScaTE went from
    AUROC 0.98 to 0.47 between steps 250 and 300), and the average smooths that drift."""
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
                "learns its radius, nnpu's 0.5 is its own)"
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


def load_train_config(path: str | Path, **overrides: Any) -> TrainConfig:
    """Read a TOML training config; ``overrides`` (e.g. ``method="svdd"``) win over the file."""
    data = load_toml(Path(path))
    data.update({k: v for k, v in overrides.items() if v is not None})
    return train_config_from_dict(data, where=str(path))
