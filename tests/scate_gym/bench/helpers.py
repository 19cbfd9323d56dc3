"""Agents and a scene for the runner tests (importable by spawned workers as
``tests.scate_gym.bench.helpers``)."""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Any

import numpy as np

from scate_gym.agents import PurePursuitAgent
from tests.scate_gym.test_cli import SMALL_SCENE

__all__ = [
    "SMALL_SCENE",
    "CrashingAgent",
    "FileReadingAgent",
    "KillingAgent",
    "SeededWobbleAgent",
]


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


class KillingAgent(SeededWobbleAgent):
    """The wobble agent, except that in the episode of seed ``kill_seed`` it kills its own
    process with SIGKILL (as the OOM killer would) at its ``kill_at``-th ``act`` call.

    With ``marker_dir`` it dies only while ``marker_dir/killed_<seed>`` does not exist, and
    creates that file as it dies: the retry in a fresh worker then runs the episode through.
    Without it, it dies every time.
    """

    def __init__(self, kill_seed: int, kill_at: int, marker_dir: str | None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.kill_seed = kill_seed
        self.kill_at = kill_at
        self.marker_dir = marker_dir
        self.calls = 0

    @classmethod
    def for_vehicle(
        cls,
        vehicle: Any,
        seed: int = 0,
        kill_seed: int = 1,
        kill_at: int = 5,
        marker_dir: str | None = None,
    ) -> Any:
        return cls(kill_seed, kill_at, marker_dir, seed=seed, wheelbase_m=vehicle.wheelbase_m)

    def reset(self) -> None:
        super().reset()
        self.calls = 0

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        self.calls += 1
        if self.seed == self.kill_seed and self.calls == self.kill_at:
            marker = (
                None if self.marker_dir is None else Path(self.marker_dir) / f"killed_{self.seed}"
            )
            if marker is None or not marker.exists():
                if marker is not None:
                    marker.write_text("killed once\n")
                os.kill(os.getpid(), signal.SIGKILL)
        return super().act(obs, info)
