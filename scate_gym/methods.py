"""The method registry: every built-in navigator by name, one place for all the tools.

``scate-bench`` suites (:mod:`scate_gym.bench.suite`) and ``scate-drive --policy`` both read
:data:`METHODS`. A method is an agent taken by import string (``"module:Class"``, built by
:func:`scate_gym.episode.load_agent`), so this module, like the rest of ``scate_gym``, never
imports torch. A method of your own goes into a suite's ``[agents.<name>]`` table
(``docs/bring_your_own_method.md``); it needs no entry here.

Every SMPPI method names its cost profile (:data:`COST_PROFILES`, the ``profile`` keyword of
``scate_model.nav.agents``): ScaTE, its three ablations and the other learned classifiers run
the ``paper`` profile, so each ablation removes exactly one of the paper's terms; the
ScaTE-Gym navigator ``scate_nav`` and the ``oracle`` and ``geometric`` planners it is compared
with run the ``default`` profile. A suite's ``[agents.<name>]`` table may choose another
(``profile = "default"``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["COST_PROFILES", "METHODS", "MethodSpec", "checkpoint_methods", "get_method"]

COST_PROFILES: dict[str, str] = {
    "paper": "the paper's terms: classification constraint, Stabilizing, straight-line goal, "
    "speed limit",
    "default": "the paper's terms plus unseen-cell horizon, body and stranding checks, "
    "cost-to-go goal",
}
"""The cost profiles of ``scate_model.nav.costs.PROFILES`` by name, with what they hold (listed
here so that the torch-free tools can check a name)."""


@dataclass(frozen=True)
class MethodSpec:
    """How to build a method's agent: ``load_agent(agent, vehicle, seed=..., **kwargs)``."""

    agent: str
    """Import string ``"module:Class"``; ``Class.for_vehicle(vehicle, **kwargs)`` if it has
    that factory (see :func:`scate_gym.episode.load_agent`)."""
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""
    checkpoint: str | None = None
    """The shipped checkpoint it reads, by training method (``scate``, ``svdd``, ``soft_svdd``,
    ``nnpu``: ``scate_model/checkpoints/<vehicle>/<checkpoint>.pt``), or ``None``."""
    policy: str | None = None
    """The shipped RL policy it reads (``scate_model/policies/<policy>/<vehicle>/``), or
    ``None``."""
    smppi: bool = False
    """Whether it plans with Smooth MPPI on a cost map (takes ``smppi=`` settings)."""

    @property
    def profile(self) -> str | None:
        """The cost profile it runs (:data:`COST_PROFILES`), or ``None`` (not an SMPPI method,
        or the agent's own default)."""
        value = self.kwargs.get("profile")
        return None if value is None else str(value)

    def as_dict(self) -> dict[str, Any]:
        """The suite manifest's record of the method (agent, kwargs, description)."""
        return {"agent": self.agent, "kwargs": dict(self.kwargs), "description": self.description}


_SMPPI = "scate_model.nav.agents:SMPPIAgent"
_RL = "scate_model.rl.agent:RLAgent"


def _learned(policy: str, model: str, description: str, profile: str = "paper") -> MethodSpec:
    kwargs: dict[str, Any] = {"policy": policy, "profile": profile}
    if model != "scate":
        kwargs["model"] = model
    return MethodSpec(_SMPPI, kwargs, description, checkpoint=model, smppi=True)


METHODS: dict[str, MethodSpec] = {
    "scate": _learned("scate", "scate", "SMPPI on the learned ScaTE map, a1 = a2 = 0.5"),
    "scate_nav": _learned(
        "scate",
        "scate",
        "the ScaTE-Gym navigator: ScaTE's map, the default profile",
        profile="default",
    ),
    "no_classification": _learned(
        "no_classification", "scate", "ScaTE without the Uncertainty term (a1 = 0)"
    ),
    "no_regression": _learned(
        "no_regression", "scate", "ScaTE without the Stabilizing term (a2 = 0)"
    ),
    "wheel_impact": _learned(
        "wheel_impact", "scate", "Stabilizing = sum of the expected wheel impacts"
    ),
    "svdd": _learned(
        "scate", "svdd", "ScaTE cost on the Deep-SVDD checkpoint (its classifier and heads)"
    ),
    "soft_svdd": _learned("scate", "soft_svdd", "ScaTE cost on the soft-boundary SVDD checkpoint"),
    "nnpu": _learned(
        "scate", "nnpu", "ScaTE cost on the nnPU checkpoint (its classifier and heads)"
    ),
    "oracle": MethodSpec(
        "scate_model.nav.agents:OracleAgent",
        {"profile": "default"},
        "same map and SMPPI from this vehicle's ground truth and the true heights",
        smppi=True,
    ),
    "geometric": MethodSpec(
        "scate_model.nav.agents:GeometricAgent",
        {"profile": "default"},
        "slope/step/roughness of the LiDAR height map",
        smppi=True,
    ),
    "pure_pursuit": MethodSpec(
        "scate_gym.agents:PurePursuitAgent", {}, "straight at the goal, no perception"
    ),
    "rl_ppo": MethodSpec(_RL, {"method": "rl_ppo"}, "PPO on the BEV height grid", policy="rl_ppo"),
    "rl_ppo_scate": MethodSpec(
        _RL,
        {"method": "rl_ppo_scate"},
        "PPO on the BEV height grid plus the ScaTE cost channels",
        policy="rl_ppo_scate",
    ),
}
"""The built-in methods by name (the ``paper`` suite's rows)."""


def get_method(name: str) -> MethodSpec:
    """The registered method ``name``.

    Raises:
        ValueError: unknown name (the message lists the registered ones).
    """
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; registered: {', '.join(METHODS)}")
    return METHODS[name]


def checkpoint_methods(checkpoint: str = "scate") -> tuple[str, ...]:
    """The registered methods that read the shipped ``checkpoint`` (e.g. ``scate``: ScaTE and
    its three ablations)."""
    return tuple(name for name, spec in METHODS.items() if spec.checkpoint == checkpoint)
