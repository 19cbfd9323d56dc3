"""The method registry: every built-in navigator by name, one place for all the tools.

``scate-bench`` suites (:mod:`scate_gym.bench.suite`) and ``scate-drive --policy`` both read
:data:`METHODS`. A method is an agent taken by import string (``"module:Class"``, built by
:func:`scate_gym.episode.load_agent`), so this module, like the rest of ``scate_gym``, never
imports torch. A method of your own goes into a suite's ``[agents.<name>]`` table
(``docs/bring_your_own_method.md``); it needs no entry here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["METHODS", "MethodSpec", "checkpoint_methods", "get_method"]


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

    def as_dict(self) -> dict[str, Any]:
        """The suite manifest's record of the method (agent, kwargs, description)."""
        return {"agent": self.agent, "kwargs": dict(self.kwargs), "description": self.description}


_SMPPI = "scate_model.nav.agents:SMPPIAgent"
_RL = "scate_model.rl.agent:RLAgent"


def _learned(policy: str, model: str, description: str) -> MethodSpec:
    kwargs = {"policy": policy} if model == "scate" else {"policy": policy, "model": model}
    return MethodSpec(_SMPPI, kwargs, description, checkpoint=model, smppi=True)


METHODS: dict[str, MethodSpec] = {
    "scate": _learned("scate", "scate", "SMPPI on the learned ScaTE map, a1 = a2 = 0.5"),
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
        {},
        "same map and SMPPI from the true classes/heights",
        smppi=True,
    ),
    "geometric": MethodSpec(
        "scate_model.nav.agents:GeometricAgent",
        {},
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
