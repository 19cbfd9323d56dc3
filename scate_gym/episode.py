"""Run one episode of an agent on an env, and load agents by import string.

An *agent* is any object with ``reset()`` and ``act(obs, info) -> action`` (``(2,)`` in
[-1, 1]); :func:`load_agent` builds one from ``"module:Class"`` so that ``scate-drive --agent``
and the benchmark runner (:mod:`scate_gym.bench`) take agents from any package without this one
importing it. An agent with a ``terrain`` attribute (``scate_model.nav.agents.OracleAgent``) is
given the episode's true terrain after every reset.
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path
from typing import Any

import gymnasium as gym

from scate_gym.metrics import EpisodeLog, EpisodeMetrics, summarize
from scate_gym.recording import EpisodeRecorder, RecorderConfig, agent_debug

__all__ = [
    "OPTIONAL_AGENT_KWARGS",
    "import_string",
    "load_agent",
    "run_episode",
    "run_episode_log",
]


def load_agent(spec: str, vehicle: Any, **kwargs: Any) -> Any:
    """Instantiate an agent from ``"module:Class"`` (or ``"module:factory"``).

    ``Class.for_vehicle(vehicle, **kwargs)`` where the class has that factory, else
    ``Class(**kwargs)``. Keywords the factory does not accept are dropped only if they are in
    :data:`OPTIONAL_AGENT_KWARGS` (``seed``: an agent without randomness need not take one);
    any other is an error naming the keyword.

    Raises:
        ValueError: malformed string, module or class not found, or a keyword the agent does
            not accept.
    """
    cls = import_string(spec, "agent", "module:Class")
    factory = getattr(cls, "for_vehicle", None)
    call = factory if callable(factory) else cls
    kwargs = _accepted(call, kwargs, spec)
    return call(vehicle, **kwargs) if callable(factory) else call(**kwargs)


def import_string(spec: str, what: str, form: str = "module:name") -> Any:
    """The object named by ``"module:name"`` (``what`` and ``form`` word the errors).

    Raises:
        ValueError: a malformed string, or a module or name that does not import.
    """
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise ValueError(f"{what} must be '{form}', got {spec!r}")
    try:
        return getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"cannot load {what} {spec!r}: {exc}") from exc


OPTIONAL_AGENT_KWARGS: frozenset[str] = frozenset({"seed"})
"""Keywords :func:`load_agent` drops silently where an agent's factory does not take them."""


def _accepted(call: Any, kwargs: dict[str, Any], spec: str) -> dict[str, Any]:
    try:
        params = inspect.signature(call).parameters
    except (TypeError, ValueError):  # builtins without a signature: pass everything
        return dict(kwargs)
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return dict(kwargs)
    out = {}
    for key, value in kwargs.items():
        if key in params:
            out[key] = value
        elif key not in OPTIONAL_AGENT_KWARGS:
            valid = [k for k in params if k not in ("self", "cls", "vehicle")]
            raise ValueError(f"agent {spec!r} takes no keyword {key!r}; it takes {valid}")
    return out


def run_episode(env: gym.Env, agent: Any, seed: int, **kwargs: Any) -> EpisodeMetrics:
    """Run one episode of ``agent`` on ``env`` from ``reset(seed=seed)`` and score it.

    Keywords are those of :func:`run_episode_log` (``record``, ``record_config``,
    ``max_steps``, ``options``).

    Raises:
        gymnasium.error.DependencyNotInstalled: ``record`` is given and rerun-sdk is missing.
    """
    return summarize(run_episode_log(env, agent, seed, **kwargs))


def run_episode_log(
    env: gym.Env,
    agent: Any,
    seed: int,
    *,
    record: str | Path | None = None,
    record_config: RecorderConfig | None = None,
    max_steps: int | None = None,
    options: dict[str, Any] | None = None,
) -> EpisodeLog:
    """Run one episode of ``agent`` on ``env`` from ``reset(seed=seed)``; its step-by-step
    :class:`EpisodeLog` (:func:`run_episode` scores it).

    Args:
        record: also write the episode to this Rerun ``.rrd`` file (observations, ``info``,
            actions, rewards and the agent's ``debug()`` output, see
            :mod:`scate_gym.recording`).
        record_config: a :class:`~scate_gym.recording.RecorderConfig` for ``record``.
        max_steps: stop after this many control steps even if the env has not ended the
            episode (its outcome then stays ``running``).
        options: ``env.reset`` options (``{"terrain_seed": k}`` for a ``random`` scene).

    An agent with a ``terrain`` attribute (``scate_model.nav.agents.OracleAgent``) is given the
    episode's true terrain (``env.unwrapped.terrain``) after every reset; an agent with a
    ``recovery`` mapping (the SMPPI agents' recovery counts) has it copied into the log at the
    end (:meth:`EpisodeLog.note_agent`).
    """
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(agent, "terrain"):
        agent.terrain = env.unwrapped.terrain
    agent.reset()
    log = EpisodeLog.start(env, info)
    recorder = None
    if record is not None:
        base = env.unwrapped
        recorder = EpisodeRecorder(
            record,
            base.terrain,
            base.vehicle,
            config=record_config,
            recording_name=f"{base.vehicle.name} {base.terrain.name} seed {seed}",
        )
        recorder.log_reset(obs, info)
    try:
        done = False
        while not done:
            action = agent.act(obs, info)
            if recorder is not None:
                recorder.log_agent(action=action, agent_debug=agent_debug(agent))
            obs, reward, terminated, truncated, info = env.step(action)
            log.record(reward, info)
            if recorder is not None:
                recorder.log_step(obs, info, reward=reward)
            done = terminated or truncated
            if max_steps is not None and len(log.rewards) >= max_steps:
                done = True
    finally:
        if recorder is not None:
            recorder.close()
    log.note_agent(agent)
    return log
