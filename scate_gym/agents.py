"""Perception-free reference drivers that need nothing but the observation.

Every agent has ``reset()`` and ``act(obs, info) -> action`` so that the benchmark runner can use
it by import string (``"scate_gym.agents:PurePursuitAgent"``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["PurePursuitAgent"]


class PurePursuitAgent:
    """Steers straight at the goal (pure pursuit on the goal point) at a cruise speed.

    Uses only ``obs["goal"]`` (heading frame [m]) and ``obs["state"][0]`` (forward speed [m/s]);
    no perception, so it drives through whatever lies on the direct line.

    Args:
        cruise_speed_mps: speed the throttle controller holds [m/s].
        wheelbase_m: wheelbase used for the pursuit curvature [m].
        max_steer_deg: steering angle that maps to a command of 1 [deg].
        speed_gain: throttle per m/s of speed error.
    """

    def __init__(
        self,
        cruise_speed_mps: float = 4.0,
        wheelbase_m: float = 2.8,
        max_steer_deg: float = 32.0,
        speed_gain: float = 0.5,
    ) -> None:
        if cruise_speed_mps <= 0:
            raise ValueError(f"cruise_speed_mps must be > 0, got {cruise_speed_mps}")
        self.cruise_speed_mps = cruise_speed_mps
        self.wheelbase_m = wheelbase_m
        self.max_steer_rad = math.radians(max_steer_deg)
        self.speed_gain = speed_gain

    @classmethod
    def for_vehicle(cls, vehicle: Any, seed: int | None = None, **kwargs: Any) -> PurePursuitAgent:
        """An agent with the wheelbase and steering limit of a :class:`VehicleSpec`.

        ``seed`` is accepted for the runner's convention and unused: the agent is
        deterministic."""
        return cls(wheelbase_m=vehicle.wheelbase_m, max_steer_deg=vehicle.max_steer_deg, **kwargs)

    def reset(self) -> None:
        """Nothing to forget between episodes."""

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        """Action (2,) float32 = (throttle, steer) in [-1, 1]."""
        gx, gy = (float(v) for v in obs["goal"])
        dist2 = max(gx * gx + gy * gy, 1e-6)
        curvature = 2.0 * gy / dist2
        steer = math.atan(self.wheelbase_m * curvature) / self.max_steer_rad
        speed = float(obs["state"][0])
        target = self.cruise_speed_mps if gx > 0 else 0.5 * self.cruise_speed_mps
        throttle = self.speed_gain * (target - speed)
        return np.clip(np.array([throttle, steer], dtype=np.float32), -1.0, 1.0)
