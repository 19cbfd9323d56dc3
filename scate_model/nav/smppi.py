"""Smooth MPPI (Kim et al., "Smooth Model Predictive Path Integral Control without Smoothing",
RA-L 2022, the ScaTE paper's reference [SMPPI]): a batched torch controller.

The controller samples in the *action-derivative* space and integrates to actions:

1. ``eps ~ N(0, diag(noise_sigma^2))`` of shape ``(K, T, nu)`` from an explicit
   ``torch.Generator`` (sample 0 is the noise-free nominal when ``include_nominal``).
2. Derivatives ``du = clamp(dU + eps, -rate_max, rate_max)`` [1/s].
3. Actions ``u_t = clamp(u_prev + dt * sum_{s<=t} du_s, action_min, action_max)``, integrated from
   the action applied last, so every sampled sequence starts where the vehicle is. Clamping is
   1-Lipschitz, so ``|u_t - u_{t-1}| <= rate_max * dt`` holds for every sample, first step
   included.
4. Rollout through ``dynamics (K, nx), (K, nu) -> (K, nx)``; ``cost(states (K, T, nx), actions
   (K, T, nu)) -> (K,)`` prices the whole batch at once (so a learned head can be evaluated for
   all ``K x T`` states in one call).
5. Total cost = rollout cost + ``w_smooth * sum_t ||u_t - u_{t-1}||^2`` (the smoothness cost on
   the action sequence) + optionally ``lambda * sum_t dU_t^T Sigma^-1 eps_t`` (the MPPI control
   cost of the realised derivative noise, ``control_cost_weight``). Non-finite costs count as
   ``+inf`` (weight 0).
6. Weights ``w = softmax(-(c - min c) / lambda)``; the new nominal action sequence is the
   weighted mean of the sampled sequences (a convex combination, so it keeps the bounds and
   the derivative bounds); its derivative sequence is recovered by differencing.
7. The first action is returned; the nominal is shifted one step (last action repeated, last
   derivative 0).

Against ``pytorch_mppi.SMPPI`` (0.9): that one draws its noise from the global torch RNG, adds
``dt * du_t`` to the nominal action of the same step instead of integrating over time (so the
sampled actions' step-to-step change is not bounded by the derivative bound), and does not start
the sequences from the last applied action. ``benchmarks/perf/planner.py`` measures both on the
same dynamics and cost.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar

import torch

from scate_gym.config import Bound, at_least, check_bounds, from_dict, non_negative, positive

__all__ = ["SMPPI", "SMPPIConfig"]

Dynamics = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
TrajectoryCost = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class SMPPIConfig:
    """Controller parameters (units per field)."""

    num_samples: int = 1024
    """K, sampled sequences per command."""
    horizon: int = 30
    """T, steps per sequence."""
    dt_s: float = 0.1
    """Step length = the control period [s]."""
    temperature: float = 5.0
    """lambda, in cost units: larger values average over more samples."""
    noise_sigma: tuple[float, ...] = (2.0, 1.0)
    """Per action dimension, standard deviation of the derivative noise [1/s]."""
    smoothness_weight: float = 10.0
    """Weight of ``sum_t ||u_t - u_{t-1}||^2`` (actions in [-1, 1]) [cost units]."""
    control_cost_weight: float = 0.0
    """Scale of the MPPI control cost ``lambda dU^T Sigma^-1 eps`` (1: as pytorch_mppi). Off by
    default: the smoothness cost already regularises the derivatives, and this term biased the
    plan toward zero derivative (a steer-tracking test settled 0.07 short of its target with
    it)."""
    include_nominal: bool = True
    """Sample 0 is the nominal sequence without noise."""

    BOUNDS: ClassVar[dict[str, Bound]] = {
        "num_samples": at_least(1),
        "horizon": at_least(1),
        "dt_s": positive(),
        "temperature": positive(),
        "noise_sigma": positive(),
        "smoothness_weight": non_negative(),
        "control_cost_weight": non_negative(),
    }
    """Accepted values of each numeric field (:func:`scate_gym.config.check_bounds`)."""

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)
        if not self.noise_sigma:
            raise ValueError("noise_sigma must give one standard deviation per action, got ()")


class SMPPI:
    """Smooth MPPI over action derivatives (see the module docstring for the algorithm).

    Args:
        dynamics: ``(K, nx), (K, nu) -> (K, nx)``.
        cost: ``states (K, T, nx), actions (K, T, nu) -> (K,)``; states are those *after* each
            action.
        nx: state size.
        action_min, action_max: ``(nu,)`` action bounds.
        rate_max: ``(nu,)`` largest |d action / dt| [1/s].
        config: an :class:`SMPPIConfig` or a mapping of its fields.
        generator: the only source of random numbers (``torch.Generator``, CPU).
        dtype: tensor dtype.
    """

    def __init__(
        self,
        dynamics: Dynamics,
        cost: TrajectoryCost,
        nx: int,
        action_min: Sequence[float] | torch.Tensor,
        action_max: Sequence[float] | torch.Tensor,
        rate_max: Sequence[float] | torch.Tensor,
        config: SMPPIConfig | dict | None = None,
        *,
        generator: torch.Generator,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        if isinstance(config, dict):
            config = from_dict(SMPPIConfig, config, where="SMPPIConfig")
        self.config = cfg = config or SMPPIConfig()
        if not isinstance(generator, torch.Generator):
            raise TypeError(f"generator must be a torch.Generator, got {type(generator).__name__}")
        self.dynamics = dynamics
        self.cost = cost
        self.nx = int(nx)
        self.dtype = dtype
        self.generator = generator
        self.action_min = torch.as_tensor(action_min, dtype=dtype).reshape(-1)
        self.action_max = torch.as_tensor(action_max, dtype=dtype).reshape(-1)
        self.rate_max = torch.as_tensor(rate_max, dtype=dtype).reshape(-1)
        self.nu = nu = self.action_min.numel()
        if self.action_max.numel() != nu or self.rate_max.numel() != nu:
            raise ValueError(
                f"action_min, action_max and rate_max must have the same size, got {nu}, "
                f"{self.action_max.numel()}, {self.rate_max.numel()}"
            )
        if not bool((self.action_max > self.action_min).all()):
            raise ValueError("action_max must be above action_min in every dimension")
        if not bool((self.rate_max > 0).all()) or not bool(torch.isfinite(self.rate_max).all()):
            raise ValueError(f"rate_max must be positive and finite, got {self.rate_max.tolist()}")
        if len(cfg.noise_sigma) != nu:
            raise ValueError(
                f"noise_sigma has {len(cfg.noise_sigma)} entries, the action has {nu} dimensions"
            )
        self.base_sigma = torch.tensor(cfg.noise_sigma, dtype=dtype)
        self.sigma = self.base_sigma.clone()
        """(nu,) derivative noise in use [1/s] (``noise_sigma``, or widened by
        :meth:`set_search`)."""
        self.num_samples = cfg.num_samples
        """K in use (``num_samples``, or widened by :meth:`set_search`)."""
        self._steps = torch.arange(1, cfg.horizon + 1, dtype=dtype)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, action: Sequence[float] | torch.Tensor | None = None) -> None:
        """Forget the plan; the last applied action is ``action`` (default: zeros, clamped)."""
        cfg = self.config
        prev = torch.zeros(self.nu, dtype=self.dtype) if action is None else action
        self.u_prev = torch.as_tensor(prev, dtype=self.dtype).reshape(self.nu)
        self.u_prev = torch.maximum(torch.minimum(self.u_prev, self.action_max), self.action_min)
        self.U = self.u_prev.expand(cfg.horizon, self.nu).clone()
        """(T, nu) nominal action sequence."""
        self.dU = torch.zeros(cfg.horizon, self.nu, dtype=self.dtype)
        """(T, nu) nominal action-derivative sequence [1/s]."""
        self.states: torch.Tensor | None = None
        self.actions: torch.Tensor | None = None
        self.costs: torch.Tensor | None = None
        self.weights: torch.Tensor | None = None
        self._plan_state: torch.Tensor | None = None
        self._nominal_states: torch.Tensor | None = None

    def hold(self, action: Sequence[float] | torch.Tensor) -> None:
        """``action`` was applied without the controller (e.g. a recovery manoeuvre): the
        nominal sequence restarts from it, held constant; the last plan's record (``states``,
        ``costs``, ``weights``) is kept."""
        prev = torch.as_tensor(action, dtype=self.dtype).reshape(self.nu)
        self.u_prev = torch.maximum(torch.minimum(prev, self.action_max), self.action_min)
        self.U = self.u_prev.expand(self.config.horizon, self.nu).clone()
        self.dU = torch.zeros(self.config.horizon, self.nu, dtype=self.dtype)

    def set_search(self, samples_factor: float = 1.0, noise_factor: float = 1.0) -> None:
        """Sample ``samples_factor`` times ``num_samples`` sequences with ``noise_factor`` times
        ``noise_sigma`` from the next plan on (1, 1: the configured search).

        Raises:
            ValueError: a factor below 1 or not finite.
        """
        for name, f in (("samples_factor", samples_factor), ("noise_factor", noise_factor)):
            if not (math.isfinite(f) and f >= 1.0):
                raise ValueError(f"{name} must be a finite number >= 1, got {f!r}")
        self.num_samples = max(1, round(self.config.num_samples * samples_factor))
        self.sigma = self.base_sigma * float(noise_factor)

    # ------------------------------------------------------------------ sampling
    def sample(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Sampled ``actions (K, T, nu)`` and realised derivative noise ``(K, T, nu)`` [1/s]
        around the nominal (draws from the generator)."""
        cfg = self.config
        k, t, nu = self.num_samples, cfg.horizon, self.nu
        eps = torch.randn(k, t, nu, generator=self.generator, dtype=self.dtype) * self.sigma
        if cfg.include_nominal:
            eps[0] = 0.0
        du = torch.maximum(torch.minimum(self.dU + eps, self.rate_max), -self.rate_max)
        actions = self.u_prev + torch.cumsum(du, dim=1) * cfg.dt_s
        actions = torch.maximum(torch.minimum(actions, self.action_max), self.action_min)
        realised = self._derivative(actions) - self.dU
        return actions, realised

    def _derivative(self, actions: torch.Tensor) -> torch.Tensor:
        """``(..., T, nu)`` actions -> their derivative from ``u_prev`` [1/s]."""
        first = self.u_prev.expand(*actions.shape[:-2], 1, self.nu)
        return torch.diff(actions, dim=-2, prepend=first) / self.config.dt_s

    def rollout(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """States after each action: ``state (nx,)``, ``actions (K, T, nu)`` -> ``(K, T, nx)``.

        A dynamics model with a ``rollout(state, actions)`` of its own (e.g.
        :meth:`~scate_model.nav.dynamics.VehicleDynamics.rollout`, batched over the horizon) is
        used as is; otherwise the model is called once per step."""
        batched = getattr(self.dynamics, "rollout", None)
        if batched is not None:
            return batched(state.to(self.dtype).reshape(self.nx), actions)
        k, t, _ = actions.shape
        s = state.to(self.dtype).reshape(1, self.nx).expand(k, self.nx)
        out = torch.empty(k, t, self.nx, dtype=self.dtype)
        for i in range(t):
            s = self.dynamics(s, actions[:, i])
            out[:, i] = s
        return out

    # ------------------------------------------------------------------ control
    def plan(self, state: torch.Tensor) -> torch.Tensor:
        """Update the nominal sequence from ``state (nx,)`` without applying it; returns the
        nominal ``(T, nu)``."""
        cfg = self.config
        state = torch.as_tensor(state, dtype=self.dtype).reshape(self.nx)
        if not bool(torch.isfinite(state).all()):
            raise ValueError(f"state must be finite, got {state.tolist()}")
        actions, noise = self.sample()
        states = self.rollout(state, actions)
        rollout_cost = self.cost(states, actions).to(self.dtype).reshape(-1)
        k = actions.shape[0]
        if rollout_cost.shape != (k,):
            raise ValueError(f"cost must return shape ({k},), got {tuple(rollout_cost.shape)}")
        du = torch.diff(actions, dim=1, prepend=self.u_prev.expand(k, 1, self.nu))
        smooth = cfg.smoothness_weight * du.square().sum(dim=(1, 2))
        control = (
            cfg.control_cost_weight
            * cfg.temperature
            * (self.dU * noise / self.sigma.square()).sum(dim=(1, 2))
        )
        total = rollout_cost + smooth + control
        total = torch.where(torch.isfinite(total), total, torch.full_like(total, math.inf))
        finite = torch.isfinite(total)
        if bool(finite.any()):
            best = total[finite].min()
            weights = torch.softmax(-(total - best) / cfg.temperature, dim=0)
            weights = torch.where(finite, weights, torch.zeros_like(weights))
            weights = weights / weights.sum()
            self.U = torch.einsum("k,ktn->tn", weights, actions)
            self.U = torch.maximum(torch.minimum(self.U, self.action_max), self.action_min)
            self.dU = self._derivative(self.U)
        else:  # nothing is priced: brake, steer straight, within the derivative bounds
            weights = torch.zeros_like(total)
            self.U = self._safe_stop()
            self.dU = self._derivative(self.U)
        self.states, self.actions, self.costs, self.weights = states, actions, total, weights
        self._plan_state, self._plan_U = state, self.U.clone()
        self._nominal_states = None
        return self.U

    @property
    def nominal_states(self) -> torch.Tensor | None:
        """``(T, nx)`` states along the nominal sequence of the last plan (computed on first
        access), or ``None`` before the first plan."""
        if self._plan_state is None:
            return None
        if self._nominal_states is None:
            self._nominal_states = self.rollout(self._plan_state, self._plan_U.unsqueeze(0))[0]
        return self._nominal_states

    def _safe_stop(self) -> torch.Tensor:
        """(T, nu) a sequence moving every action toward 0 (neutral) at the rate bound: the
        fallback when no sample has a finite cost."""
        step = self.rate_max * self.config.dt_s * self._steps[:, None]
        zero = torch.zeros(self.nu, dtype=self.dtype)
        target = torch.maximum(torch.minimum(zero, self.action_max), self.action_min)
        delta = (target - self.u_prev).expand_as(step)
        return self.u_prev + torch.maximum(torch.minimum(delta, step), -step)

    def command(self, state: torch.Tensor) -> torch.Tensor:
        """Plan from ``state (nx,)``, apply the first action: returns it ``(nu,)`` and shifts
        the nominal one step."""
        self.plan(state)
        action = self.U[0].clone()
        self.u_prev = action
        self.U = torch.cat([self.U[1:], self.U[-1:]], dim=0)
        self.dU = self._derivative(self.U)
        return action
