"""An agent of your own, taken by the benchmark runner by import string (``own_agent:...``).

The contract (:func:`scate_gym.episode.load_agent`, :func:`scate_gym.episode.run_episode`):

- ``Class.for_vehicle(vehicle, **kwargs)``: the runner calls it with the episode's
  :class:`~scate_gym.vehicle.VehicleSpec`, ``seed=<episode seed>`` and the suite's
  ``[agents.<name>].kwargs``. (Without ``for_vehicle`` the runner calls ``Class(**kwargs)``.)
  ``seed`` may be left out of the signature by an agent without randomness; any other keyword
  it does not take is an error naming that keyword.
- ``reset()``: called after every ``env.reset``; forget everything from the last episode.
- ``act(obs, info) -> (2,)`` float32 (throttle/brake, steer positive left) in [-1, 1], never
  NaN. ``obs`` and ``info`` are those of ``ScaTE-OffRoad-v0`` (see :mod:`scate_gym.env`).

:class:`TiltAwarePursuitAgent` is deliberately simple: pure pursuit on the goal, like the
built-in ``pure_pursuit`` method, but it slows down as the chassis tilts and limits how fast its
steering command changes. It uses only ``obs`` (no LiDAR), so it does not avoid obstacles.

Run it in a suite of your own (``examples/own_suite.toml``) from the repository root::

    PYTHONPATH=examples scate-bench --suite examples/own_suite.toml --out results/own

or alone: ``PYTHONPATH=examples scate-drive --agent own_agent:TiltAwarePursuitAgent``.
See ``docs/bring_your_own_method.md``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from scate_gym.vehicle import VehicleSpec

__all__ = ["TiltAwarePursuitAgent"]


class TiltAwarePursuitAgent:
    """Pure pursuit on the goal point, slower on tilted ground, with a steering rate limit.

    The speed target falls linearly from ``cruise_speed_mps`` on level ground to
    ``min_speed_mps`` at a tilt (the angle between the chassis z and world z, from
    ``obs["state"]`` roll and pitch) of ``max_tilt_deg`` and beyond.

    Args:
        wheelbase_m: wheelbase used for the pursuit curvature [m].
        max_steer_deg: steering angle that a command of 1 gives [deg].
        cruise_speed_mps: speed target on level ground [m/s].
        min_speed_mps: speed target at ``max_tilt_deg`` [m/s].
        max_tilt_deg: tilt at which the speed target reaches ``min_speed_mps`` [deg].
        steer_step: largest change of the steering command per control step.
        speed_gain: throttle per m/s of speed error.

    Raises:
        ValueError: a speed, angle or step that is not positive, or ``min_speed_mps`` above
            ``cruise_speed_mps``.
    """

    def __init__(
        self,
        wheelbase_m: float = 2.8,
        max_steer_deg: float = 32.0,
        *,
        cruise_speed_mps: float = 4.0,
        min_speed_mps: float = 1.0,
        max_tilt_deg: float = 20.0,
        steer_step: float = 0.2,
        speed_gain: float = 0.5,
    ) -> None:
        for key, value in (
            ("wheelbase_m", wheelbase_m),
            ("max_steer_deg", max_steer_deg),
            ("cruise_speed_mps", cruise_speed_mps),
            ("min_speed_mps", min_speed_mps),
            ("max_tilt_deg", max_tilt_deg),
            ("steer_step", steer_step),
            ("speed_gain", speed_gain),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be a positive number, got {value!r}")
        if min_speed_mps > cruise_speed_mps:
            raise ValueError(
                f"min_speed_mps ({min_speed_mps}) must not exceed cruise_speed_mps "
                f"({cruise_speed_mps})"
            )
        self.wheelbase_m = float(wheelbase_m)
        self.max_steer_rad = math.radians(max_steer_deg)
        self.cruise_speed_mps = float(cruise_speed_mps)
        self.min_speed_mps = float(min_speed_mps)
        self.max_tilt_rad = math.radians(max_tilt_deg)
        self.steer_step = float(steer_step)
        self.speed_gain = float(speed_gain)
        self._steer = 0.0

    @classmethod
    def for_vehicle(
        cls, vehicle: VehicleSpec, seed: int | None = None, **kwargs: Any
    ) -> TiltAwarePursuitAgent:
        """An agent with ``vehicle``'s wheelbase and steering limit; ``kwargs`` as the class.

        ``seed`` is accepted and unused: the agent is deterministic."""
        return cls(vehicle.wheelbase_m, vehicle.max_steer_deg, **kwargs)

    def reset(self) -> None:
        """Start the next episode with the steering command at 0."""
        self._steer = 0.0

    def speed_target_mps(self, roll_rad: float, pitch_rad: float) -> float:
        """The speed target [m/s] at a chassis roll and pitch [rad]."""
        tilt = math.acos(max(-1.0, min(1.0, math.cos(roll_rad) * math.cos(pitch_rad))))
        share = min(tilt / self.max_tilt_rad, 1.0)
        return self.cruise_speed_mps - share * (self.cruise_speed_mps - self.min_speed_mps)

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        """Action ``(2,)`` float32 = (throttle, steer) in [-1, 1] from ``obs["goal"]`` (heading
        frame [m]) and ``obs["state"]`` (forward speed [m/s] at 0, roll and pitch [rad] at
        6 and 7)."""
        gx, gy = (float(v) for v in np.nan_to_num(np.asarray(obs["goal"], dtype=np.float64)))
        state = np.nan_to_num(np.asarray(obs["state"], dtype=np.float64))
        curvature = 2.0 * gy / max(gx * gx + gy * gy, 1e-6)
        wanted = math.atan(self.wheelbase_m * curvature) / self.max_steer_rad
        wanted = min(max(wanted, -1.0), 1.0)
        self._steer += min(max(wanted - self._steer, -self.steer_step), self.steer_step)
        target = self.speed_target_mps(float(state[6]), float(state[7]))
        if gx <= 0:  # goal behind: turn at half speed
            target *= 0.5
        throttle = self.speed_gain * (target - float(state[0]))
        return np.clip(np.array([throttle, self._steer], dtype=np.float32), -1.0, 1.0)
