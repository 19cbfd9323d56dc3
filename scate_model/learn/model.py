"""The ScaTE network: RandLA-Net backbone, per-wheel regression heads, classification head.

``x = f_theta(p)`` (B, N, d); ``(mu, sigma) = h_psi^w(x, s)`` per wheel ``w`` with the vehicle
state ``s`` concatenated *after* the backbone, so that a controller can evaluate the cheap head
for many sampled states over cached features; ``Y = g_phi(x)``: a unit embedding (scate, svdd,
soft_svdd), a bias-free unnormalised one (svdd, soft_svdd with ``svdd_embedding =
"euclidean"``) or a logit (nnpu). Each head is two linear layers with dropout in between.

Dropout draws from an explicit ``torch.Generator`` (:class:`GeneratorDropout`), so training is
reproducible without touching torch's global RNG.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from scate_model.learn.config import ModelConfig
from scate_model.learn.randlanet import Levels, RandLANet

__all__ = ["GeneratorDropout", "ScaTENet"]


class GeneratorDropout(nn.Module):
    """Inverted dropout whose mask comes from ``self.generator`` (set by the trainer)."""

    def __init__(self, p: float) -> None:
        super().__init__()
        self.p = p
        self.generator: torch.Generator | None = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0:
            return x
        keep = torch.rand(x.shape, generator=self.generator, device=x.device) >= self.p
        return x * keep / (1.0 - self.p)


def _head(c_in: int, hidden: int, c_out: int, dropout: float, bias: bool = True) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(c_in, hidden, bias=bias),
        nn.ReLU(),
        GeneratorDropout(dropout),
        nn.Linear(hidden, c_out, bias=bias),
    )


def _mean_std(out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A regression head's raw output (..., 2) -> mean and std (...,) (softplus + 1e-3; the
    column made contiguous first, softplus on a strided view is about 10x slower on CPU)."""
    return out[..., 0], F.softplus(out[..., 1].contiguous()) + 1e-3


class ScaTENet(nn.Module):
    """Backbone + heads for ``num_wheels`` wheels and one classification ``method``.

    Buffers: ``centre`` (D,) the positive centre C_p (unit unless :attr:`euclidean`; fixed at
    the first batch, as Deep SVDD fixes it); ``radius2`` the squared radius R^2 of the normal
    sphere (2, the hemisphere, unless calibrated after training or learned by soft_svdd).
    Parameter ``prototypes`` (K, D): ScaTE's cluster centres.
    """

    def __init__(self, config: ModelConfig, num_wheels: int, method: str) -> None:
        super().__init__()
        self.config = config
        self.method = method
        self.num_wheels = num_wheels
        d = config.feature_dim
        self.backbone = RandLANet(config.num_input_features, config.widths, d, config.geometry_bias)
        self.regression = nn.ModuleList(
            _head(d + config.state_dim, config.head_hidden, 2, config.dropout)
            for _ in range(num_wheels)
        )
        out = 1 if method == "nnpu" else config.embed_dim
        self.classifier = _head(
            d, config.head_hidden, out, config.classifier_dropout, bias=not self.euclidean
        )
        if method == "scate":
            dim = config.embed_dim if config.cluster_features == "embedding" else d
            free = config.num_prototypes - (1 if self.uses_centre_prototype else 0)
            init = torch.randn(free, dim) / math.sqrt(dim)
            if config.freeze_prototypes:
                self.register_buffer("prototypes", init)  # same state_dict key, not learned
            else:
                self.prototypes = nn.Parameter(init)
        self.register_buffer("centre", torch.zeros(config.embed_dim))
        self.register_buffer("radius2", torch.tensor(2.0))
        self.register_buffer("centre_set", torch.tensor(False))

    @property
    def euclidean(self) -> bool:
        """Whether the embedding is Ruff et al.'s bias-free, unnormalised one
        (``svdd_embedding = "euclidean"``, svdd and soft_svdd only)."""
        return self.method in ("svdd", "soft_svdd") and self.config.svdd_embedding == "euclidean"

    @property
    def uses_centre_prototype(self) -> bool:
        c = self.config
        return self.method == "scate" and c.centre_prototype and c.cluster_features == "embedding"

    @property
    def prototypes_learned(self) -> bool:
        """Whether ``prototypes`` is a learned parameter (ScaTE without ``freeze_prototypes``)."""
        return isinstance(getattr(self, "prototypes", None), nn.Parameter)

    def cluster_prototypes(self) -> torch.Tensor:
        """(K, D) unit prototypes; row 0 is C_p when ``centre_prototype``."""
        free = F.normalize(self.prototypes, dim=1)
        if self.uses_centre_prototype:
            return torch.cat([self.centre.unsqueeze(0), free], dim=0)
        return free

    def set_generator(self, generator: torch.Generator | None) -> None:
        for m in self.modules():
            if isinstance(m, GeneratorDropout):
                m.generator = generator

    def features(self, levels: Levels) -> torch.Tensor:
        """(B, N, d) point features."""
        return self.backbone(levels)

    def embed(self, x: torch.Tensor) -> torch.Tensor:
        """Classification output for features (..., d): a (..., D) embedding, unit unless
        :attr:`euclidean`, or a (...,) logit (nnpu)."""
        y = self.classifier(x)
        if self.method == "nnpu":
            return y.squeeze(-1)
        if self.euclidean:
            return y
        return F.normalize(y, dim=-1)

    def score(self, x: torch.Tensor) -> torch.Tensor:
        """Normal score in [0, 1] for features (..., d); traversable at >= 0.5."""
        y = self.embed(x)
        if self.method == "nnpu":
            return torch.sigmoid(y)
        if self.config.score == "posterior" and self.method == "scate":
            # posterior of C_p among {C_p} and the prototypes (row 0 when centre_prototype)
            protos = self.cluster_prototypes()
            if not self.uses_centre_prototype:
                protos = torch.cat([self.centre.unsqueeze(0), protos], dim=0)
            return torch.softmax(y @ protos.T / self.config.temperature, dim=-1)[..., 0]
        d2 = ((y - self.centre) ** 2).sum(dim=-1)
        if self.config.score == "cosine":
            return (1.0 - d2 / 4.0).clamp(0.0, 1.0)
        return torch.exp2(-d2 / self.radius2.clamp_min(1e-6))

    def regress(
        self, x: torch.Tensor, state: torch.Tensor, wheel: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and std (...,) of wheel ``wheel``'s force / static load from features (..., d)
        and state (..., state_dim)."""
        out = self.regression[wheel](torch.cat([x, state], dim=-1))
        return _mean_std(out)

    def regress_cells(
        self, cell_x: torch.Tensor, rows: torch.Tensor, state: torch.Tensor, wheel: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``regress(cell_x[rows], state, wheel)`` for many rows over few distinct features.

        The head's first layer is linear in ``[x, s]``: ``W [x; s] + b = (W_x x + b) + W_s s``.
        The feature part is computed once per distinct feature (``cell_x (U, d)``, e.g. the
        map cells a controller's rollouts touch) and gathered for each row (``rows (M,)`` int64
        into ``cell_x``), so each of the ``M`` rows costs ``state_dim x hidden`` instead of
        ``(d + state_dim) x hidden``. Same values as :meth:`regress` up to float rounding;
        dropout is skipped, so only in eval mode.

        Raises:
            RuntimeError: in training mode.
        """
        if self.training:
            raise RuntimeError("regress_cells is for inference: call .eval() first")
        lin1, lin2 = self.regression[wheel][0], self.regression[wheel][3]
        d = cell_x.shape[-1]
        w1 = lin1.weight
        per_cell = torch.addmm(lin1.bias, cell_x, w1[:, :d].T)  # (U, hidden)
        h = per_cell.index_select(0, rows).addmm_(state, w1[:, d:].T).relu_()
        out = torch.addmm(lin2.bias, h, lin2.weight.T)
        return _mean_std(out)
