"""Agents and a scene for the runner tests (importable by spawned workers as
``tests.scate_gym.bench.helpers``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from scate_gym.agents import PurePursuitAgent
from tests.scate_gym.test_cli import SMALL_SCENE

__all__ = ["SMALL_SCENE", "CrashingAgent", "FileReadingAgent", "SeededWobbleAgent"]


class CrashingAgent(PurePursuitAgent):
    """Pure pursuit that raises in its ``crash_at``-th ``act`` call."""

    def __init__(self, crash_at: int = 3, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.crash_at = crash_at
        self.calls = 0

    @classmethod
    def for_vehicle(cls, vehicle: Any, seed: int | None = None, crash_at: int = 3) -> Any:
        return cls(crash_at=crash_at, wheelbase_m=vehicle.wheelbase_m)

    def reset(self) -> None:
        self.calls = 0

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        self.calls += 1
        if self.calls >= self.crash_at:
            raise RuntimeError("wheel fell off")
        return super().act(obs, info)


class SeededWobbleAgent(PurePursuitAgent):
    """Pure pursuit plus steering noise from ``seed``: rows differ between seeds, and must
    not differ between executors."""

    def __init__(self, seed: int = 0, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    @classmethod
    def for_vehicle(cls, vehicle: Any, seed: int = 0) -> Any:
        return cls(seed=seed, wheelbase_m=vehicle.wheelbase_m)

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        action = super().act(obs, info)
        action[1] = np.clip(action[1] + self.rng.normal(0.0, 0.3), -1.0, 1.0)
        return action


class FileReadingAgent(PurePursuitAgent):
    """Pure pursuit that names a checkpoint file and a policy folder, as the learned agents do
    (``checkpoint``, ``policy_dir``): the runner's digest columns come from them."""

    def __init__(
        self, checkpoint: str | None = None, policy_dir: str | None = None, **kwargs: Any
    ) -> None:
        super().__init__(**kwargs)
        self.checkpoint = checkpoint
        self.policy_dir = policy_dir

    @classmethod
    def for_vehicle(
        cls,
        vehicle: Any,
        seed: int | None = None,
        checkpoint: str | None = None,
        policy_dir: str | None = None,
    ) -> Any:
        return cls(checkpoint, policy_dir, wheelbase_m=vehicle.wheelbase_m)
