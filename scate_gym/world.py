"""The PyBullet world: one DIRECT client holding a terrain, its obstacles and one vehicle.

Frames: world frame z up, x/y as the terrain grid. The vehicle body frame is the chassis frame of
:mod:`scate_gym.vehicle` (x forward, y left, z up, origin at the chassis box centre).

Physics runs at ``physics_hz`` (240 Hz); :meth:`World.step` advances one control period
(``physics_hz / control_hz`` sub-steps). Each wheel has its own spring-damper suspension, applied
as a prismatic-joint force at every sub-step: ``F = preload - k q - c dq/dt`` (``q`` positive in
extension), with hard stops at the travel limits.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pybullet as p
from pybullet_utils.bullet_client import BulletClient

from scate_gym.config import Bound, at_least, check_bounds, non_negative, positive
from scate_gym.rotation import quat_from_matrix
from scate_gym.semantics import NO_HIT
from scate_gym.terrain import Obstacle, Pose2D, Terrain
from scate_gym.urdf import LINKS_PER_WHEEL, vehicle_urdf
from scate_gym.vehicle import GRAVITY_MPS2, VehicleSpec

__all__ = ["MAX_RATE_RADPS", "MAX_SPEED_MPS", "VehicleState", "World", "WorldConfig", "end_event"]

# Collision groups. Tyres touch only the ground; the chassis box (the body's full width) touches
# ground and obstacles. The vehicle's own LiDAR casts with ENV_GROUP and never sees the vehicle.
TERRAIN_GROUP = 0b0001
OBSTACLE_GROUP = 0b0010
CHASSIS_GROUP = 0b0100
TYRE_GROUP = 0b1000
ENV_GROUP = TERRAIN_GROUP | OBSTACLE_GROUP
RAY_QUERY_GROUP = 0b0001  # Bullet's DefaultFilter: ray queries carry it, targets must accept it
_LINKS_PER_BODY = 120  # PyBullet multibodies hold at most 127 links


@dataclass(frozen=True)
class WorldConfig:
    """Simulation rates and start-up behaviour."""

    physics_hz: int = 240
    """Physics sub-step rate [Hz]."""
    control_hz: int = 10
    """Control rate: one :meth:`World.step` per control period [Hz]."""
    settle_s: float = 1.0
    """Time the vehicle settles on its springs, brakes on, after being placed [s]."""
    solver_iterations: int = 50
    wheel_force_filter_hz: float = 20.0
    """Cut-off of the first-order low-pass filter on the per-sub-step wheel contact force from
    which ``wheel_force_peak_n`` is taken [Hz] (a force transducer's anti-aliasing filter).
    Bullet's rolling contacts carry sub-step noise of about 20 % of the static load at 4 m/s on
    flat ground; the filter keeps bump impacts (a few Hz) and drops that noise. The period
    mean ``wheel_force_mean_n`` is unfiltered."""

    BOUNDS: ClassVar[dict[str, Bound]] = {
        "physics_hz": at_least(1),
        "control_hz": at_least(1),
        "settle_s": non_negative(),
        "solver_iterations": at_least(1),
        "wheel_force_filter_hz": positive(),
    }
    """Accepted values of each numeric field (:func:`scate_gym.config.check_bounds`)."""

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)
        if self.physics_hz % self.control_hz:
            raise ValueError(
                f"physics_hz ({self.physics_hz}) must be a positive multiple of control_hz "
                f"({self.control_hz})"
            )


@dataclass(frozen=True, eq=False)
class VehicleState:
    """What the vehicle's sensors and the simulator report after one control period.

    Arrays of per-wheel quantities have shape ``(n_wheels,)`` or ``(n_wheels, 3)``, in the wheel
    order of :class:`~scate_gym.vehicle.VehicleSpec`. World-frame unless named ``body``.
    """

    time_s: float
    position_m: np.ndarray
    """(3,) chassis frame origin in the world [m]."""
    orientation_xyzw: np.ndarray
    """(4,) chassis orientation quaternion."""
    rpy_rad: np.ndarray
    """(3,) roll, pitch, yaw (intrinsic z-y-x) [rad]."""
    rpy_rate_radps: np.ndarray
    """(3,) time derivatives of roll, pitch, yaw [rad/s]."""
    linear_velocity_mps: np.ndarray
    """(3,) world frame [m/s]."""
    angular_velocity_radps: np.ndarray
    """(3,) world frame [rad/s]."""
    body_velocity_mps: np.ndarray
    """(3,) linear velocity in the body frame: forward, left, up [m/s]."""
    body_angular_velocity_radps: np.ndarray
    """(3,) angular velocity in the body frame [rad/s]."""
    imu_accel_mps2: np.ndarray
    """(3,) specific force in the body frame, mean over the period (reads +g up at rest) [m/s^2]."""
    imu_accel_peak_z_mps2: float
    """Largest |body z specific force - g| over the sub-steps of the period [m/s^2]."""
    wheel_force_mean_n: np.ndarray
    """(n_wheels,) vertical (world z) ground contact force per wheel, mean over the period [N]."""
    wheel_force_peak_n: np.ndarray
    """(n_wheels,) largest sub-step vertical contact force per wheel over the period [N]."""
    wheel_contact_point_m: np.ndarray
    """(n_wheels, 3) force-weighted contact point on the ground; below the wheel centre when the
    wheel did not touch the ground in the period [m]."""
    wheel_in_contact: np.ndarray
    """(n_wheels,) bool: the wheel touched the ground during the period."""
    suspension_position_m: np.ndarray
    """(n_wheels,) suspension joint position, positive in extension from static [m]."""
    steer_angle_rad: float
    """Bicycle-model steering angle reached [rad]."""
    chassis_strike: bool
    """The chassis underbody touched the terrain during the period (bottoming out)."""
    obstacle_collision: bool
    """Some part of the vehicle touched an obstacle during the period."""
    collision_class: int
    """Semantic class of the obstacle touched, or ``NO_HIT`` (-1)."""

    @property
    def speed_mps(self) -> float:
        """Forward speed in the body frame [m/s]."""
        return float(self.body_velocity_mps[0])

    def is_finite(self) -> bool:
        """Every reported number is finite."""
        arrays = (
            self.position_m,
            self.orientation_xyzw,
            self.linear_velocity_mps,
            self.angular_velocity_radps,
            self.imu_accel_mps2,
            self.wheel_force_mean_n,
            self.wheel_force_peak_n,
            self.wheel_contact_point_m,
        )
        return all(np.isfinite(a).all() for a in arrays)


MAX_SPEED_MPS = 60.0
"""A state moving faster than this has diverged [m/s]."""
MAX_RATE_RADPS = 60.0
"""A state spinning faster than this has diverged [rad/s]."""


def end_event(
    state: VehicleState,
    terrain: Terrain,
    *,
    rollover_tilt_deg: float = 70.0,
    bounds_margin_m: float = 1.0,
) -> str | None:
    """Why the vehicle cannot go on from ``state``, or ``None``, checked in this order:

    ``physics_diverged`` (a non-finite or exploding state), ``collision`` (an obstacle touched),
    ``rollover`` (chassis z more than ``rollover_tilt_deg`` from world z), ``out_of_bounds``
    (within ``bounds_margin_m`` of the map edge, or 2 m below its lowest point).
    """
    if (
        not state.is_finite()
        or float(np.linalg.norm(state.linear_velocity_mps)) >= MAX_SPEED_MPS
        or float(np.linalg.norm(state.angular_velocity_radps)) >= MAX_RATE_RADPS
    ):
        return "physics_diverged"
    if state.obstacle_collision:
        return "collision"
    qx, qy = state.orientation_xyzw[0], state.orientation_xyzw[1]
    up_z = 1.0 - 2.0 * (qx * qx + qy * qy)  # world z of the chassis z axis
    if up_z < math.cos(math.radians(rollover_tilt_deg)):
        return "rollover"
    x, y, z = state.position_m
    if not bool(terrain.in_bounds(x, y, bounds_margin_m)) or z < terrain.min_height_m - 2.0:
        return "out_of_bounds"
    return None


def _ellipsoid_vertices(a: float, b: float, c: float, n_lat: int = 10, n_lon: int = 20) -> list:
    verts = []
    for i in range(n_lat + 1):
        theta = math.pi * i / n_lat
        for j in range(n_lon if 0 < i < n_lat else 1):
            phi = 2 * math.pi * j / n_lon
            verts.append(
                [
                    a * math.sin(theta) * math.cos(phi),
                    b * math.sin(theta) * math.sin(phi),
                    c * math.cos(theta),
                ]
            )
    return verts


_HULL_ROWS: list[list[float]] = [[0.0, 0.0, 0.0] for _ in _ellipsoid_vertices(1.0, 1.0, 1.0)]
"""The vertex rows handed to ``createCollisionShape`` for every ellipsoid, refilled in place.
PyBullet's ``createCollisionShape(GEOM_MESH, vertices=...)`` keeps a reference to the list and
to each row it is given and never releases them, so a fresh list per obstacle would never be
freed (about 30 kB per ellipsoid, every world build); reusing these rows pins only them."""
_HULL_LOCK = threading.Lock()


class World:
    """A terrain, its obstacles and one vehicle in their own PyBullet DIRECT client.

    Args:
        terrain: the ground and obstacles.
        vehicle: the vehicle spec; the URDF is generated from it.
        config: rates.
    """

    def __init__(
        self, terrain: Terrain, vehicle: VehicleSpec, config: WorldConfig | None = None
    ) -> None:
        self.terrain = terrain
        self.spec = vehicle
        self.config = config or WorldConfig()
        with _native_stdout_silenced():  # PyBullet's C code prints "argv[0]=" on connect
            self.client = BulletClient(connection_mode=p.DIRECT)
        self._closed = False
        self.substeps = self.config.physics_hz // self.config.control_hz
        self.dt_s = 1.0 / self.config.physics_hz
        c = self.client
        c.setPhysicsEngineParameter(
            fixedTimeStep=self.dt_s,
            numSolverIterations=self.config.solver_iterations,
            deterministicOverlappingPairs=1,
        )
        c.setGravity(0.0, 0.0, -GRAVITY_MPS2)
        # The height field goes in last: after every body creation a DIRECT client fetches the
        # serialised world, which costs ~17 ms per body once a large height field is in it.
        self.obstacle_bodies = self._build_obstacles(terrain.obstacles)
        self.obstacle_class_lut = np.full(
            (self._max_body_id() + 2, _LINKS_PER_BODY), NO_HIT, np.int8
        )
        """(bodies, links) semantic class of obstacle ``[body, link]``; ``NO_HIT`` elsewhere."""
        for i, ob in enumerate(terrain.obstacles):
            body, link = self.obstacle_bodies[i // _LINKS_PER_BODY], i % _LINKS_PER_BODY
            self.obstacle_class_lut[body, link] = ob.semantic_class
        self.vehicle_body = self._build_vehicle(vehicle)
        self.terrain_body = self._build_terrain(terrain)
        # Static obstacles never need contacts with the static ground. (Group masks do not keep
        # fixed multibody links apart from the height field; explicit pair filters do.)
        for i in range(len(terrain.obstacles)):
            body, link = self.obstacle_bodies[i // _LINKS_PER_BODY], i % _LINKS_PER_BODY
            self.client.setCollisionFilterPair(body, self.terrain_body, link, -1, 0)
        # Obstacle footprints for tyre overlap: tyres collide with the ground only, so a wheel
        # driving into a low rock or a bush is found geometrically.
        obs = terrain.obstacles
        self._obstacle_xy = np.array([ob.position_m[:2] for ob in obs]).reshape(-1, 2)
        self._obstacle_reach = np.array([ob.footprint_radius_m for ob in obs])
        self._obstacle_reach += 0.5 * vehicle.wheel_width_m
        half_height = np.array(
            [0.5 * ob.size_m[2] if ob.kind == "cylinder" else ob.size_m[2] for ob in obs]
        )
        centre_z = np.array([ob.position_m[2] for ob in obs])
        self._obstacle_top = centre_z + half_height
        self._obstacle_bottom = centre_z - half_height - 2.0 * vehicle.wheel_radius_m
        self._obstacle_classes = np.array([ob.semantic_class for ob in obs], dtype=np.int64)
        self.time_s = 0.0
        self._steer = 0.0
        self._state: VehicleState | None = None
        rc = 1.0 / (2.0 * math.pi * self.config.wheel_force_filter_hz)
        self._force_alpha = self.dt_s / (rc + self.dt_s)
        self._force_filtered = np.full(vehicle.num_wheels, vehicle.static_wheel_load_n)

    # ------------------------------------------------------------------ construction
    def _build_terrain(self, terrain: Terrain) -> int:
        c = self.client
        h = np.asarray(terrain.heights_m, dtype=np.float64)
        ny, nx = h.shape
        shape = c.createCollisionShape(
            p.GEOM_HEIGHTFIELD,
            meshScale=[terrain.cell_size_m, terrain.cell_size_m, 1.0],
            heightfieldData=h.ravel().tolist(),
            numHeightfieldRows=nx,
            numHeightfieldColumns=ny,
        )
        # Bullet centres the height field on its bounding box.
        centre = [
            terrain.x_min_m + 0.5 * (nx - 1) * terrain.cell_size_m,
            terrain.y_min_m + 0.5 * (ny - 1) * terrain.cell_size_m,
            0.5 * (float(h.min()) + float(h.max())),
        ]
        body = c.createMultiBody(0, shape, -1, centre, [0, 0, 0, 1])
        c.changeDynamics(body, -1, lateralFriction=terrain.friction, restitution=0.0)
        c.setCollisionFilterGroupMask(
            body, -1, TERRAIN_GROUP, CHASSIS_GROUP | TYRE_GROUP | RAY_QUERY_GROUP
        )
        return body

    def _obstacle_shape(self, ob: Obstacle) -> int:
        c = self.client
        sx, sy, sz = ob.size_m
        if ob.kind == "cylinder":
            return c.createCollisionShape(p.GEOM_CYLINDER, radius=sx, height=sz)
        if ob.kind == "sphere":
            return c.createCollisionShape(p.GEOM_SPHERE, radius=sx)
        if ob.kind == "box":
            return c.createCollisionShape(p.GEOM_BOX, halfExtents=[sx, sy, sz])
        if ob.kind == "ellipsoid":
            verts = _ellipsoid_vertices(sx, sy, sz)
            with _HULL_LOCK:
                for row, vertex in zip(_HULL_ROWS, verts, strict=True):
                    row[:] = vertex
                return c.createCollisionShape(p.GEOM_MESH, vertices=_HULL_ROWS)
        raise ValueError(  # pragma: no cover - Obstacle's type admits only these
            f"unknown obstacle kind {ob.kind!r}; valid kinds are cylinder, sphere, box, ellipsoid"
        )

    def _build_obstacles(self, obstacles: tuple[Obstacle, ...]) -> list[int]:
        """Static multibodies whose fixed links are the obstacles, ``_LINKS_PER_BODY`` a body
        (one body per obstacle would cost a world serialisation each)."""
        c = self.client
        bodies = []
        for lo in range(0, len(obstacles), _LINKS_PER_BODY):
            chunk = obstacles[lo : lo + _LINKS_PER_BODY]
            n = len(chunk)
            body = c.createMultiBody(
                0,
                -1,
                -1,
                [0, 0, 0],
                [0, 0, 0, 1],
                linkMasses=[0.0] * n,
                linkCollisionShapeIndices=[self._obstacle_shape(ob) for ob in chunk],
                linkVisualShapeIndices=[-1] * n,
                linkPositions=[list(ob.position_m) for ob in chunk],
                linkOrientations=[
                    [0.0, 0.0, math.sin(0.5 * ob.yaw_rad), math.cos(0.5 * ob.yaw_rad)]
                    for ob in chunk
                ],
                linkInertialFramePositions=[[0.0, 0.0, 0.0]] * n,
                linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * n,
                linkParentIndices=[0] * n,
                linkJointTypes=[p.JOINT_FIXED] * n,
                linkJointAxis=[[0.0, 0.0, 1.0]] * n,
            )
            for link in range(n):
                c.changeDynamics(body, link, lateralFriction=0.8, restitution=0.0)
                c.setCollisionFilterGroupMask(
                    body, link, OBSTACLE_GROUP, CHASSIS_GROUP | RAY_QUERY_GROUP
                )
            bodies.append(body)
        return bodies

    def _max_body_id(self) -> int:
        return max(self.obstacle_bodies, default=0)

    def _build_vehicle(self, spec: VehicleSpec) -> int:
        c = self.client
        fd, path = tempfile.mkstemp(suffix=".urdf", prefix=f"scate_{spec.name}_")
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(vehicle_urdf(spec))
            body = c.loadURDF(
                path,
                [0, 0, spec.chassis_center_height_m],
                flags=p.URDF_USE_INERTIA_FROM_FILE,
            )
        finally:
            os.unlink(path)
        n = spec.num_wheels
        self.suspension_joints = [LINKS_PER_WHEEL * i for i in range(n)]
        self.steer_joints = [
            LINKS_PER_WHEEL * i + 1 for i in range(n) if (i // 2) in spec.steered_axles
        ]
        self.wheel_links = [LINKS_PER_WHEEL * i + 2 for i in range(n)]
        self._wheel_of_link = {link: i for i, link in enumerate(self.wheel_links)}
        names = [c.getJointInfo(body, j)[1].decode() for j in range(c.getNumJoints(body))]
        expected = [
            f"{w}_{part}" for w in spec.wheel_names for part in ("suspension", "steer", "spin")
        ]
        if names != expected:  # pragma: no cover - guards the URDF generator's layout
            raise RuntimeError(f"unexpected joint layout {names}")
        # Suspension: no motor, forces applied explicitly every sub-step.
        c.setJointMotorControlArray(
            body, self.suspension_joints, p.VELOCITY_CONTROL, forces=[0.0] * n
        )
        c.setCollisionFilterGroupMask(body, -1, CHASSIS_GROUP, ENV_GROUP)
        for link in range(c.getNumJoints(body)):
            if link in self._wheel_of_link:
                c.setCollisionFilterGroupMask(body, link, TYRE_GROUP, TERRAIN_GROUP)
            else:
                c.setCollisionFilterGroupMask(body, link, 0, 0)
        for link in self.wheel_links:
            c.changeDynamics(
                body,
                link,
                lateralFriction=spec.tire_friction,
                rollingFriction=0.0,
                spinningFriction=0.0,
                restitution=0.0,
                contactStiffness=spec.tire_stiffness_n_per_m,
                contactDamping=spec.tire_damping_ns_per_m,
            )
        c.changeDynamics(body, -1, lateralFriction=0.6, linearDamping=0.0, angularDamping=0.0)
        # Steered axle geometry for Ackermann angles.
        self._steer_geometry = [
            spec.wheel_positions_m[j // LINKS_PER_WHEEL][:2] for j in self.steer_joints
        ]
        return body

    # ------------------------------------------------------------------ control
    def reset_vehicle(self, pose: Pose2D) -> VehicleState:
        """Place the vehicle at ``pose`` on the ground, at rest, and let it settle on its springs.

        The chassis is tilted to the plane through the terrain under its wheels.
        """
        c, spec, body = self.client, self.spec, self.vehicle_body
        cy, sy = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
        wheels = np.array(spec.wheel_positions_m)
        wx = pose.x_m + cy * wheels[:, 0] - sy * wheels[:, 1]
        wy = pose.y_m + sy * wheels[:, 0] + cy * wheels[:, 1]
        wz = self.terrain.height_at(wx, wy)
        # Least-squares plane z = a x + b y + d through the wheel footprints.
        design = np.column_stack([wx - pose.x_m, wy - pose.y_m, np.ones_like(wx)])
        (a, b, d), *_ = np.linalg.lstsq(design, wz, rcond=None)
        normal = np.array([-a, -b, 1.0]) / math.sqrt(a * a + b * b + 1.0)
        fwd = np.array([cy, sy, a * cy + b * sy])
        fwd /= np.linalg.norm(fwd)
        left = np.cross(normal, fwd)
        rot = np.column_stack([fwd, left, normal])
        quat = quat_from_matrix(rot)
        base = np.array([pose.x_m, pose.y_m, d]) + normal * (spec.chassis_center_height_m + 0.005)
        c.resetBasePositionAndOrientation(body, base.tolist(), quat)
        c.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])
        for j in range(c.getNumJoints(body)):
            c.resetJointState(body, j, 0.0, 0.0)
        self._steer = 0.0
        self.time_s = 0.0
        self._force_filtered = np.full(spec.num_wheels, spec.static_wheel_load_n)
        settle_periods = round(self.config.settle_s * self.config.control_hz)
        state = self._advance(throttle=-1.0, steer=0.0, brake_only=True)
        for _ in range(settle_periods - 1):
            state = self._advance(throttle=-1.0, steer=0.0, brake_only=True)
        self.time_s = 0.0
        self._state = state
        return self.state

    @property
    def state(self) -> VehicleState:
        """The latest state (after the last :meth:`step` or :meth:`reset_vehicle`)."""
        if self._state is None:
            raise RuntimeError("call reset_vehicle() before reading the state")
        return self._state

    def step(self, action: np.ndarray) -> VehicleState:
        """Advance one control period with ``action = (throttle_brake, steer)`` in [-1, 1].

        Throttle > 0 drives forward; < 0 brakes while moving forward faster than 0.5 m/s and
        reverses otherwise. Steer > 0 turns left. Values outside [-1, 1] are clipped.
        """
        throttle = float(np.clip(action[0], -1.0, 1.0))
        steer = float(np.clip(action[1], -1.0, 1.0))
        self._state = self._advance(throttle, steer, brake_only=False)
        return self._state

    def _apply_drive(self, throttle: float, steer: float, brake_only: bool) -> None:
        c, spec, body = self.client, self.spec, self.vehicle_body
        # Steering: rate-limited bicycle angle, Ackermann angle per steered wheel.
        period = 1.0 / self.config.control_hz
        target = steer * math.radians(spec.max_steer_deg)
        max_delta = math.radians(spec.steer_rate_deg_s) * period
        self._steer += float(np.clip(target - self._steer, -max_delta, max_delta))
        tan_d = math.tan(self._steer)
        x_rear = spec.steer_reference_x_m_rear
        angles = [
            math.atan2((x - x_rear) * tan_d, spec.wheelbase_m - y * tan_d)
            for x, y in self._steer_geometry
        ]
        c.setJointMotorControlArray(
            body,
            self.steer_joints,
            p.POSITION_CONTROL,
            targetPositions=angles,
            forces=[50.0 * spec.mass_kg] * len(angles),
        )
        # Drive and brakes through the wheels' velocity motors (torque-limited).
        n = spec.num_wheels
        n_driven = 2 * len(spec.driven_axles)
        r = spec.wheel_radius_m
        driven = [(i // 2) in spec.driven_axles for i in range(n)]
        speed = self._forward_speed()
        targets = [0.0] * n
        forces = [spec.rolling_resistance_nm] * n
        if brake_only or (throttle < 0 and speed > 0.5):
            brake = abs(throttle) * spec.brake_torque_nm / n
            forces = [max(brake, spec.rolling_resistance_nm)] * n
        elif throttle != 0.0:
            omega = spec.top_speed_mps / r if throttle > 0 else -spec.reverse_speed_mps / r
            torque = abs(throttle) * spec.drive_torque_nm / n_driven
            for i in range(n):
                if driven[i]:
                    targets[i], forces[i] = omega, max(torque, spec.rolling_resistance_nm)
        spin = [j + 2 for j in self.suspension_joints]
        c.setJointMotorControlArray(
            body, spin, p.VELOCITY_CONTROL, targetVelocities=targets, forces=forces
        )

    def _forward_speed(self) -> float:
        c = self.client
        _, quat = c.getBasePositionAndOrientation(self.vehicle_body)
        vel, _ = c.getBaseVelocity(self.vehicle_body)
        rot = np.array(c.getMatrixFromQuaternion(quat)).reshape(3, 3)
        return float(rot[:, 0] @ np.asarray(vel))

    def _advance(self, throttle: float, steer: float, brake_only: bool) -> VehicleState:
        c, spec, body = self.client, self.spec, self.vehicle_body
        self._apply_drive(throttle, steer, brake_only)
        n = spec.num_wheels
        k, damping = spec.suspension_stiffness_n_per_m, spec.suspension_damping_ns_per_m
        preload = spec.spring_preload_n
        joints = self.suspension_joints
        terrain = self.terrain_body
        obstacle_lut = self.obstacle_class_lut
        n_lut = len(obstacle_lut)
        wheel_of_link = self._wheel_of_link
        force_sum = np.zeros(n)
        force_peak = np.zeros(n)
        point_sum = np.zeros((n, 3))
        strike = False
        collision_class = NO_HIT
        v_start = np.asarray(c.getBaseVelocity(body)[0])
        imu_peak = 0.0
        v_prev = v_start
        filtered = self._force_filtered
        alpha = self._force_alpha
        for _ in range(self.substeps):
            js = c.getJointStates(body, joints)
            forces = [preload - k * s[0] - damping * s[1] for s in js]
            c.setJointMotorControlArray(body, joints, p.TORQUE_CONTROL, forces=forces)
            c.stepSimulation()
            step_force = np.zeros(n)
            for cp in c.getContactPoints(bodyA=body):
                other, link = cp[2], cp[3]
                if other == terrain:
                    wheel = wheel_of_link.get(link)
                    if wheel is None:
                        if link == -1:
                            strike = True
                        continue
                    fz = cp[9] * cp[7][2] + cp[10] * cp[11][2] + cp[12] * cp[13][2]
                    step_force[wheel] += fz
                    point_sum[wheel] += fz * np.asarray(cp[6])
                elif other < n_lut and obstacle_lut[other, max(cp[4], 0)] != NO_HIT:
                    collision_class = int(obstacle_lut[other, max(cp[4], 0)])
            force_sum += step_force
            filtered += alpha * (step_force - filtered)
            np.maximum(force_peak, filtered, out=force_peak)
            v_now = np.asarray(c.getBaseVelocity(body)[0])
            az = (v_now[2] - v_prev[2]) / self.dt_s
            imu_peak = max(imu_peak, abs(az))
            v_prev = v_now
        self.time_s += self.substeps * self.dt_s
        return self._read_state(
            force_sum / self.substeps,
            force_peak,
            point_sum,
            force_sum,
            strike,
            collision_class,
            v_start,
            imu_peak,
        )

    def _read_state(
        self,
        force_mean: np.ndarray,
        force_peak: np.ndarray,
        point_sum: np.ndarray,
        force_sum: np.ndarray,
        strike: bool,
        collision_class: int,
        v_start: np.ndarray,
        imu_peak: float,
    ) -> VehicleState:
        c, spec, body = self.client, self.spec, self.vehicle_body
        pos, quat = c.getBasePositionAndOrientation(body)
        vel, omega = c.getBaseVelocity(body)
        pos, quat, vel, omega = (np.asarray(v, dtype=np.float64) for v in (pos, quat, vel, omega))
        rot = np.array(c.getMatrixFromQuaternion(quat.tolist())).reshape(3, 3)
        roll, pitch, yaw = c.getEulerFromQuaternion(quat.tolist())
        body_omega = rot.T @ omega
        period = self.substeps * self.dt_s
        accel = (vel - v_start) / period + np.array([0.0, 0.0, GRAVITY_MPS2])
        in_contact = force_sum > 1e-6
        contact = np.empty((spec.num_wheels, 3))
        wheel_centres = np.array(
            [c.getLinkState(body, link)[0] for link in self.wheel_links], dtype=np.float64
        )
        below = wheel_centres - np.array([0.0, 0.0, spec.wheel_radius_m])
        safe = np.where(in_contact, force_sum, 1.0)[:, None]
        contact[:] = np.where(in_contact[:, None], point_sum / safe, below)
        susp = np.array([s[0] for s in c.getJointStates(body, self.suspension_joints)])
        if collision_class == NO_HIT and len(self._obstacle_xy):
            collision_class = self._tyre_overlap(below)
        return VehicleState(
            time_s=self.time_s,
            position_m=pos,
            orientation_xyzw=quat,
            rpy_rad=np.array([roll, pitch, yaw]),
            rpy_rate_radps=_euler_rates(roll, pitch, body_omega),
            linear_velocity_mps=vel,
            angular_velocity_radps=omega,
            body_velocity_mps=rot.T @ vel,
            body_angular_velocity_radps=body_omega,
            imu_accel_mps2=rot.T @ accel,
            imu_accel_peak_z_mps2=float(imu_peak),
            wheel_force_mean_n=force_mean,
            wheel_force_peak_n=force_peak,
            wheel_contact_point_m=contact,
            wheel_in_contact=in_contact,
            suspension_position_m=susp,
            steer_angle_rad=self._steer,
            chassis_strike=strike,
            obstacle_collision=collision_class != NO_HIT,
            collision_class=int(collision_class),
        )

    def _tyre_overlap(self, wheel_bottoms: np.ndarray) -> int:
        """Class of an obstacle whose footprint a tyre (bottom points (n, 3)) has entered, or
        ``NO_HIT``."""
        d = np.linalg.norm(wheel_bottoms[:, None, :2] - self._obstacle_xy[None], axis=-1)
        z = wheel_bottoms[:, None, 2]
        hit = (d < self._obstacle_reach) & (z < self._obstacle_top) & (z > self._obstacle_bottom)
        if not hit.any():
            return NO_HIT
        return int(self._obstacle_classes[np.argwhere(hit)[0, 1]])

    def body_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Current chassis position (3,) [m] and rotation matrix (3, 3) body-to-world."""
        pos, quat = self.client.getBasePositionAndOrientation(self.vehicle_body)
        rot = np.array(self.client.getMatrixFromQuaternion(quat)).reshape(3, 3)
        return np.asarray(pos, dtype=np.float64), rot

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if not self._closed:
            self._closed = True
            self.client.disconnect()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


@contextlib.contextmanager
def _native_stdout_silenced() -> Iterator[None]:
    """Send file descriptor 1 to /dev/null for the duration (C-level prints included)."""
    try:
        saved = os.dup(1)
    except OSError:  # pragma: no cover - no stdout at all
        yield
        return
    sys.stdout.flush()
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _euler_rates(roll: float, pitch: float, body_omega: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angle rates from body angular velocity (3,) [rad/s]."""
    sr, cr = math.sin(roll), math.cos(roll)
    cp = max(math.cos(pitch), 1e-6)
    tp = math.sin(pitch) / cp
    wx, wy, wz = body_omega
    return np.array(
        [
            wx + sr * tp * wy + cr * tp * wz,
            cr * wy - sr * wz,
            (sr * wy + cr * wz) / cp,
        ]
    )
