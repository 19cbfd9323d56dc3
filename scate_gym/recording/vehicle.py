"""The vehicle and its sensors in a recording: chassis pose, wheels (suspension travel and
steer angle), LiDAR points, wheel contacts, the time-series plots and the event log.

Each function builds what one step logs from the env's ``info`` (names and units of
:class:`~scate_gym.env.OffRoadEnv`); :class:`~scate_gym.recording.EpisodeRecorder` logs it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from scate_gym.recording.colors import FORCE_RAMP, ramp
from scate_gym.recording.config import RecorderConfig
from scate_gym.rotation import matrix_from_quat, quat_mul
from scate_gym.semantics import SemanticClass
from scate_gym.vehicle import VehicleSpec

__all__ = [
    "LoggedScan",
    "WheelGeometry",
    "contact_points",
    "events",
    "lidar_points",
    "plot_scalars",
    "vehicle_static",
    "wheel_cylinders",
]

_AXLE_TO_Y = np.array([math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)])
"""Turns a Rerun cylinder's axis (+z) onto the wheel axle (+y)."""


def vehicle_static(rr: ModuleType, vehicle: VehicleSpec) -> list[tuple[str, tuple[Any, ...]]]:
    """The static entities of the vehicle in logging order: ``world/vehicle/chassis`` (the
    chassis collision boxes, chassis frame [m]) and the series names of
    ``plots/wheel_force_n/{mean,peak}`` (one per wheel, VehicleSpec wheel order)."""
    boxes = vehicle.chassis_collision_boxes_m
    chassis = rr.Boxes3D(
        centers=[c for c, _ in boxes],
        sizes=[s for _, s in boxes],
        colors=[tuple(round(255 * v) for v in vehicle.color_rgba)] * len(boxes),
        fill_mode=rr.components.FillMode.Solid,
    )
    entities: list[tuple[str, tuple[Any, ...]]] = [("world/vehicle/chassis", (chassis,))]
    for kind in ("mean", "peak"):
        names = rr.SeriesLines(names=[f"{w} {kind}" for w in vehicle.wheel_names])
        entities.append((f"plots/wheel_force_n/{kind}", (names,)))
    return entities


@dataclass(frozen=True)
class WheelGeometry:
    """The wheel layout that the per-step wheel cylinders start from (chassis frame [m])."""

    centers_m: np.ndarray
    """``(W, 3)`` wheel centres at zero suspension travel."""
    steered: np.ndarray
    """``(W,)`` bool: the wheel is on a steered axle."""
    steer_lever_m: np.ndarray
    """``(W,)`` x distance from the rear steering reference to the wheel [m]."""

    @classmethod
    def of(cls, vehicle: VehicleSpec) -> WheelGeometry:
        centers = np.asarray(vehicle.wheel_positions_m, dtype=np.float64)
        steered = np.array([(i // 2) in vehicle.steered_axles for i in range(vehicle.num_wheels)])
        return cls(centers, steered, centers[:, 0] - vehicle.steer_reference_x_m_rear)


def wheel_cylinders(
    rr: ModuleType, vehicle: VehicleSpec, geometry: WheelGeometry, info: Mapping[str, Any]
) -> Any:
    """``world/vehicle/wheels`` (chassis frame): each wheel moved by ``suspension_position_m``
    and turned by the Ackermann angle of ``steer_angle_rad`` [rad] when steered."""
    centers = geometry.centers_m.copy()
    susp = info.get("suspension_position_m")
    if susp is not None:
        centers[:, 2] -= np.asarray(susp, dtype=np.float64)  # joint axis points down
    tan_d = math.tan(float(info.get("steer_angle_rad", 0.0)))
    angles = np.where(
        geometry.steered,
        np.arctan2(geometry.steer_lever_m * tan_d, vehicle.wheelbase_m - centers[:, 1] * tan_d),
        0.0,
    )
    steer_q = np.stack(
        [np.zeros_like(angles), np.zeros_like(angles), np.sin(angles / 2), np.cos(angles / 2)],
        axis=-1,
    )
    quats = quat_mul(steer_q, np.broadcast_to(_AXLE_TO_Y, steer_q.shape))
    n = vehicle.num_wheels
    return rr.Cylinders3D(
        centers=centers,
        quaternions=[rr.Quaternion(xyzw=q) for q in quats],
        radii=[vehicle.wheel_radius_m] * n,
        lengths=[vehicle.wheel_width_m] * n,
        colors=[(40, 40, 40)] * n,
        fill_mode=rr.components.FillMode.Solid,
    )


@dataclass(frozen=True)
class LoggedScan:
    """The LiDAR points logged at the current step, for the prediction colours."""

    num_rows: int
    """Rows of ``obs["points"]``."""
    num_valid: int
    """Valid rows (``obs["mask"]``)."""
    rows: np.ndarray
    """``(M,)`` indices of the logged rows into ``obs["points"]``."""
    stride: int
    """Every ``stride``-th valid row was logged."""
    xyz: np.ndarray
    """``(M, 3)`` float32 world-frame positions of the logged points [m]."""


def lidar_points(
    rr: ModuleType,
    config: RecorderConfig,
    obs: Mapping[str, np.ndarray],
    info: Mapping[str, Any],
    position: np.ndarray,
    quat: np.ndarray,
) -> tuple[Any, LoggedScan]:
    """``world/lidar/semantic``: at most ``config.lidar_max_points`` valid points of
    ``obs["points"]`` in the world frame, with the class ids of ``info["lidar_semantic"]``.

    World positions come from ``info["lidar_points_world"]`` when present, else from the ego
    (chassis) frame points, the chassis ``position`` ``(3,)`` [m] and xyzw ``quat`` ``(4,)``.
    """
    points = np.asarray(obs["points"])
    mask = np.asarray(obs["mask"], dtype=bool) if "mask" in obs else np.ones(len(points), bool)
    valid = np.flatnonzero(mask)
    stride = 1
    if config.lidar_max_points is not None and len(valid) > config.lidar_max_points:
        stride = math.ceil(len(valid) / config.lidar_max_points)
    rows = valid[::stride]
    world = info.get("lidar_points_world")
    if world is not None:
        xyz = np.asarray(world)[rows].astype(np.float32)
    else:  # ego (chassis) frame to world
        xyz = (points[rows] @ matrix_from_quat(quat).T + position).astype(np.float32)
    semantic = info.get("lidar_semantic")
    class_ids = None if semantic is None else np.asarray(semantic)[rows].astype(np.uint16)
    archetype = rr.Points3D(xyz, class_ids=class_ids, radii=[config.lidar_point_radius_m])
    return archetype, LoggedScan(len(points), len(valid), rows, stride, xyz)


def contact_points(rr: ModuleType, vehicle: VehicleSpec, info: Mapping[str, Any]) -> Any | None:
    """``world/contacts``: the wheels' contact points in the world frame, coloured and sized by
    vertical force relative to the static wheel load; ``None`` without
    ``info["wheel_contact_point_m"]``."""
    points = info.get("wheel_contact_point_m")
    if points is None:
        return None
    force = np.asarray(info["wheel_force_mean_n"], dtype=np.float64)
    touching = np.asarray(info.get("wheel_in_contact", force > 0), dtype=bool)
    ratio = force[touching] / vehicle.static_wheel_load_n
    return rr.Points3D(
        np.asarray(points)[touching],
        colors=ramp(ratio, FORCE_RAMP),
        radii=0.05 + 0.1 * np.clip(ratio, 0.0, 3.0),
        labels=[f"{f:.0f} N" for f in force[touching]],
    )


def plot_scalars(info: Mapping[str, Any], reward: float | None) -> list[tuple[str, Any]]:
    """``(path, value)`` of the ``plots/vehicle``, ``plots/goal``, ``plots/wheel_force_n`` and
    ``plots/reward`` series of one step (a value is a float or a per-wheel ``(W,)`` array)."""
    roll, pitch = (math.degrees(float(v)) for v in np.asarray(info["rpy_rad"])[:2])
    scalars: list[tuple[str, Any]] = [
        ("plots/vehicle/speed_mps", info.get("speed_mps", 0.0)),
        ("plots/vehicle/roll_deg", roll),
        ("plots/vehicle/pitch_deg", pitch),
    ]
    if "distance_to_goal_m" in info:
        scalars.append(("plots/goal/distance_m", info["distance_to_goal_m"]))
    scalars.append(("plots/wheel_force_n/mean", info["wheel_force_mean_n"]))
    scalars.append(("plots/wheel_force_n/peak", info["wheel_force_peak_n"]))
    if reward is not None:
        scalars.append(("plots/reward/total", reward))
    for term, value in info.get("reward_terms", {}).items():
        scalars.append((f"plots/reward/{term}", value))
    return scalars


def events(info: Mapping[str, Any]) -> list[tuple[str, str]]:
    """``(text, level)`` of the ``events`` log lines of one step: chassis strikes, obstacle
    collisions (with the obstacle's class) and the outcome once the episode ends."""
    lines: list[tuple[str, str]] = []
    if info.get("chassis_strike"):
        lines.append(("chassis strike", "WARN"))
    if info.get("obstacle_collision"):
        cls = int(info.get("collision_class", -1))
        name = SemanticClass(cls).name.lower() if cls >= 0 else "unknown"
        lines.append((f"obstacle collision ({name})", "WARN"))
    outcome = info.get("outcome", "running")
    if outcome != "running":
        lines.append((f"outcome: {outcome}", "INFO" if outcome == "success" else "WARN"))
    return lines
