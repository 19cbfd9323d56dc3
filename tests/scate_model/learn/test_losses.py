"""Losses against independent references: torch's GaussianNLLLoss, hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch

from scate_model.learn.losses import (
    gaussian_nll,
    nnpu_risk,
    prototype_cross_entropy,
    sinkhorn,
    soft_svdd_loss,
    squared_distance,
)


def test_sinkhorn_assignments_are_equipartitioned() -> None:
    g = torch.Generator().manual_seed(0)
    n, k = 5000, 8
    z = torch.nn.functional.normalize(torch.randn(n, 16, generator=g), dim=1)
    # a skewed cloud: most samples close to prototype 0
    z[: n // 2] += 2.0 * torch.nn.functional.normalize(torch.ones(16), dim=0)
    z = torch.nn.functional.normalize(z, dim=1)
    protos = torch.nn.functional.normalize(torch.randn(k, 16, generator=g), dim=1)
    scores = z @ protos.T
    raw = torch.softmax(scores / 0.05, dim=1).sum(dim=0)
    assert (raw.max() / raw.min()) > 3  # the plain posterior is far from balanced
    a = sinkhorn(scores, 0.05)
    cols = a.sum(dim=0)
    assert torch.allclose(cols, torch.full((k,), n / k), rtol=0.01)
    assert torch.allclose(a.sum(dim=1), torch.ones(n), atol=1e-5)
    assert (a >= 0).all()


def test_gaussian_nll_agrees_with_torch() -> None:
    g = torch.Generator().manual_seed(1)
    mean, target = torch.randn(100, generator=g), torch.randn(100, generator=g)
    std = torch.rand(100, generator=g) + 0.05
    ref = torch.nn.GaussianNLLLoss(reduction="none")(mean, target, std**2)
    assert torch.allclose(gaussian_nll(mean, std, target), ref, atol=1e-6)


def test_squared_distance_and_soft_svdd_by_hand() -> None:
    z = torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])
    c = torch.tensor([1.0, 0.0])
    d2 = squared_distance(z, c)
    assert torch.allclose(d2, torch.tensor([0.0, 2.0, 0.16 + 0.64]))
    # R^2 = 0.5, nu = 0.5: 0.5 + mean(max(0, [0, 2, 0.8] - 0.5)) / 0.5 = 0.5 + (1.5 + 0.3) / 3 / 0.5
    loss = soft_svdd_loss(d2, torch.tensor(0.5), 0.5)
    assert loss.item() == pytest.approx(0.5 + (1.5 + 0.3) / 3 / 0.5)


def _sig(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def test_nnpu_risk_by_hand() -> None:
    lp = torch.tensor([2.0, 0.5])
    lu = torch.tensor([-1.0, 1.0, 3.0])
    pi = 0.5
    r_p_pos = (_sig(-2.0) + _sig(-0.5)) / 2
    r_p_neg = (_sig(2.0) + _sig(0.5)) / 2
    r_u_neg = (_sig(-1.0) + _sig(1.0) + _sig(3.0)) / 3
    loss, risk = nnpu_risk(lp, lu, pi)
    neg = r_u_neg - pi * r_p_neg
    assert neg > 0
    assert loss.item() == pytest.approx(pi * r_p_pos + neg, rel=1e-6)
    assert risk.item() == pytest.approx(pi * r_p_pos + neg, rel=1e-6)
    # unlabeled all scored very positive: the negative risk goes below zero, the loss becomes
    # -gamma * (negative part), the reported risk clamps it at zero
    lu2 = torch.tensor([-8.0, -8.0])
    loss2, risk2 = nnpu_risk(lp, lu2, pi, beta=0.0, gamma=1.0)
    neg2 = 2 * _sig(-8.0) / 2 - pi * r_p_neg
    assert neg2 < 0
    assert loss2.item() == pytest.approx(-neg2, rel=1e-6)
    assert risk2.item() == pytest.approx(pi * r_p_pos, rel=1e-6)


def test_prototype_cross_entropy_by_hand() -> None:
    scores = torch.tensor([[0.1, 0.0], [0.0, 0.2]])
    a = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    tau = 0.1
    q00 = math.exp(1.0) / (math.exp(1.0) + 1.0)
    q11 = math.exp(2.0) / (math.exp(2.0) + 1.0)
    expected = -(math.log(q00) + math.log(q11)) / 2
    assert prototype_cross_entropy(scores, a, tau).item() == pytest.approx(expected, rel=1e-6)


def test_sinkhorn_meets_given_marginals_and_rejects_bad_ones() -> None:
    g = torch.Generator().manual_seed(2)
    scores = torch.nn.functional.normalize(torch.randn(3000, 4, generator=g), dim=1)
    shares = torch.tensor([0.5, 0.2, 0.2, 0.1])
    a = sinkhorn(scores, 0.05, marginals=shares)
    assert torch.allclose(a.sum(dim=0), 3000 * shares, rtol=0.01)
    with pytest.raises(ValueError, match="positive shares summing to 1"):
        sinkhorn(scores, 0.05, marginals=torch.tensor([0.5, 0.5, 0.5, -0.5]))
