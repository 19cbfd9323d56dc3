"""Evaluation of an agent on held-out episodes: success, rollover and collision rates per
scene."""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from scate_gym.cli.drive import run_episode
from scate_gym.env import OUTCOMES
from scate_gym.metrics import EpisodeMetrics
from scate_model.rl.config import ENV_ID

__all__ = ["EvalResult", "evaluate"]


@dataclass(frozen=True)
class EvalResult:
    """Rates over the episodes of one scene."""

    scene: str
    episodes: int
    outcomes: dict[str, int]
    success_rate: float
    rollover_rate: float
    collision_rate: float
    mean_return: float
    mean_steps: float
    mean_time_to_goal_s: float | None
    """Mean over successful episodes [s]; ``None`` without any."""
    mean_barn_score: float
    seeds: tuple[int, ...]

    def as_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self)))


def _rates(scene: str, metrics: Sequence[EpisodeMetrics], seeds: Sequence[int]) -> EvalResult:
    n = len(metrics)
    counts = Counter(m.outcome for m in metrics)
    times = [m.time_to_goal_s for m in metrics if m.time_to_goal_s is not None]
    return EvalResult(
        scene=scene,
        episodes=n,
        outcomes={k: counts.get(k, 0) for k in OUTCOMES},
        success_rate=counts.get("success", 0) / n,
        rollover_rate=counts.get("rollover", 0) / n,
        collision_rate=counts.get("collision", 0) / n,
        mean_return=float(np.mean([m.total_reward for m in metrics])),
        mean_steps=float(np.mean([m.steps for m in metrics])),
        mean_time_to_goal_s=float(np.mean(times)) if times else None,
        mean_barn_score=float(np.mean([m.barn_score for m in metrics])),
        seeds=tuple(seeds),
    )


def evaluate(
    agent: Any,
    *,
    vehicle: str,
    scenes: Sequence[str],
    episodes: int,
    lidar: str,
    seed: int = 0,
    split: str = "test",
    env_kwargs: dict[str, Any] | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[EvalResult]:
    """Success / rollover / collision rates of ``agent`` per scene (:mod:`scate_gym.metrics`).

    Episode ``k`` of every scene starts from ``reset(seed=seed + k)`` on ``split``.

    Args:
        agent: anything with ``reset()`` and ``act(obs, info)`` (e.g. :class:`RLAgent`).
        env_kwargs: more ``ScaTE-OffRoad-v0`` keywords (start jitter, time limit).
        progress: called with 1 after each episode.
    """
    results = []
    for scene in scenes:
        env = gym.make(
            ENV_ID, vehicle=vehicle, scene=scene, lidar=lidar, split=split, **(env_kwargs or {})
        )
        try:
            seeds = [seed + k for k in range(episodes)]
            metrics = []
            for s in seeds:
                metrics.append(run_episode(env, agent, s))
                if progress is not None:
                    progress(1)
        finally:
            env.close()
        results.append(_rates(scene, metrics, seeds))
    return results
