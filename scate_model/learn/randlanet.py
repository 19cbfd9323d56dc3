"""RandLA-Net backbone (Hu et al., CVPR 2020) in pure PyTorch: ``x = f_theta(p)`` per point.

The network follows the official implementation: a per-point MLP, an encoder of dilated
residual blocks (two rounds of local spatial encoding + attentive pooling each) each followed by
random sub-sampling (max-pooled over the sampled point's neighbours), and a decoder that
upsamples by nearest neighbour and fuses the skip connection. All neighbour, sub-sampling and
upsampling indices come precomputed from the data pipeline (:mod:`scate_model.learn.neighbours`, a
scipy KD-tree), as the official code precomputes them; no compiled extension is needed.

Two deliberate changes. Normalisation is per point (LayerNorm, see :class:`SharedMLP`).
The local spatial encoding uses only *relative* geometry (the offset
``p_k - p_i`` and its length) and not the absolute coordinates ``p_i, p_k`` that the original
10-dim encoding concatenates. A model trained on small crops then applies unchanged to a cloud
of any extent and any position (the online cost map runs it on whole scans). The input feature
per point is its height above and relative to its neighbours (see
:func:`scate_model.learn.neighbours.input_features`), so the network is translation invariant and,
with the random rotation about z used in training, approximately invariant to yaw.

Shapes: ``B`` crops, ``N_l`` points at level ``l`` (``N_0 = N``), ``K`` neighbours, ``C``
channels. Features are kept as ``(B, N, C)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

__all__ = ["Levels", "RandLANet"]


@dataclass
class Levels:
    """Precomputed multi-level indices for a batch of clouds (all int64 tensors).

    Attributes:
        xyz: per level, (B, N_l, 3) coordinates [m] (any frame; only differences are used).
        neighbours: per level, (B, N_l, K) indices into level ``l`` of each point's K nearest
            neighbours (itself included).
        pool: per level ``l < L``, (B, N_{l+1}, K) indices into level ``l``: the neighbours of
            the points kept at level ``l + 1`` (their features are max-pooled).
        upsample: per level ``l < L``, (B, N_l) index into level ``l + 1`` of each level-``l``
            point's nearest kept point.
        features: (B, N_0, F) input features per point.
    """

    xyz: list[torch.Tensor]
    neighbours: list[torch.Tensor]
    pool: list[torch.Tensor]
    upsample: list[torch.Tensor]
    features: torch.Tensor

    def to(self, device: torch.device | str) -> Levels:
        return Levels(
            [t.to(device) for t in self.xyz],
            [t.to(device) for t in self.neighbours],
            [t.to(device) for t in self.pool],
            [t.to(device) for t in self.upsample],
            self.features.to(device),
        )


def gather(features: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Rows of ``features`` (B, N, C) at ``index`` (B, M, ...) -> (B, M, ..., C).

    One ``index_select`` over the batch flattened to (B * N, C) rows: on CPU about 2.5 times
    faster than ``torch.gather`` with an expanded index, the same values."""
    b, n, c = features.shape
    flat = index.reshape(b, -1)
    if b > 1:
        flat = flat + torch.arange(0, b * n, n, device=index.device).unsqueeze(1)
    out = features.reshape(b * n, c).index_select(0, flat.reshape(-1))
    return out.reshape(*index.shape, c)


def _max_pool(x: torch.Tensor) -> torch.Tensor:
    """(B, M, K, C) -> (B, M, C), the maximum over the K neighbours. Without autograd it is
    ``amax`` (no argmax kept: about 10 times faster on CPU, the same values); with autograd
    ``max``, whose gradient goes to one neighbour where ``amax`` would split it between ties,
    so that training is unchanged."""
    if torch.is_grad_enabled():
        return x.max(dim=2).values
    return x.amax(dim=2)


class SharedMLP(nn.Module):
    """Linear + LayerNorm + LeakyReLU(0.2) on the last dim of any (..., C) tensor.

    The official network uses BatchNorm. Here each point is normalised over its own channels
    instead, so there are no batch statistics: a training crop, a whole tile and a live scan get
    the same normalisation, and train and eval mode compute the same function.

    Without a bias (the default) the layer is blind to the scale of its input:
    ``LayerNorm(W (a x)) = LayerNorm(W x)`` for any ``a > 0`` (up to LayerNorm's epsilon), so a
    point's features keep their direction and lose their size. ``bias=True`` gives
    ``LayerNorm(W x + b)``, which does depend on the size; :class:`RandLANet` uses it, with
    ``geometry_bias``, on the two layers that read raw geometry in metres. (With BatchNorm,
    running statistics lagged behind the weights in short CPU trainings and the eval-mode
    output collapsed: measured on nnPU, trees scored 0.0 in train mode and 1.0 in eval mode.)
    """

    def __init__(self, c_in: int, c_out: int, activation: bool = True, bias: bool = False) -> None:
        super().__init__()
        self.linear = nn.Linear(c_in, c_out, bias=bias)
        self.norm = nn.LayerNorm(c_out)
        # in place: the LayerNorm output is not needed again (its backward reads its input);
        # one (B, N, K, C) allocation less (2-5 % of the eager forward in an A/B), same values
        self.activation = nn.LeakyReLU(0.2, inplace=True) if activation else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.activation(self.norm(self.linear(x)))


class AttentivePooling(nn.Module):
    """Softmax-weighted sum over the K neighbours, then a shared MLP: (B,N,K,C) -> (B,N,C')."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.score = nn.Linear(c_in, c_in, bias=False)
        self.mlp = SharedMLP(c_in, c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        weights = torch.softmax(self.score(x), dim=2)
        return self.mlp((weights * x).sum(dim=2))


CHUNK_ELEMENTS = 1 << 19
"""Inference works through the query points in chunks whose widest (chunk, K, C) neighbourhood
tensor holds about this many floats (2 MiB), so that the chain of memory-bound per-neighbour
ops runs in cache instead of streaming (N, K, C) tensors through memory. On two cores it halves
the forward pass of a 65k-point cloud (``benchmarks/perf/model.py --one-pass``; the figures are
in ``benchmarks/results/model/README.md``, Speed). The features are those of one pass: the
largest difference measured on a 65k-point cloud was 0.0, and the test allows float rounding."""


class LocalFeatureAggregation(nn.Module):
    """Two rounds of relative spatial encoding + attentive pooling (the paper's LFA block).

    Without autograd (inference) and outside ``torch.compile``, each round runs over chunks of
    the query points (:data:`CHUNK_ELEMENTS`); every point's output depends only on its own
    neighbourhood, so the result is the same as in one pass. With autograd, or under
    ``torch.compile`` (which fuses the chain itself), it is one pass.
    """

    def __init__(self, c_in: int, c_out: int, geometry_bias: bool = False) -> None:
        super().__init__()
        half = c_out // 2
        self.pos1 = SharedMLP(4, c_in, bias=geometry_bias)
        self.pool1 = AttentivePooling(2 * c_in, half)
        self.pos2 = SharedMLP(c_in, half)
        self.pool2 = AttentivePooling(2 * half, c_out)

    def _geometry(self, xyz: torch.Tensor, neighbours: torch.Tensor, start: int) -> torch.Tensor:
        """(B, M, K, 4) offsets to the neighbours and their length [m] of the M query points
        from ``start`` on (``neighbours`` is their (B, M, K) slice)."""
        centre = xyz[:, start : start + neighbours.shape[1]]
        rel = gather(xyz, neighbours) - centre.unsqueeze(2)  # (B, M, K, 3)
        return torch.cat([rel, rel.norm(dim=-1, keepdim=True)], dim=-1)

    def forward(self, xyz: torch.Tensor, neighbours: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        n, k = neighbours.shape[1], neighbours.shape[2]
        if torch.is_grad_enabled() or torch.compiler.is_compiling():
            step = n
        else:
            widest = max(self.pool1.score.in_features, self.pool2.score.in_features)
            step = max(1, CHUNK_ELEMENTS // (k * widest))
        if step >= n:  # one pass (training): the position encoding is kept for round two
            pos = self.pos1(self._geometry(xyz, neighbours, 0))
            y = self.pool1(torch.cat([gather(x, neighbours), pos], dim=-1))
            return self.pool2(torch.cat([gather(y, neighbours), self.pos2(pos)], dim=-1))
        ys = []
        for s in range(0, n, step):
            nbr = neighbours[:, s : s + step]
            pos = self.pos1(self._geometry(xyz, nbr, s))
            ys.append(self.pool1(torch.cat([gather(x, nbr), pos], dim=-1)))
        y = torch.cat(ys, dim=1)
        outs = []
        for s in range(0, n, step):
            nbr = neighbours[:, s : s + step]
            # round two recomputes the chunk's position encoding: cheaper than keeping it
            pos = self.pos2(self.pos1(self._geometry(xyz, nbr, s)))
            outs.append(self.pool2(torch.cat([gather(y, nbr), pos], dim=-1)))
        return torch.cat(outs, dim=1)


class DilatedResidualBlock(nn.Module):
    """``c_in`` -> ``2 * c_out`` channels: MLP, LFA, MLP, plus a shortcut MLP."""

    def __init__(self, c_in: int, c_out: int, geometry_bias: bool = False) -> None:
        super().__init__()
        self.mlp1 = SharedMLP(c_in, c_out // 2)
        self.lfa = LocalFeatureAggregation(c_out // 2, c_out, geometry_bias)
        self.mlp2 = SharedMLP(c_out, 2 * c_out, activation=False)
        self.shortcut = SharedMLP(c_in, 2 * c_out, activation=False)
        self.activation = nn.LeakyReLU(0.2, inplace=True)

    def forward(self, xyz: torch.Tensor, neighbours: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        y = self.mlp2(self.lfa(xyz, neighbours, self.mlp1(x)))
        return self.activation(y + self.shortcut(x))


class RandLANet(nn.Module):
    """Per-point features ``(B, N, feature_dim)`` from :class:`Levels`.

    Args:
        in_features: F, input features per point.
        widths: encoder widths ``d_out`` per level (block outputs have ``2 * d_out`` channels).
        feature_dim: d, channels of the output point feature.
        geometry_bias: a bias in the input layer and in each block's first position encoding,
            the layers that read metres (input features, neighbour offsets and distances), so
            that they see the size of the geometry and not only its direction
            (:class:`SharedMLP`); False: no bias in those layers.
    """

    def __init__(
        self,
        in_features: int,
        widths: tuple[int, ...],
        feature_dim: int,
        geometry_bias: bool = False,
    ) -> None:
        super().__init__()
        self.fc0 = SharedMLP(in_features, 8, bias=geometry_bias)
        self.encoder = nn.ModuleList()
        c = 8
        skips = []
        for w in widths:
            self.encoder.append(DilatedResidualBlock(c, w, geometry_bias))
            skips.append(2 * w)
            c = 2 * w
        self.bottleneck = SharedMLP(c, c)
        self.decoder = nn.ModuleList()
        # decoder level l fuses the upsampled features with the encoder output at level l
        for skip in reversed(skips[:-1]):
            self.decoder.append(SharedMLP(c + skip, skip))
            c = skip
        self.decoder.append(SharedMLP(c + 8, max(feature_dim, 8)))
        self.head = SharedMLP(max(feature_dim, 8), feature_dim)
        self.num_levels = len(widths)

    def forward(self, levels: Levels) -> torch.Tensor:
        x = self.fc0(levels.features)
        skips = [x]
        for level, block in enumerate(self.encoder):
            x = block(levels.xyz[level], levels.neighbours[level], x)
            # random sub-sampling: max-pool each kept point's neighbourhood
            x = _max_pool(gather(x, levels.pool[level]))
            skips.append(x)
        x = self.bottleneck(x)
        # skips[l] lives at level l; skips[-1] (== x before the bottleneck) at level L
        for i, mlp in enumerate(self.decoder):
            level = self.num_levels - 1 - i
            up = gather(x, levels.upsample[level].unsqueeze(-1)).squeeze(2)
            x = mlp(torch.cat([up, skips[level]], dim=-1))
        return self.head(x)
