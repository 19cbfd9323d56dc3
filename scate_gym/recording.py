"""Record episodes to Rerun ``.rrd`` files: what the vehicle saw, what the model predicted and what
the controller considered, step by step.

:class:`EpisodeRecorder` holds its own :class:`rerun.RecordingStream` (never the global one) and
writes one ``.rrd`` file offline. It reads only what the env and the agent hand it: the
observation and ``info`` of each step, the public :class:`~scate_gym.terrain.Terrain` and
:class:`~scate_gym.vehicle.VehicleSpec`, and an optional agent debug dict (below); never the
simulator. rerun-sdk is the ``viz`` extra and is imported lazily: ``scate_gym`` imports without it.

Entity tree (world frame, ``ViewCoordinates.RIGHT_HAND_Z_UP``; metres)::

    world                     annotation context: SemanticClass id -> label, colour
    world/terrain/height      static Mesh3D, decimated to RecorderConfig.terrain_cell_m,
                              coloured by height
    world/terrain/semantic    the same mesh, coloured by SemanticClass (vertex class ids)
    world/terrain/goal        static goal circle (goal radius) and start marker
    world/obstacles/{boxes,cylinders,ellipsoids}   static primitives, class ids
    world/vehicle             Transform3D per step (chassis pose)
    world/vehicle/chassis     static Boxes3D: the chassis collision boxes (chassis frame)
    world/vehicle/wheels      Cylinders3D per step: suspension travel and Ackermann steer angle
    world/lidar/semantic      Points3D (world frame), class ids of what each ray hit
    world/lidar/predicted     the same points coloured by agent_debug["point_scores"]
    world/contacts            wheel contact points, coloured and sized by vertical force
    world/costmap             agent_debug["costmap"] draped on the terrain, coloured by cost
    world/plan/rollouts       agent_debug["rollouts"], coloured by agent_debug["rollout_costs"]
    world/plan/chosen         agent_debug["plan"]
    plots/vehicle/{speed_mps, roll_deg, pitch_deg}, plots/goal/distance_m
    plots/wheel_force_n/{mean, peak}      one series per wheel (VehicleSpec wheel order)
    plots/reward/{total, <term>}          the reward and each of info["reward_terms"]
    plots/action/{throttle, steer}        the action chosen at that step (log_agent)
    plots/costs/<name>                    agent_debug["costs"]
    events                    TextLog: chassis strikes, collisions, the outcome

Timelines: ``step`` (sequence; 0 is the reset, then one per ``env.step``) and ``sim_time``
(duration, ``info["time_s"]``). The default blueprint opens on a 3D view of ``world`` (tabs: by
height, by semantic class, by the model's prediction) beside time-series views of ``plots``.

**Agent debug dict** (every key optional; nothing is logged for a missing key, and an entity
that had data is cleared when its key goes missing). All positions are in the world frame [m]:

- ``point_scores``: ``(N,)`` per-point score in [0, 1] (1 = normal/traversable, green; 0 = red),
  aligned with the rows of ``obs["points"]`` (N = rays, masked like the points) or with the valid
  rows only (N = ``obs["mask"].sum()``).
- ``costmap``: mapping with ``values`` ``(H, W)`` float (row i along +y, column j along +x; NaN =
  unknown, not drawn), ``origin_m`` ``(2,)`` world (x, y) of the centre of cell [0, 0],
  ``cell_size_m`` float, optional ``yaw_rad`` (rotation of the grid's +x axis about z, default 0)
  and ``range`` ``(lo, hi)`` (colour scale; default the finite min and max of ``values``). Drawn
  0.05 m above the terrain.
- ``rollouts``: ``(K, T, 2 | 3)`` sampled rollout positions; 2D ones are drawn 0.15 m above the
  terrain. At most ``RecorderConfig.max_rollouts`` are logged (the cheapest when ``rollout_costs``
  is given, else every k-th).
- ``rollout_costs``: ``(K,)`` total cost of each rollout (colour: low green, high red).
- ``plan``: ``(T, 2 | 3)`` the chosen path.
- ``costs``: mapping name -> float, e.g. ``{"uncertainty": .., "stabilizing": ..}``.

Agents hand it over by a ``debug() -> dict | None`` method, called after ``act``
(:func:`agent_debug` reads it). It is logged at the step of the observation the agent acted on,
together with the action it chose (``plots/action``).

Example::

    obs, info = env.reset(seed=0)  # the terrain exists after the reset
    with EpisodeRecorder("ep.rrd", env.unwrapped.terrain, env.unwrapped.vehicle) as rec:
        rec.log_reset(obs, info)
        done = False
        while not done:
            action = agent.act(obs, info)
            rec.log_agent(action=action, agent_debug=agent_debug(agent))
            obs, reward, terminated, truncated, info = env.step(action)
            rec.log_step(obs, info, reward=reward)
            done = terminated or truncated
"""

from __future__ import annotations

import math
import os
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType, TracebackType
from typing import Any

import numpy as np

from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Terrain
from scate_gym.vehicle import VehicleSpec

__all__ = [
    "AGENT_DEBUG_KEYS",
    "INSTALL_HINT",
    "EpisodeRecorder",
    "RecorderConfig",
    "agent_debug",
    "blueprint",
    "require_rerun",
]

INSTALL_HINT = 'pip install "scate-gym[viz]"'
"""The line that installs rerun-sdk, the ``viz`` extra."""

AGENT_DEBUG_KEYS = ("point_scores", "costmap", "rollouts", "rollout_costs", "plan", "costs")
"""Keys an agent debug dict may carry (see the module docstring)."""

_COSTMAP_KEYS = ("values", "origin_m", "cell_size_m", "yaw_rad", "range")
_COSTMAP_LIFT_M = 0.05
_PATH_LIFT_M = 0.15

CLASS_COLORS: dict[int, tuple[int, int, int]] = {
    SemanticClass.GROUND: (139, 115, 85),
    SemanticClass.TRAIL: (222, 196, 140),
    SemanticClass.ROUGH: (110, 80, 50),
    SemanticClass.BUMP: (230, 140, 40),
    SemanticClass.POTHOLE: (120, 80, 160),
    SemanticClass.SLOPE: (190, 190, 70),
    SemanticClass.TREE: (20, 100, 30),
    SemanticClass.BUSH: (80, 170, 60),
    SemanticClass.PILLAR: (150, 110, 80),
    SemanticClass.ROCK: (128, 128, 128),
}
"""Display colour of each :class:`~scate_gym.semantics.SemanticClass`."""

# Colour ramps: (positions, RGB stops).
_HEIGHT_RAMP = (
    np.linspace(0.0, 1.0, 5),
    np.array([(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)]),
)
_SCORE_RAMP = (np.array([0.0, 0.5, 1.0]), np.array([(215, 48, 39), (254, 224, 139), (26, 152, 80)]))
_COST_RAMP = (_SCORE_RAMP[0], _SCORE_RAMP[1][::-1])
_FORCE_RAMP = (  # in units of the static wheel load
    np.array([0.0, 1.0, 1.75, 2.5]),
    np.array([(49, 54, 149), (26, 152, 80), (254, 224, 139), (215, 48, 39)]),
)


@dataclass(frozen=True)
class RecorderConfig:
    """What an :class:`EpisodeRecorder` writes, and how much of it."""

    terrain_cell_m: float = 0.5
    """Vertex spacing of the static terrain meshes [m] (rounded to a multiple of the terrain's
    cell size; at least one cell)."""
    lidar_every_k: int = 1
    """Log the LiDAR points of every k-th step (the latest scan stays on screen in between)."""
    lidar_max_points: int | None = 20_000
    """At most this many LiDAR points per logged scan (every k-th valid return); ``None``: all."""
    lidar_point_radius_m: float = 0.04
    """Drawn radius of a LiDAR point [m]."""
    max_rollouts: int = 64
    """At most this many MPPI rollouts per step."""
    application_id: str = "scate_gym"
    """Rerun application id (the viewer groups recordings and keeps blueprints by it)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.terrain_cell_m) and self.terrain_cell_m > 0):
            raise ValueError(f"terrain_cell_m must be > 0 [m], got {self.terrain_cell_m!r}")
        if self.lidar_every_k < 1:
            raise ValueError(f"lidar_every_k must be >= 1, got {self.lidar_every_k}")
        if self.lidar_max_points is not None and self.lidar_max_points < 1:
            raise ValueError(f"lidar_max_points must be >= 1 or None, got {self.lidar_max_points}")
        if not self.lidar_point_radius_m > 0:
            raise ValueError(
                f"lidar_point_radius_m must be > 0 [m], got {self.lidar_point_radius_m}"
            )
        if self.max_rollouts < 0:
            raise ValueError(f"max_rollouts must be >= 0, got {self.max_rollouts}")


def require_rerun() -> tuple[ModuleType, ModuleType]:
    """Import ``rerun`` and ``rerun.blueprint``.

    Raises:
        gymnasium.error.DependencyNotInstalled: rerun-sdk is missing; the message has the line
            to install it.
    """
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError as exc:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            f"recording needs rerun-sdk, which is not installed; run `{INSTALL_HINT}`"
        ) from exc
    return rr, rrb


def agent_debug(agent: Any) -> Mapping[str, Any] | None:
    """The agent's debug dict: ``agent.debug()`` if the agent has that method, else ``None``."""
    fn: Callable[[], Any] | None = getattr(agent, "debug", None)
    return fn() if callable(fn) else None


def blueprint() -> Any:
    """The default layout: a 3D view of ``world`` (tabs: by height, by class, by prediction) on
    the left, time series of ``plots`` and the event log on the right, the ``step`` timeline."""
    _, rrb = require_rerun()

    def world_view(name: str, hide: tuple[str, ...]) -> Any:
        contents = ["+ world/**", *(f"- {path}" for path in hide)]
        return rrb.Spatial3DView(name=name, origin="world", contents=contents)

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(
                world_view("world (height)", ("world/terrain/semantic", "world/lidar/predicted")),
                world_view(
                    "world (semantic class)",
                    ("world/terrain/height", "world/lidar/predicted", "world/costmap"),
                ),
                world_view(
                    "world (prediction)", ("world/terrain/semantic", "world/lidar/semantic")
                ),
                active_tab=0,
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="vehicle", origin="plots/vehicle"),
                rrb.TimeSeriesView(name="wheel force [N]", origin="plots/wheel_force_n"),
                rrb.TimeSeriesView(name="reward", origin="plots/reward"),
                rrb.TimeSeriesView(
                    name="costs, action, goal",
                    origin="plots",
                    contents=["+ plots/costs/**", "+ plots/action/**", "+ plots/goal/**"],
                ),
                rrb.TextLogView(name="events", origin="events"),
                row_shares=[2, 2, 2, 2, 1],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="step"),
        collapse_panels=False,
    )


def _ramp(values: np.ndarray, ramp: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """``(N,)`` values -> ``(N, 3)`` uint8 RGB, linear between the ramp's stops, clamped; NaN
    takes the first stop's colour."""
    positions, stops = ramp
    v = np.nan_to_num(np.asarray(values, dtype=np.float64), nan=float(positions[0]))
    rgb = [np.interp(v, positions, stops[:, c].astype(np.float64)) for c in range(3)]
    return np.stack(rgb, axis=-1).round().astype(np.uint8)


def _normalise(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    span = hi - lo
    return (values - lo) / span if span > 0 else np.zeros_like(values)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of ``(..., 4)`` xyzw quaternions."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def _rotation_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation matrix of a unit xyzw quaternion."""
    x, y, z, w = (float(v) for v in q_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _grid_triangles(ny: int, nx: int) -> np.ndarray:
    """``(2 (ny-1) (nx-1), 3)`` uint32 triangles of a row-major ``(ny, nx)`` vertex grid,
    counter-clockwise seen from +z when rows run along +y and columns along +x."""
    i, j = np.meshgrid(np.arange(ny - 1), np.arange(nx - 1), indexing="ij")
    v00 = (i * nx + j).ravel()
    v01, v10 = v00 + 1, v00 + nx
    v11 = v10 + 1
    tris = np.concatenate(
        [np.stack([v00, v01, v11], axis=1), np.stack([v00, v11, v10], axis=1)], axis=0
    )
    return tris.astype(np.uint32)


def _decimated_grid(terrain: Terrain, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the terrain vertices kept at a spacing of about ``cell_m``
    (the last row and column always kept, so the mesh covers the whole map)."""
    ny, nx = terrain.heights_m.shape
    k = max(1, round(cell_m / terrain.cell_size_m))

    def keep(n: int) -> np.ndarray:
        idx = np.arange(0, n, k)
        return idx if idx[-1] == n - 1 else np.append(idx, n - 1)

    return keep(ny), keep(nx)


@dataclass(frozen=True)
class _LoggedScan:
    """The LiDAR points logged at the current step, for the prediction colours."""

    num_rows: int
    num_valid: int
    rows: np.ndarray
    stride: int
    xyz: np.ndarray


class EpisodeRecorder:
    """Writes one episode to a ``.rrd`` file through its own :class:`rerun.RecordingStream`.

    The file is written to ``<path>.partial`` and renamed to ``path`` by :meth:`close` (also on
    leaving a ``with`` block), so ``path`` only ever holds a finished recording.

    Args:
        path: the ``.rrd`` file to write; parent folders are created.
        terrain: the episode's terrain (``env.unwrapped.terrain`` after ``reset``).
        vehicle: the vehicle spec (``env.unwrapped.vehicle``).
        config: what to log and how much; default :class:`RecorderConfig`.
        recording_name: shown in the viewer's recording list (default: the file name).
        recording_id: Rerun recording id (default: a fresh UUID).

    Raises:
        gymnasium.error.DependencyNotInstalled: rerun-sdk is missing.
        ValueError: ``path`` does not end in ``.rrd``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        terrain: Terrain,
        vehicle: VehicleSpec,
        *,
        config: RecorderConfig | None = None,
        recording_name: str | None = None,
        recording_id: str | None = None,
    ) -> None:
        self._rr, _ = require_rerun()
        self.path = Path(path)
        if self.path.suffix != ".rrd":
            raise ValueError(f"recording path must end in .rrd, got {str(self.path)!r}")
        self.config = config or RecorderConfig()
        self.terrain = terrain
        self.vehicle = vehicle
        self.steps_logged = 0
        """Rows on the ``step`` timeline so far (the reset counts as one)."""
        self._present: set[str] = set()
        self._lidar: _LoggedScan | None = None
        self._closed = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._partial = self.path.with_name(self.path.name + ".partial")
        rr = self._rr
        self.rec = rr.RecordingStream(
            application_id=self.config.application_id,
            recording_id=recording_id or uuid.uuid4().hex,
        )
        self.rec.save(self._partial, default_blueprint=blueprint())
        self.rec.send_recording_name(recording_name or self.path.stem)
        self._log_static()

    # ------------------------------------------------------------------ static scene
    def _log_static(self) -> None:
        rr, rec, terrain, vehicle = self._rr, self.rec, self.terrain, self.vehicle
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(
            "world",
            rr.AnnotationContext(
                [(int(c), c.name.lower(), CLASS_COLORS[c]) for c in SemanticClass]
            ),
            static=True,
        )
        rows, cols = _decimated_grid(terrain, self.config.terrain_cell_m)
        heights = terrain.heights_m[np.ix_(rows, cols)]
        x = terrain.x_min_m + cols * terrain.cell_size_m
        y = terrain.y_min_m + rows * terrain.cell_size_m
        xx, yy = np.meshgrid(x, y)
        vertices = np.stack([xx, yy, heights], axis=-1).reshape(-1, 3).astype(np.float32)
        triangles = _grid_triangles(len(rows), len(cols))
        h = heights.ravel()
        rec.log(
            "world/terrain/height",
            rr.Mesh3D(
                vertex_positions=vertices,
                triangle_indices=triangles,
                vertex_colors=_ramp(_normalise(h, float(h.min()), float(h.max())), _HEIGHT_RAMP),
            ),
            static=True,
        )
        rec.log(
            "world/terrain/semantic",
            rr.Mesh3D(
                vertex_positions=vertices,
                triangle_indices=triangles,
                class_ids=terrain.classes[np.ix_(rows, cols)].ravel().astype(np.uint16),
            ),
            static=True,
        )
        self._log_goal()
        self._log_obstacles()
        boxes = vehicle.chassis_collision_boxes_m
        rec.log(
            "world/vehicle/chassis",
            rr.Boxes3D(
                centers=[c for c, _ in boxes],
                sizes=[s for _, s in boxes],
                colors=[tuple(round(255 * v) for v in vehicle.color_rgba)] * len(boxes),
                fill_mode=rr.components.FillMode.Solid,
            ),
            static=True,
        )
        for kind in ("mean", "peak"):
            rec.log(
                f"plots/wheel_force_n/{kind}",
                rr.SeriesLines(names=[f"{w} {kind}" for w in vehicle.wheel_names]),
                static=True,
            )
        # Wheel geometry for the per-step Cylinders3D.
        self._wheel_static = np.asarray(vehicle.wheel_positions_m, dtype=np.float64)
        x_rear = vehicle.steer_reference_x_m_rear
        self._steered = np.array(
            [(i // 2) in vehicle.steered_axles for i in range(vehicle.num_wheels)]
        )
        self._steer_lever = self._wheel_static[:, 0] - x_rear

    def _log_goal(self) -> None:
        rr, terrain = self._rr, self.terrain
        goal, start = terrain.goal, terrain.start
        theta = np.linspace(0.0, 2.0 * math.pi, 49)
        gx = goal.x_m + terrain.goal_radius_m * np.cos(theta)
        gy = goal.y_m + terrain.goal_radius_m * np.sin(theta)
        gz = terrain.height_at(gx, gy) + _PATH_LIFT_M
        sz = float(terrain.height_at(start.x_m, start.y_m)) + _PATH_LIFT_M
        heading = (math.cos(start.yaw_rad), math.sin(start.yaw_rad), 0.0)
        self.rec.log(
            "world/terrain/goal",
            rr.LineStrips3D(
                [np.stack([gx, gy, gz], axis=-1)], colors=[(255, 215, 0)], radii=[0.08]
            ),
            rr.Arrows3D(
                origins=[(start.x_m, start.y_m, sz)],
                vectors=[tuple(2.0 * v for v in heading)],
                colors=[(255, 255, 255)],
                radii=[0.08],
                labels=["start"],
            ),
            static=True,
        )

    def _log_obstacles(self) -> None:
        rr = self._rr
        groups: dict[str, list[Any]] = {"boxes": [], "cylinders": [], "ellipsoids": []}
        for ob in self.terrain.obstacles:
            key = {"box": "boxes", "cylinder": "cylinders"}.get(ob.kind, "ellipsoids")
            groups[key].append(ob)

        def yaw_quats(obs: list[Any]) -> list[Any]:
            return [
                rr.Quaternion(xyzw=[0.0, 0.0, math.sin(o.yaw_rad / 2), math.cos(o.yaw_rad / 2)])
                for o in obs
            ]

        solid = rr.components.FillMode.Solid
        for key, obs in groups.items():
            if not obs:
                continue
            common = {
                "centers": [o.position_m for o in obs],
                "quaternions": yaw_quats(obs),
                "class_ids": [o.semantic_class for o in obs],
                "fill_mode": solid,
            }
            if key == "boxes":
                archetype = rr.Boxes3D(half_sizes=[o.size_m for o in obs], **common)
            elif key == "cylinders":
                archetype = rr.Cylinders3D(
                    radii=[o.size_m[0] for o in obs], lengths=[o.size_m[2] for o in obs], **common
                )
            else:
                archetype = rr.Ellipsoids3D(half_sizes=[o.size_m for o in obs], **common)
            self.rec.log(f"world/obstacles/{key}", archetype, static=True)

    # ------------------------------------------------------------------ per step
    def log_reset(self, obs: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None:
        """Log the observation and ``info`` of ``env.reset`` as step 0 (keys as
        :meth:`log_step`)."""
        self._log_observation(obs, info, None)

    def log_agent(
        self,
        *,
        action: np.ndarray | None = None,
        agent_debug: Mapping[str, Any] | None = None,
    ) -> None:
        """Log what the agent made of the latest observation, at that observation's step: the
        action ``(2,)`` (throttle, steer) it chose and its debug dict (see the module docstring).
        Call between ``agent.act(obs, info)`` and ``env.step(action)``."""
        self._check_open()
        if self.steps_logged == 0:
            raise RuntimeError("log_reset() must come before log_agent()")
        if action is not None:
            throttle, steer = np.asarray(action, dtype=np.float64).ravel()[:2]
            self._scalar("plots/action/throttle", throttle)
            self._scalar("plots/action/steer", steer)
        self._log_debug(agent_debug)

    def log_step(
        self,
        obs: Mapping[str, np.ndarray],
        info: Mapping[str, Any],
        *,
        reward: float | None = None,
    ) -> None:
        """Log the observation, ``info`` and reward of one ``env.step`` as the next step.

        ``info`` needs ``time_s``, ``position_m``, ``orientation_xyzw``, ``rpy_rad``,
        ``wheel_force_mean_n`` and ``wheel_force_peak_n`` (the env's names and units); the rest
        of the env's ``info`` is used when present (``speed_mps``, ``wheel_contact_point_m``,
        ``wheel_in_contact``, ``suspension_position_m``, ``steer_angle_rad``,
        ``lidar_points_world``, ``lidar_semantic``, ``reward_terms``, ``distance_to_goal_m``,
        ``chassis_strike``, ``obstacle_collision``, ``collision_class``, ``outcome``). LiDAR
        points are logged when ``obs`` has ``points`` (with ``mask``); a step without them keeps
        the last scan on screen. So a loop that drives :class:`~scate_gym.world.World` itself
        (data collection) can hand ``{"points": ..., "mask": ...}`` on its scan steps only.
        """
        self._log_observation(obs, info, reward)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"recorder for {self.path} is closed")

    def _log_observation(
        self, obs: Mapping[str, np.ndarray], info: Mapping[str, Any], reward: float | None
    ) -> None:
        self._check_open()
        rr, rec = self._rr, self.rec
        step = self.steps_logged
        self.steps_logged += 1
        rec.set_time("step", sequence=step)
        rec.set_time("sim_time", duration=float(info["time_s"]))
        position = np.asarray(info["position_m"], dtype=np.float64)
        quat = np.asarray(info["orientation_xyzw"], dtype=np.float64)
        rec.log(
            "world/vehicle",
            rr.Transform3D(translation=position, quaternion=rr.Quaternion(xyzw=quat)),
        )
        self._log_wheels(info)
        self._lidar = None
        if step % self.config.lidar_every_k == 0 and "points" in obs:
            self._log_lidar(obs, info, position, quat)
        self._log_contacts(info)
        self._log_plots(info, reward)
        self._log_events(info)

    def _log_wheels(self, info: Mapping[str, Any]) -> None:
        rr, vehicle = self._rr, self.vehicle
        centers = self._wheel_static.copy()
        susp = info.get("suspension_position_m")
        if susp is not None:
            centers[:, 2] -= np.asarray(susp, dtype=np.float64)  # joint axis points down
        tan_d = math.tan(float(info.get("steer_angle_rad", 0.0)))
        angles = np.where(
            self._steered,
            np.arctan2(self._steer_lever * tan_d, vehicle.wheelbase_m - centers[:, 1] * tan_d),
            0.0,
        )
        steer_q = np.stack(
            [np.zeros_like(angles), np.zeros_like(angles), np.sin(angles / 2), np.cos(angles / 2)],
            axis=-1,
        )
        axle_to_y = np.array([math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)])
        quats = _quat_mul(steer_q, np.broadcast_to(axle_to_y, steer_q.shape))
        n = vehicle.num_wheels
        self.rec.log(
            "world/vehicle/wheels",
            rr.Cylinders3D(
                centers=centers,
                quaternions=[rr.Quaternion(xyzw=q) for q in quats],
                radii=[vehicle.wheel_radius_m] * n,
                lengths=[vehicle.wheel_width_m] * n,
                colors=[(40, 40, 40)] * n,
                fill_mode=rr.components.FillMode.Solid,
            ),
        )

    def _log_lidar(
        self,
        obs: Mapping[str, np.ndarray],
        info: Mapping[str, Any],
        position: np.ndarray,
        quat: np.ndarray,
    ) -> None:
        rr, cfg = self._rr, self.config
        points = np.asarray(obs["points"])
        mask = np.asarray(obs["mask"], dtype=bool) if "mask" in obs else np.ones(len(points), bool)
        valid = np.flatnonzero(mask)
        stride = 1
        if cfg.lidar_max_points is not None and len(valid) > cfg.lidar_max_points:
            stride = math.ceil(len(valid) / cfg.lidar_max_points)
        rows = valid[::stride]
        world = info.get("lidar_points_world")
        if world is not None:
            xyz = np.asarray(world)[rows].astype(np.float32)
        else:  # ego (chassis) frame to world
            xyz = (points[rows] @ _rotation_matrix(quat).T + position).astype(np.float32)
        semantic = info.get("lidar_semantic")
        class_ids = None if semantic is None else np.asarray(semantic)[rows].astype(np.uint16)
        radii = [cfg.lidar_point_radius_m]
        self.rec.log("world/lidar/semantic", rr.Points3D(xyz, class_ids=class_ids, radii=radii))
        self._lidar = _LoggedScan(len(points), len(valid), rows, stride, xyz)

    def _log_predicted(self, scores: Any) -> None:
        scan = self._lidar
        if scan is None:  # no scan logged at this step (lidar_every_k): keep the last one
            return
        values = np.asarray(scores, dtype=np.float64).ravel()
        if len(values) == scan.num_rows:
            picked = values[scan.rows]
        elif len(values) == scan.num_valid:
            picked = values[:: scan.stride]
        else:
            raise ValueError(
                f"agent_debug['point_scores'] has {len(values)} values; expected one per row of "
                f"obs['points'] ({scan.num_rows}) or per valid point ({scan.num_valid})"
            )
        self.rec.log(
            "world/lidar/predicted",
            self._rr.Points3D(
                scan.xyz,
                colors=_ramp(picked, _SCORE_RAMP),
                radii=[self.config.lidar_point_radius_m],
            ),
        )

    def _log_contacts(self, info: Mapping[str, Any]) -> None:
        rr = self._rr
        points = info.get("wheel_contact_point_m")
        if points is None:
            return
        force = np.asarray(info["wheel_force_mean_n"], dtype=np.float64)
        touching = np.asarray(info.get("wheel_in_contact", force > 0), dtype=bool)
        ratio = force[touching] / self.vehicle.static_wheel_load_n
        self.rec.log(
            "world/contacts",
            rr.Points3D(
                np.asarray(points)[touching],
                colors=_ramp(ratio, _FORCE_RAMP),
                radii=0.05 + 0.1 * np.clip(ratio, 0.0, 3.0),
                labels=[f"{f:.0f} N" for f in force[touching]],
            ),
        )

    def _scalar(self, path: str, value: Any) -> None:
        self.rec.log(path, self._rr.Scalars(np.atleast_1d(np.asarray(value, dtype=np.float64))))

    def _log_plots(self, info: Mapping[str, Any], reward: float | None) -> None:
        roll, pitch = (math.degrees(float(v)) for v in np.asarray(info["rpy_rad"])[:2])
        self._scalar("plots/vehicle/speed_mps", info.get("speed_mps", 0.0))
        self._scalar("plots/vehicle/roll_deg", roll)
        self._scalar("plots/vehicle/pitch_deg", pitch)
        if "distance_to_goal_m" in info:
            self._scalar("plots/goal/distance_m", info["distance_to_goal_m"])
        self._scalar("plots/wheel_force_n/mean", info["wheel_force_mean_n"])
        self._scalar("plots/wheel_force_n/peak", info["wheel_force_peak_n"])
        if reward is not None:
            self._scalar("plots/reward/total", reward)
        for term, value in info.get("reward_terms", {}).items():
            self._scalar(f"plots/reward/{term}", value)

    def _clear_if_present(self, path: str) -> None:
        if path in self._present:
            self.rec.log(path, self._rr.Clear(recursive=False))
            self._present.discard(path)

    def _log_debug(self, debug: Mapping[str, Any] | None) -> None:
        debug = debug or {}
        unknown = sorted(set(debug) - set(AGENT_DEBUG_KEYS))
        if unknown:
            raise ValueError(
                f"unknown agent_debug key(s) {unknown}; valid keys are {list(AGENT_DEBUG_KEYS)}"
            )
        rr = self._rr
        scores = debug.get("point_scores")
        if scores is not None:
            self._log_predicted(scores)
            self._present.add("world/lidar/predicted")
        else:
            self._clear_if_present("world/lidar/predicted")
        costmap = debug.get("costmap")
        if costmap is not None:
            self.rec.log("world/costmap", self._costmap_mesh(costmap))
            self._present.add("world/costmap")
        else:
            self._clear_if_present("world/costmap")
        rollouts = debug.get("rollouts")
        if rollouts is not None and self.config.max_rollouts > 0:
            self.rec.log("world/plan/rollouts", self._rollout_strips(rollouts, debug))
            self._present.add("world/plan/rollouts")
        else:
            self._clear_if_present("world/plan/rollouts")
        plan = debug.get("plan")
        if plan is not None:
            path = self._lift(np.asarray(plan, dtype=np.float64), "plan")
            self.rec.log(
                "world/plan/chosen",
                rr.LineStrips3D(path[None], colors=[(0, 200, 255)], radii=[0.06]),
            )
            self._present.add("world/plan/chosen")
        else:
            self._clear_if_present("world/plan/chosen")
        for name, value in (debug.get("costs") or {}).items():
            self._scalar(f"plots/costs/{name}", float(value))

    def _lift(self, xy: np.ndarray, key: str) -> np.ndarray:
        """``(..., 2 | 3)`` positions -> ``(..., 3)`` float32, 2D ones lifted above the terrain."""
        if xy.shape[-1] == 3:
            return xy.astype(np.float32)
        if xy.shape[-1] != 2:
            raise ValueError(f"agent_debug[{key!r}] must end in 2 or 3 coordinates, got {xy.shape}")
        z = self.terrain.height_at(xy[..., 0], xy[..., 1]) + _PATH_LIFT_M
        return np.concatenate([xy, z[..., None]], axis=-1).astype(np.float32)

    def _rollout_strips(self, rollouts: Any, debug: Mapping[str, Any]) -> Any:
        rr = self._rr
        paths = np.asarray(rollouts, dtype=np.float64)
        if paths.ndim != 3:
            raise ValueError(f"agent_debug['rollouts'] must be (K, T, 2|3), got {paths.shape}")
        k = len(paths)
        costs = debug.get("rollout_costs")
        if costs is not None:
            costs = np.asarray(costs, dtype=np.float64).ravel()
            if len(costs) != k:
                raise ValueError(
                    f"agent_debug['rollout_costs'] has {len(costs)} values for {k} rollouts"
                )
            keep = np.argsort(costs, kind="stable")[: self.config.max_rollouts]
            finite = costs[np.isfinite(costs)]
            lo, hi = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0)
            colors = _ramp(_normalise(np.nan_to_num(costs[keep], nan=hi), lo, hi), _COST_RAMP)
        else:
            keep = np.arange(0, k, max(1, math.ceil(k / self.config.max_rollouts)))
            colors = np.tile(np.array([[200, 200, 200]], np.uint8), (len(keep), 1))
        strips = self._lift(paths[keep], "rollouts")
        return rr.LineStrips3D(strips, colors=colors, radii=[0.015])

    def _costmap_mesh(self, costmap: Mapping[str, Any]) -> Any:
        rr = self._rr
        unknown = sorted(set(costmap) - set(_COSTMAP_KEYS))
        missing = sorted({"values", "origin_m", "cell_size_m"} - set(costmap))
        if unknown or missing:
            raise ValueError(
                f"agent_debug['costmap']: unknown keys {unknown}, missing keys {missing}; "
                f"valid keys are {list(_COSTMAP_KEYS)}"
            )
        values = np.asarray(costmap["values"], dtype=np.float64)
        if values.ndim != 2 or min(values.shape) < 2:
            raise ValueError(
                f"agent_debug['costmap']['values'] must be (H, W), H, W >= 2; got {values.shape}"
            )
        ny, nx = values.shape
        cell = float(costmap["cell_size_m"])
        ox, oy = (float(v) for v in costmap["origin_m"])
        yaw = float(costmap.get("yaw_rad", 0.0))
        jj, ii = np.meshgrid(np.arange(nx) * cell, np.arange(ny) * cell)
        c, s = math.cos(yaw), math.sin(yaw)
        x = ox + c * jj - s * ii
        y = oy + s * jj + c * ii
        z = self.terrain.height_at(x, y) + _COSTMAP_LIFT_M
        vertices = np.stack([x, y, z], axis=-1).reshape(-1, 3).astype(np.float32)
        flat = values.ravel()
        known = np.isfinite(flat)
        if "range" in costmap:
            lo, hi = (float(v) for v in costmap["range"])
        elif known.any():
            lo, hi = float(flat[known].min()), float(flat[known].max())
        else:
            lo, hi = 0.0, 1.0
        colors = _ramp(_normalise(np.where(known, flat, lo), lo, hi), _COST_RAMP)
        tris = _grid_triangles(ny, nx)
        tris = tris[known[tris].all(axis=1)]
        return rr.Mesh3D(vertex_positions=vertices, triangle_indices=tris, vertex_colors=colors)

    def _log_events(self, info: Mapping[str, Any]) -> None:
        rr = self._rr
        if info.get("chassis_strike"):
            self.rec.log("events", rr.TextLog("chassis strike", level="WARN"))
        if info.get("obstacle_collision"):
            cls = int(info.get("collision_class", -1))
            name = SemanticClass(cls).name.lower() if cls >= 0 else "unknown"
            self.rec.log("events", rr.TextLog(f"obstacle collision ({name})", level="WARN"))
        outcome = info.get("outcome", "running")
        if outcome != "running":
            self.rec.log(
                "events",
                rr.TextLog(f"outcome: {outcome}", level="INFO" if outcome == "success" else "WARN"),
            )

    # ------------------------------------------------------------------ lifetime
    def close(self) -> Path:
        """Flush, finish the file and move it to :attr:`path`; returns that path. Idempotent."""
        if not self._closed:
            self._closed = True
            self.rec.flush()
            self.rec.disconnect()
            os.replace(self._partial, self.path)
        return self.path

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
