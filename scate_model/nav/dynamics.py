"""Batched torch vehicle dynamics for the planner, one model per :class:`VehicleSpec`.

The model is a kinematic bicycle with the longitudinal and steering behaviour of
:meth:`scate_gym.world.World.step`, evaluated for ``K`` samples at once in the pytorch_mppi
convention ``dynamics(state (K, nx), action (K, nu)) -> next_state (K, nx)``.

State ``(nx = 5)``, world frame: ``[x_m, y_m, yaw_rad, speed_mps, steer_rad]``: the chassis
origin (centre of the chassis box, as ``info["position_m"]``), its yaw, the forward speed and the
bicycle steering angle actually reached (``info["steer_angle_rad"]``).

Action ``(nu = 2)``: ``[throttle_brake, steer]`` in [-1, 1], exactly the env's action.

How the env maps an action (``World._apply_drive``) and how this model follows it:

- **Steering.** The command is a target angle ``steer * max_steer``; the angle reached moves
  toward it by at most ``steer_rate * dt`` per control period. The model keeps the angle in the
  state and applies the same rate limit.
- **Throttle > 0.** The driven wheels' velocity motors aim at ``top_speed`` with a torque limit of
  ``throttle * drive_torque``: acceleration ``throttle * drive_torque / (mass * wheel_radius)``
  (capped by the driven axles' share of ``tire_friction * g``) minus the resistance
  ``c_drive + c_v |v|``, until ``top_speed``.
- **Throttle < 0, speed > 0.5 m/s.** Brakes: deceleration ``|throttle| * brake_torque / (mass *
  wheel_radius)`` (capped by ``tire_friction * g``) plus ``c_coast`` down to standstill.
- **Throttle < 0, speed <= 0.5 m/s.** Reverses toward ``-reverse_speed``.
- **Throttle = 0.** Coasts against ``c_coast + c_v |v|``.
- **Turns** cost ``CORNERING_DRAG`` times the lateral acceleration ``v^2 tan(steer) / wheelbase``.
- **Yaw.** Kinematic bicycle about the rear reference point ``spec.steer_reference_x_m_rear``
  (rear axle; for the 6x6 the midpoint of its two rear axles): yaw rate
  ``v tan(steer) / wheelbase``, limited to the friction circle ``tire_friction * g / |v|``. The
  chassis origin follows the rear point rigidly.

The resistances and the effective wheelbase are :data:`CALIBRATION` per shipped vehicle: a least
squares fit of ``World.step`` on flat ground (throttle steps 0..1 and coasting below 85 % of top
speed; steady turns at steer 0.7). The simulated tyres lose more than the spec's rolling
resistance alone, and the 6x6's tandem rear axles scrub: it turns like a 4.26 m wheelbase, not
the 3.5 m of its geometry. Other vehicles fall back to ``rolling_resistance_coeff * g`` and the
spec's wheelbase. ``tests/scate_model/test_dynamics.py`` checks the model against the world.

Slopes, lateral slip, understeer and suspension are not modelled (over a 3 s horizon with a
hard turn the world ends up within about 1.5 m, 0.25 rad and 0.8 m/s of the model): the controller
replans every step, and the cost map prices what the terrain does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from scate_gym.vehicle import GRAVITY_MPS2, VehicleSpec, load_vehicle

__all__ = [
    "CALIBRATION",
    "CORNERING_DRAG",
    "NU",
    "NX",
    "Calibration",
    "VehicleDynamics",
    "state_from_info",
]

NX = 5
"""State size: x [m], y [m], yaw [rad], forward speed [m/s], steering angle [rad]."""
NU = 2
"""Action size: throttle/brake, steer, both in [-1, 1]."""
_BRAKE_SPEED_MPS = 0.5
"""Below this forward speed a negative throttle reverses instead of braking (as the world)."""


CORNERING_DRAG = 0.1
"""Longitudinal deceleration per m/s^2 of lateral acceleration (tyre slip in turns) [-]."""


@dataclass(frozen=True)
class Calibration:
    """Fitted longitudinal resistance and turning geometry of one vehicle in the simulator."""

    drive_resist_mps2: float
    """Constant resistance while driving [m/s^2]."""
    coast_resist_mps2: float
    """Constant resistance while coasting or braking [m/s^2]."""
    speed_resist_per_s: float
    """Resistance per m/s of speed [1/s]."""
    wheelbase_m: float
    """Effective bicycle wheelbase [m]."""


CALIBRATION: dict[str, Calibration] = {
    "compact_car": Calibration(0.40, 0.58, 0.130, 2.51),
    "suv": Calibration(0.0, 0.31, 0.114, 2.81),
    "offroad_6x6": Calibration(0.23, 0.48, 0.043, 4.26),
}
"""Per shipped vehicle, fitted against ``World.step`` on flat ground (module docstring)."""


class VehicleDynamics:
    """Kinematic bicycle with the env's speed and steering-rate limits (see module docstring).

    Args:
        vehicle: a :class:`VehicleSpec` or a shipped vehicle name.
        dt_s: integration step = the env's control period [s].
        throttle_rate_per_s: largest rate of change of the throttle command the planner samples
            [1/s] (the env has none; it keeps the plans smooth).
        dtype: tensor dtype of the parameters; states and actions are cast to it.
    """

    nx = NX
    nu = NU

    def __init__(
        self,
        vehicle: VehicleSpec | str,
        dt_s: float = 0.1,
        *,
        throttle_rate_per_s: float = 5.0,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        spec = load_vehicle(vehicle) if isinstance(vehicle, str) else vehicle
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
        if not (math.isfinite(throttle_rate_per_s) and throttle_rate_per_s > 0):
            raise ValueError(f"throttle_rate_per_s must be > 0, got {throttle_rate_per_s!r}")
        self.spec = spec
        self.dt_s = float(dt_s)
        self.dtype = dtype
        g, mu = GRAVITY_MPS2, spec.tire_friction
        mr = spec.mass_kg * spec.wheel_radius_m
        driven_share = len(spec.driven_axles) / len(spec.axles_x_m)
        cal = CALIBRATION.get(spec.name)
        if cal is None:
            rr = spec.rolling_resistance_coeff * g
            cal = Calibration(rr * (1.0 - driven_share), rr, 0.1, spec.wheelbase_m)
        self.calibration = cal
        self.wheelbase_m = cal.wheelbase_m
        """Effective bicycle wheelbase [m]."""
        self.rear_x_m = spec.steer_reference_x_m_rear
        """Chassis-frame x of the rear reference point [m]."""
        self.max_steer_rad = math.radians(spec.max_steer_deg)
        self.steer_rate_radps = math.radians(spec.steer_rate_deg_s)
        self.top_speed_mps = spec.top_speed_mps
        self.reverse_speed_mps = spec.reverse_speed_mps
        self.drive_accel_mps2 = min(spec.drive_torque_nm / mr, mu * g * driven_share)
        """Acceleration at full throttle [m/s^2]."""
        self.brake_accel_mps2 = min(spec.brake_torque_nm / mr, mu * g)
        """Deceleration at full brake [m/s^2]."""
        self.lateral_accel_mps2 = mu * g
        self.throttle_rate_per_s = float(throttle_rate_per_s)
        wheels = np.asarray(spec.wheel_positions_m, dtype=np.float64)[:, :2]
        self.wheel_xy_body = torch.as_tensor(wheels, dtype=dtype)
        """(W, 2) wheel contact points in the chassis frame (x forward, y left) [m], in the
        wheel order of :class:`VehicleSpec`: axle by axle from the front, left before right."""

    @classmethod
    def for_vehicle(cls, vehicle: VehicleSpec | str, **kwargs: Any) -> VehicleDynamics:
        """Same as the constructor (the agents' factory convention)."""
        return cls(vehicle, **kwargs)

    # ------------------------------------------------------------------ bounds
    @property
    def action_min(self) -> torch.Tensor:
        """(nu,) lower action bounds."""
        return torch.full((NU,), -1.0, dtype=self.dtype)

    @property
    def action_max(self) -> torch.Tensor:
        """(nu,) upper action bounds."""
        return torch.full((NU,), 1.0, dtype=self.dtype)

    @property
    def action_rate_max(self) -> torch.Tensor:
        """(nu,) largest |d action / dt| [1/s]: the throttle rate, and the steering rate of the
        spec in normalised units (``steer_rate / max_steer``), so that a planned steering
        command is always reachable by the rate-limited steering of the world."""
        steer = self.steer_rate_radps / self.max_steer_rad
        return torch.tensor([self.throttle_rate_per_s, steer], dtype=self.dtype)

    # ------------------------------------------------------------------ model
    def __call__(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """One control period: ``state (K, nx)``, ``action (K, nu)`` -> ``next state (K, nx)``.

        Actions are clamped to [-1, 1]; leading dimensions other than one ``K`` also work.
        """
        x, y, yaw, v, steer = state.unbind(-1)
        v_new, steer_new = self._speed_steer(v, steer, action[..., 0], action[..., 1])
        yaw_rate, v_mid = self._yaw_rate(v, v_new, steer_new)
        dt, r = self.dt_s, self.rear_x_m
        yaw_new = yaw + yaw_rate * dt
        yaw_mid = yaw + 0.5 * yaw_rate * dt
        rear_x = x + r * torch.cos(yaw) + v_mid * dt * torch.cos(yaw_mid)
        rear_y = y + r * torch.sin(yaw) + v_mid * dt * torch.sin(yaw_mid)
        x_new = rear_x - r * torch.cos(yaw_new)
        y_new = rear_y - r * torch.sin(yaw_new)
        return torch.stack([x_new, y_new, yaw_new, v_new, steer_new], dim=-1)

    def _speed_steer(
        self, v: torch.Tensor, steer: torch.Tensor, throttle: torch.Tensor, command: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Speed [m/s] and steering angle [rad] after one period: they depend on the actions
        and on each other, not on the pose."""
        dt = self.dt_s
        throttle = throttle.clamp(-1.0, 1.0)
        command = command.clamp(-1.0, 1.0)
        # Steering: rate-limited toward the commanded angle.
        step = self.steer_rate_radps * dt
        steer_new = steer + (command * self.max_steer_rad - steer).clamp(-step, step)
        # Longitudinal.
        cal = self.calibration
        sign_v = torch.sign(v)
        drive = (
            throttle * self.drive_accel_mps2
            - sign_v * cal.drive_resist_mps2
            - cal.speed_resist_per_s * v
        )
        v_fwd = (v + drive * dt).clamp_max(self.top_speed_mps)
        v_fwd = torch.where(v > self.top_speed_mps, v, v_fwd)
        braking = (throttle < 0) & (v > _BRAKE_SPEED_MPS)
        brake = throttle * self.brake_accel_mps2 - cal.coast_resist_mps2
        v_brake = (v + (brake - cal.speed_resist_per_s * v) * dt).clamp_min(0.0)
        v_rev = (v + drive * dt).clamp_min(-self.reverse_speed_mps)
        v_rev = torch.where(v < -self.reverse_speed_mps, v, v_rev)
        coast_step = (cal.coast_resist_mps2 + cal.speed_resist_per_s * v.abs()) * dt
        v_coast = v - sign_v * torch.minimum(v.abs(), coast_step)
        v_new = torch.where(
            throttle > 0,
            v_fwd,
            torch.where(braking, v_brake, torch.where(throttle < 0, v_rev, v_coast)),
        )
        # Cornering drag: the tyres' slip in a turn costs speed.
        lateral = (v * v * torch.tan(steer_new).abs() / self.wheelbase_m).clamp_max(
            self.lateral_accel_mps2
        )
        drag = torch.minimum(v_new.abs(), CORNERING_DRAG * lateral * dt)
        return v_new - torch.sign(v_new) * drag, steer_new

    def _yaw_rate(
        self, v: torch.Tensor, v_new: torch.Tensor, steer_new: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Kinematic bicycle about the rear reference point, midpoint integration: the yaw rate
        [rad/s] (limited by the lateral grip) and the mean speed over the period [m/s]."""
        v_mid = 0.5 * (v + v_new)
        yaw_rate = v_mid * torch.tan(steer_new) / self.wheelbase_m
        limit = self.lateral_accel_mps2 / v_mid.abs().clamp_min(0.5)
        return torch.maximum(torch.minimum(yaw_rate, limit), -limit), v_mid

    def wheel_positions(self, states: torch.Tensor) -> torch.Tensor:
        """World (x, y) of every wheel's contact point: ``states (..., nx)`` -> ``(..., W, 2)``
        [m], wheel order of :class:`VehicleSpec` (front axle left, right, then the next axle).

        The contact point is taken below the wheel centre at its static chassis position
        (steering, suspension travel and roll do not move it by more than a few cm)."""
        return self.body_points(states, self.wheel_xy_body)

    def body_points(self, states: torch.Tensor, points_body: torch.Tensor) -> torch.Tensor:
        """World (x, y) of chassis-frame points ``(P, 2)`` for ``states (..., nx)`` ->
        ``(..., P, 2)`` [m]."""
        pts = points_body.to(states.dtype)
        x, y, yaw = states[..., 0:1], states[..., 1:2], states[..., 2:3]
        c, s = torch.cos(yaw), torch.sin(yaw)
        px, py = pts[:, 0], pts[:, 1]
        wx = x + c * px - s * py
        wy = y + s * px + c * py
        return torch.stack([wx, wy], dim=-1)

    def rollout(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """States after each action: ``state (nx,)`` or ``(K, nx)``, ``actions (K, T, nu)`` ->
        ``(K, T, nx)``, the same as ``T`` calls of the model (to float rounding).

        Only speed and steering are stepped one period at a time; the pose is integrated over
        the whole horizon at once (the yaw and the rear reference point are sums of per-period
        increments), so a rollout costs far fewer tensor operations than ``T`` model calls."""
        k, t, _ = actions.shape
        s = state.to(self.dtype).expand(k, NX) if state.dim() == 1 else state.to(self.dtype)
        x0, y0, yaw0, v, steer = s.unbind(-1)
        speeds = torch.empty(k, t + 1, dtype=self.dtype)
        steers = torch.empty(k, t, dtype=self.dtype)
        speeds[:, 0] = v
        acts = actions.to(self.dtype)
        for i in range(t):
            v, steer = self._speed_steer(v, steer, acts[:, i, 0], acts[:, i, 1])
            speeds[:, i + 1] = v
            steers[:, i] = steer
        yaw_rate, v_mid = self._yaw_rate(speeds[:, :-1], speeds[:, 1:], steers)
        dt, r = self.dt_s, self.rear_x_m
        yaw_inc = yaw_rate * dt
        yaw = yaw0[:, None] + torch.cumsum(yaw_inc, dim=1)
        yaw_mid = yaw - 0.5 * yaw_inc
        rear_x = (x0 + r * torch.cos(yaw0))[:, None] + torch.cumsum(
            v_mid * dt * torch.cos(yaw_mid), dim=1
        )
        rear_y = (y0 + r * torch.sin(yaw0))[:, None] + torch.cumsum(
            v_mid * dt * torch.sin(yaw_mid), dim=1
        )
        x = rear_x - r * torch.cos(yaw)
        y = rear_y - r * torch.sin(yaw)
        return torch.stack([x, y, yaw, speeds[:, 1:], steers], dim=-1)


def state_from_info(info: dict[str, Any], dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """The planner state ``(nx,)`` from the env's ``info`` (``position_m``, ``rpy_rad``,
    ``body_velocity_mps``, ``steer_angle_rad``); non-finite entries become 0."""
    pos = np.asarray(info["position_m"], dtype=np.float64)
    yaw = float(np.asarray(info["rpy_rad"])[2])
    speed = float(np.asarray(info["body_velocity_mps"])[0])
    steer = float(info["steer_angle_rad"])
    values = np.nan_to_num(np.array([pos[0], pos[1], yaw, speed, steer]), nan=0.0, posinf=0.0)
    return torch.as_tensor(values, dtype=dtype)
