"""Losses of ScaTE and its baselines (paper eqs. 3-8; Ruff et al. 2018; Kiryo et al. 2017).

All functions are pure: tensors in, tensors out, no module state.
"""

from __future__ import annotations

import torch

__all__ = [
    "gaussian_nll",
    "nnpu_risk",
    "prototype_cross_entropy",
    "sinkhorn",
    "soft_svdd_loss",
    "squared_distance",
]


def gaussian_nll(
    mean: torch.Tensor, std: torch.Tensor, target: torch.Tensor, eps: float = 1e-6
) -> torch.Tensor:
    """Element-wise Gaussian negative log-likelihood without the constant (paper eq. 3).

    ``0.5 * (log var + (mean - target)^2 / var)`` with ``var = std^2`` clamped below at ``eps``:
    the same as ``torch.nn.GaussianNLLLoss(reduction="none", eps=eps)`` given the variance. The
    paper's eq. (3) writes sigma where the variance is meant.
    """
    var = (std * std).clamp_min(eps)
    return 0.5 * (torch.log(var) + (mean - target) ** 2 / var)


def squared_distance(z: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
    """(N,) squared Euclidean distance of embeddings (N, D) to ``centre`` (D,): Deep SVDD."""
    return ((z - centre) ** 2).sum(dim=-1)


def soft_svdd_loss(d2: torch.Tensor, radius2: torch.Tensor, nu: float) -> torch.Tensor:
    """Soft-boundary Deep SVDD objective: ``R^2 + mean(max(0, d^2 - R^2)) / nu`` (scalar)."""
    return radius2 + torch.relu(d2 - radius2).mean() / nu


@torch.no_grad()
def sinkhorn(
    scores: torch.Tensor,
    temperature: float,
    max_iters: int = 100,
    tol: float = 1e-3,
    marginals: torch.Tensor | None = None,
) -> torch.Tensor:
    """Equipartitioned soft assignment of ``n`` samples to ``K`` prototypes (paper eqs. 5-6).

    Sinkhorn-Knopp on ``exp(scores / temperature)``: alternately rescale the prototype sums to
    ``n * r_k`` (``r_k = 1 / K``: equipartition, unless ``marginals`` gives the shares) and the
    sample sums to 1, until the prototype sums are within ``tol`` (relative) of their targets or
    ``max_iters`` is reached. Computed in float64 in log space for stability.

    Args:
        scores: (n, K) similarities (unit embeddings times unit prototypes).
        marginals: optional (K,) shares of the prototypes, positive, summing to 1.

    Returns:
        (n, K) assignment A: each row sums to 1, column k to about ``n * r_k``.
    """
    n, k = scores.shape
    log_a = scores.double() / temperature
    log_a = log_a - log_a.max()
    if marginals is None:
        share = torch.full((k,), 1.0 / k, dtype=torch.float64, device=scores.device)
    else:
        share = marginals.to(torch.float64)
        if share.shape != (k,) or (share <= 0).any() or abs(float(share.sum()) - 1.0) > 1e-6:
            raise ValueError(f"marginals must be {k} positive shares summing to 1, got {share}")
    target = n * share
    log_target = torch.log(target)
    for _ in range(max_iters):
        log_a = log_a - torch.logsumexp(log_a, dim=0, keepdim=True) + log_target
        log_a = log_a - torch.logsumexp(log_a, dim=1, keepdim=True)
        col = torch.exp(torch.logsumexp(log_a, dim=0))
        if torch.max(torch.abs(col / target - 1.0)) < tol:
            break
    return torch.exp(log_a).to(scores.dtype)


def prototype_cross_entropy(
    scores: torch.Tensor, assignment: torch.Tensor, temperature: float
) -> torch.Tensor:
    """``-1/n sum_j sum_k A_kj log Q_kj`` with ``Q = softmax(scores / temperature)`` (eq. 7)."""
    log_q = torch.log_softmax(scores / temperature, dim=1)
    return -(assignment * log_q).sum(dim=1).mean()


def nnpu_risk(
    logit_p: torch.Tensor,
    logit_u: torch.Tensor,
    prior: float,
    beta: float = 0.0,
    gamma: float = 1.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Non-negative PU risk with the sigmoid loss ``l(z, y) = sigmoid(-y z)`` (Kiryo 2017).

    ``risk = pi R_p^+ + max(0, R_u^- - pi R_p^-)``. When the negative part falls below
    ``-beta``, the loss to minimise is ``-gamma (R_u^- - pi R_p^-)`` instead (the paper's
    gradient-ascent step), which pushes the negative risk back up.

    Returns:
        (loss to back-propagate, the non-negative risk estimate) as scalars.
    """
    r_p_pos = torch.sigmoid(-logit_p).mean()
    r_p_neg = torch.sigmoid(logit_p).mean()
    r_u_neg = torch.sigmoid(logit_u).mean()
    negative = r_u_neg - prior * r_p_neg
    risk = prior * r_p_pos + torch.clamp_min(negative, 0.0)
    if negative.item() < -beta:
        return -gamma * negative, risk
    return prior * r_p_pos + negative, risk
