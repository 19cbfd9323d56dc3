"""Vehicle specifications: one frozen dataclass per vehicle, strictly loaded from TOML.

Frames: the chassis frame has x forward, y left, z up, with its origin at the centre of the
chassis box. Axle positions are x offsets in that frame. At static equilibrium on flat ground the
chassis bottom sits ``ground_clearance_m`` above the ground and every wheel centre
``wheel_radius_m`` above it; the URDF generator places each spring so that this is its rest
position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Literal

from scate_gym.config import from_dict, load_toml
from scate_gym.resources import data_dir

__all__ = ["GRAVITY_MPS2", "VehicleSpec", "load_vehicle", "vehicle_names"]

GRAVITY_MPS2 = 9.81
"""Magnitude of gravity used by every world [m/s^2]."""


@dataclass(frozen=True)
class VehicleSpec:
    """A wheeled vehicle. Units are SI and named in each field.

    Wheel order everywhere (forces, contact points, links) is axle by axle from the front, left
    wheel before right wheel: ``[axle0_left, axle0_right, axle1_left, ...]``.
    """

    name: str
    mass_kg: float
    """Total mass including wheels [kg]."""
    chassis_size_m: tuple[float, float, float]
    """Chassis box (length, width, height) [m]; its bottom is the underbody that can strike."""
    axles_x_m: tuple[float, ...]
    """Axle x positions in the chassis frame, front first [m]."""
    track_m: float
    """Lateral distance between the left and right wheel centres [m]."""
    wheel_radius_m: float
    wheel_width_m: float
    wheel_mass_kg: float
    """Unsprung mass per corner (wheel, hub, knuckle) [kg]."""
    ground_clearance_m: float
    """Chassis bottom above flat ground at static equilibrium [m]."""
    suspension_stiffness_n_per_m: float
    suspension_damping_ns_per_m: float
    suspension_travel_m: tuple[float, float]
    """(compression, extension) travel from the static position [m]; hard stops beyond."""
    steered_axles: tuple[int, ...]
    driven_axles: tuple[int, ...]
    max_steer_deg: float
    """Largest road-wheel angle of the (virtual, bicycle-model) steered axle [deg]."""
    steer_rate_deg_s: float
    """Largest rate of change of the steering angle [deg/s]."""
    drive_torque_nm: float
    """Total drive torque at the wheels at full throttle, split over the driven wheels [N m]."""
    brake_torque_nm: float
    """Total brake torque at full brake, split over all wheels [N m]."""
    top_speed_mps: float
    reverse_speed_mps: float
    tire_friction: float = 1.0
    """Coulomb friction coefficient of the tyre (combined with the ground's by product)."""
    tire_stiffness_n_per_m: float = 250000.0
    """Radial tyre stiffness: the ground contact is a spring-damper, not a rigid constraint
    [N/m]."""
    tire_damping_ns_per_m: float = 1500.0
    """Radial tyre damping [N s/m]."""
    wheel_collision: Literal["cylinder", "sphere"] = "sphere"
    """Collision shape of each tyre against the ground (tyres never touch obstacles: the chassis
    box, as wide as the body, does). ``sphere`` (the tyre's radius) has the tyre's longitudinal
    profile, collides 4-7x faster with the height field than ``cylinder`` and gives smoother
    contact forces (measured: 6x6 on flat ground at 4 m/s, filtered peak 1.24 vs 1.58 x static
    load); ``cylinder`` is the exact tyre shape, which matters on side slopes and ruts."""
    rolling_resistance_coeff: float = 0.04
    """Rolling-resistance coefficient on loose ground: each wheel not driven or braked is held
    back by ``coeff * static wheel load * radius`` [-]."""
    com_height_offset_m: float = 0.0
    """Chassis centre of mass below (negative) or above the box centre [m]."""
    approach_angle_deg: float = 20.0
    """Approach and departure angle [deg]: the body ahead of the front axle and behind the rear
    axle starts ``overhang * tan(angle)`` above the underbody, as bumpers do."""
    chassis_inertia_kgm2: tuple[float, float, float] | None = None
    """Principal chassis inertia (ixx, iyy, izz) [kg m^2]; default: uniform box."""
    lidar_mount_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """LiDAR origin in the chassis frame [m]; default: centre of the roof, 0.1 m above it."""
    color_rgba: tuple[float, float, float, float] = (0.8, 0.3, 0.2, 1.0)

    def __post_init__(self) -> None:
        positive = {
            "mass_kg": self.mass_kg,
            "track_m": self.track_m,
            "wheel_radius_m": self.wheel_radius_m,
            "wheel_width_m": self.wheel_width_m,
            "wheel_mass_kg": self.wheel_mass_kg,
            "ground_clearance_m": self.ground_clearance_m,
            "suspension_stiffness_n_per_m": self.suspension_stiffness_n_per_m,
            "suspension_damping_ns_per_m": self.suspension_damping_ns_per_m,
            "max_steer_deg": self.max_steer_deg,
            "steer_rate_deg_s": self.steer_rate_deg_s,
            "drive_torque_nm": self.drive_torque_nm,
            "brake_torque_nm": self.brake_torque_nm,
            "top_speed_mps": self.top_speed_mps,
            "reverse_speed_mps": self.reverse_speed_mps,
            "tire_friction": self.tire_friction,
            "tire_stiffness_n_per_m": self.tire_stiffness_n_per_m,
            "tire_damping_ns_per_m": self.tire_damping_ns_per_m,
        }
        for key, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be a positive finite number, got {value!r}")
        if any(s <= 0 for s in self.chassis_size_m):
            raise ValueError(f"chassis_size_m must be positive, got {self.chassis_size_m}")
        if len(self.axles_x_m) < 2:
            raise ValueError(f"axles_x_m needs at least 2 axles, got {self.axles_x_m}")
        if list(self.axles_x_m) != sorted(self.axles_x_m, reverse=True):
            raise ValueError(f"axles_x_m must be ordered front to rear, got {self.axles_x_m}")
        for key in ("steered_axles", "driven_axles"):
            idx = getattr(self, key)
            bad = [i for i in idx if not 0 <= i < len(self.axles_x_m)]
            if bad or not idx:
                raise ValueError(
                    f"{key} must be non-empty axle indices in 0..{len(self.axles_x_m) - 1}, "
                    f"got {idx}"
                )
        if any(t <= 0 for t in self.suspension_travel_m):
            raise ValueError(
                f"suspension_travel_m must be positive, got {self.suspension_travel_m}"
            )
        if self.sprung_mass_kg <= 0:
            raise ValueError("wheel_mass_kg * number of wheels must be below mass_kg")

    # ----------------------------------------------------------------------------- derived
    @property
    def num_wheels(self) -> int:
        return 2 * len(self.axles_x_m)

    @property
    def sprung_mass_kg(self) -> float:
        """Chassis mass carried by the springs [kg]."""
        return self.mass_kg - self.num_wheels * self.wheel_mass_kg

    @property
    def sprung_inertia_kgm2(self) -> tuple[float, float, float]:
        """The chassis link's principal inertia (ixx roll, iyy pitch, izz yaw) about its centre
        of mass [kg m^2]: ``chassis_inertia_kgm2``, or a uniform box of the sprung mass and the
        chassis size (what the URDF gets)."""
        if self.chassis_inertia_kgm2 is not None:
            return tuple(float(i) for i in self.chassis_inertia_kgm2)
        m, (x, y, z) = self.sprung_mass_kg, self.chassis_size_m
        return (m * (y * y + z * z) / 12.0, m * (x * x + z * z) / 12.0, m * (x * x + y * y) / 12.0)

    @property
    def chassis_center_height_m(self) -> float:
        """Height of the chassis box centre above flat ground at rest [m]."""
        return self.ground_clearance_m + 0.5 * self.chassis_size_m[2]

    @property
    def com_x_m(self) -> float:
        """Chassis centre-of-mass x in the chassis frame: the axle centroid, so static loads are
        equal on every wheel [m]."""
        return sum(self.axles_x_m) / len(self.axles_x_m)

    @cached_property
    def wheel_positions_m(self) -> tuple[tuple[float, float, float], ...]:
        """Static wheel centres in the chassis frame, in wheel order, shape (n_wheels, 3) [m]."""
        z = self.wheel_radius_m - self.chassis_center_height_m
        half = 0.5 * self.track_m
        return tuple((x, side * half, z) for x in self.axles_x_m for side in (1.0, -1.0))

    @property
    def wheel_names(self) -> tuple[str, ...]:
        return tuple(f"axle{a}_{s}" for a in range(len(self.axles_x_m)) for s in ("left", "right"))

    @property
    def static_wheel_load_n(self) -> float:
        """Vertical load per wheel at rest on flat ground [N]."""
        return self.mass_kg * GRAVITY_MPS2 / self.num_wheels

    @property
    def rolling_resistance_nm(self) -> float:
        """Rolling-resistance torque per wheel [N m]."""
        return self.rolling_resistance_coeff * self.static_wheel_load_n * self.wheel_radius_m

    @property
    def spring_preload_n(self) -> float:
        """Spring force at the static position: the sprung weight per corner [N]."""
        return self.sprung_mass_kg * GRAVITY_MPS2 / self.num_wheels

    @property
    def cg_height_m(self) -> float:
        """Whole-vehicle centre of mass above flat ground at rest [m]."""
        chassis = self.sprung_mass_kg * (self.chassis_center_height_m + self.com_height_offset_m)
        wheels = self.num_wheels * self.wheel_mass_kg * self.wheel_radius_m
        return (chassis + wheels) / self.mass_kg

    @property
    def static_tipping_angle_deg(self) -> float:
        """Side-slope angle at which the centre of mass leaves the wheel track [deg]."""
        return math.degrees(math.atan2(0.5 * self.track_m, self.cg_height_m))

    @cached_property
    def chassis_collision_boxes_m(self) -> tuple[tuple[tuple[float, float, float], ...], ...]:
        """Collision boxes of the chassis as ((centre x, y, z), (size x, y, z)) in the chassis
        frame [m]: the underbody between the axles at the ground clearance, and the body above
        it over the full length, raised by the approach/departure lift."""
        length, width, height = self.chassis_size_m
        front_over = 0.5 * length - self.axles_x_m[0]
        rear_over = 0.5 * length + self.axles_x_m[-1]
        slope = math.tan(math.radians(self.approach_angle_deg))
        lift = min(max(front_over, rear_over, 0.0) * slope, 0.5 * height)
        bottom = -0.5 * height
        x_front, x_rear = self.axles_x_m[0], self.axles_x_m[-1]
        under = (
            (0.5 * (x_front + x_rear), 0.0, bottom + 0.5 * lift),
            (x_front - x_rear, width, lift),
        )
        body = ((0.0, 0.0, bottom + lift + 0.5 * (height - lift)), (length, width, height - lift))
        return (under, body) if lift > 1e-6 else (body,)

    @property
    def wheelbase_m(self) -> float:
        """Distance from the front steered axle to the centroid of the non-steered axles [m]."""
        return self.steer_reference_x_m_front - self.steer_reference_x_m_rear

    @property
    def steer_reference_x_m_front(self) -> float:
        return self.axles_x_m[min(self.steered_axles)]

    @property
    def steer_reference_x_m_rear(self) -> float:
        rear = [x for i, x in enumerate(self.axles_x_m) if i not in self.steered_axles]
        return sum(rear) / len(rear) if rear else self.axles_x_m[-1]

    @property
    def resolved_lidar_mount_m(self) -> tuple[float, float, float]:
        """LiDAR origin in the chassis frame [m] (roof centre + 0.1 m when not given)."""
        if self.lidar_mount_m != (0.0, 0.0, 0.0):
            return self.lidar_mount_m
        return (0.0, 0.0, 0.5 * self.chassis_size_m[2] + 0.1)


def vehicle_names() -> list[str]:
    """Names of the shipped vehicle specs (``vehicles/*.toml``)."""
    return sorted(p.stem for p in data_dir("vehicles").glob("*.toml"))


def load_vehicle(name_or_path: str | Path) -> VehicleSpec:
    """Load a vehicle spec by shipped name (``"suv"``) or by path to a TOML file.

    Raises:
        ValueError: unknown name (lists the valid ones), malformed TOML, unknown or mistyped key.
    """
    path = Path(name_or_path)
    if path.suffix != ".toml":
        names = vehicle_names()
        if str(name_or_path) not in names:
            raise ValueError(f"unknown vehicle {str(name_or_path)!r}; valid vehicles are {names}")
        path = data_dir("vehicles") / f"{name_or_path}.toml"
    elif not path.is_file():
        raise ValueError(f"vehicle file {path} does not exist")
    return from_dict(VehicleSpec, load_toml(path), where=str(path))
