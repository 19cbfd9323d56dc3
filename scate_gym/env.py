"""``ScaTE-OffRoad-v0``: drive a vehicle to a goal across procedural off-road terrain.

Observation (``Dict``, fixed shapes):

- ``points`` ``(N, 3)`` float32: LiDAR returns in the ego (chassis) frame [m], zero-padded to
  ``N`` = rays per scan; ``mask`` ``(N,)`` int8 marks the valid rows (absent when ``lidar=None``).
  With ``lidar_every = k > 1`` the LiDAR scans at the reset and every k-th step after it; the
  steps between carry the last scan's returns re-expressed in the current chassis frame
  (:func:`~scate_gym.observations.world_to_chassis`, the held scan a slower sensor gives) and
  ``info["lidar_fresh"]`` is ``False``. The range noise of the scan at step ``t`` is drawn from a
  generator keyed by the episode's sensor seed and ``t``, so a scan is the same whatever
  ``lidar_every`` is.
- ``state`` ``(12,)`` float32: body-frame velocity (3) [m/s], body-frame angular velocity (3)
  [rad/s], roll, pitch [rad], IMU specific force in the body frame (3) [m/s^2], steering angle
  normalised to [-1, 1]; clipped to ±60 m/s, ±60 rad/s, ±pi, ±500 m/s^2.
- ``goal`` ``(2,)`` float32: goal position in the heading frame (x forward, y left, yaw only) [m],
  clipped to ±1000 m.

Action ``Box(-1, 1, (2,))``: throttle/brake, steering (positive left). Values outside the box are
clipped; NaN or inf raise ``ValueError``.

Reward: progress towards the goal [m] minus a time penalty, a tilt penalty and a wheel-impact
penalty, plus a terminal bonus or penalty; every term is in ``info["reward_terms"]``.

Episode end: terminates on ``success`` (goal radius reached), ``rollover``, ``collision`` (with a
non-traversable obstacle), ``out_of_bounds`` and ``physics_diverged``; truncates on ``stuck`` and
``timeout``. ``info["outcome"]`` is that word, or ``"running"``. ``info`` also carries every
field of :class:`~scate_gym.world.VehicleState` and the LiDAR's per-ray semantic classes
(``lidar_semantic``, evaluation only) and world-frame points (``lidar_points_world``) of the last
scan, and ``lidar_fresh`` (whether this step scanned).

Worlds: a reset onto a terrain seed whose world is built (the last ``world_cache`` used) reuses
it without a rebuild; an episode on a reused world is bit for bit the one on a fresh world.

Version History:

- v0: initial release.
"""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from scate_gym.config import (
    Bound,
    at_least,
    between,
    check_bounds,
    finite,
    from_dict,
    non_negative,
    positive,
)
from scate_gym.lidar import Lidar, LidarConfig, make_lidar_config
from scate_gym.observations import world_to_chassis
from scate_gym.terrain import Pose2D, SceneSpec, Terrain, check_seed, generate, load_scene
from scate_gym.vehicle import VehicleSpec, load_vehicle
from scate_gym.world import (
    MAX_RATE_RADPS,
    MAX_SPEED_MPS,
    VehicleState,
    World,
    WorldConfig,
    end_event,
)

__all__ = ["OUTCOMES", "EnvConfig", "OffRoadEnv", "RewardConfig"]

OUTCOMES = (
    "success",
    "rollover",
    "collision",
    "out_of_bounds",
    "stuck",
    "timeout",
    "physics_diverged",
)
"""Every value ``info["outcome"]`` takes at the end of an episode."""

STATE_DIM = 12
_MAX_ACCEL_MPS2 = 500.0
_MAX_GOAL_M = 1000.0
_STATE_HIGH = np.array(
    [MAX_SPEED_MPS] * 3 + [MAX_RATE_RADPS] * 3 + [np.pi] * 2 + [_MAX_ACCEL_MPS2] * 3 + [1.0],
    dtype=np.float32,
)


@dataclass(frozen=True)
class RewardConfig:
    """Reward weights."""

    progress_per_m: float = 1.0
    """Reward per metre of distance to the goal gained."""
    time_penalty: float = 0.01
    """Penalty per control step."""
    tilt_penalty: float = 0.1
    """Penalty per control step times ``roll^2 + pitch^2`` [rad^2]."""
    impact_penalty: float = 0.05
    """Penalty per control step times the mean over wheels of max(0, peak/static load - 1)."""
    success: float = 50.0
    collision: float = -50.0
    rollover: float = -50.0
    out_of_bounds: float = -25.0
    stuck: float = -10.0
    timeout: float = 0.0
    physics_diverged: float = 0.0

    BOUNDS: ClassVar[dict[str, Bound]] = {
        "progress_per_m": non_negative(),
        "time_penalty": non_negative(),
        "tilt_penalty": non_negative(),
        "impact_penalty": non_negative(),
        # terminal rewards: a bonus or a penalty, either sign means something
        "success": finite(),
        "collision": finite(),
        "rollover": finite(),
        "out_of_bounds": finite(),
        "stuck": finite(),
        "timeout": finite(),
        "physics_diverged": finite(),
    }
    """Accepted values of each numeric field (:func:`scate_gym.config.check_bounds`)."""

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)


@dataclass(frozen=True)
class EnvConfig:
    """Every keyword ``gym.make("ScaTE-OffRoad-v0", ...)`` accepts."""

    vehicle: str = "compact_car"
    """Shipped vehicle name or path to a vehicle TOML."""
    scene: Any = "random"
    """Shipped scene name, path to a scene TOML, a ``SceneSpec`` or a fixed ``Terrain``."""
    split: Literal["train", "test"] = "train"
    """Seed range of ``random``-layout scenes that terrain seeds are drawn from."""
    lidar: Any = "hdl32"
    """LiDAR preset name, a ``LidarConfig``, a dict of its fields, or ``None`` (no LiDAR)."""
    physics_hz: int = 240
    control_hz: int = 10
    time_limit_s: float | None = None
    """Episode time limit [s]; default ``max(30, 4 * start-goal distance / top speed)``."""
    stuck_time_s: float = 5.0
    """Truncate as ``stuck`` after this long below ``stuck_speed_mps`` [s]."""
    stuck_speed_mps: float = 0.2
    rollover_tilt_deg: float = 70.0
    """Angle between chassis z and world z beyond which the vehicle has rolled over [deg]."""
    bounds_margin_m: float = 1.0
    """Distance from the map edge that counts as leaving the map [m]."""
    start_jitter_m: float = 0.0
    """Uniform jitter of the start position, each axis, drawn from the reset seed [m]."""
    start_jitter_yaw_deg: float = 0.0
    """Uniform jitter of the start heading, drawn from the reset seed [deg]."""
    lidar_every: int = 1
    """Control steps between LiDAR scans (1 = a scan every step); see the module docstring."""
    world_cache: int = 1
    """Built worlds (terrain + PyBullet world, about 0.4 GB and 1.5-3 s each) kept for reuse:
    a reset onto a terrain seed whose world is cached skips the rebuild; the least recently
    used world is closed when a new one would exceed this count."""
    reward: RewardConfig = field(default_factory=RewardConfig)

    BOUNDS: ClassVar[dict[str, Bound]] = {
        "physics_hz": at_least(1),
        "lidar_every": at_least(1),
        "world_cache": at_least(1),
        "control_hz": at_least(1),
        "time_limit_s": positive(none="the scene default"),
        "stuck_time_s": positive(),
        "stuck_speed_mps": non_negative(),
        "rollover_tilt_deg": between(0.0, 180.0, lo_open=True),
        "bounds_margin_m": non_negative(),
        "start_jitter_m": non_negative(),
        "start_jitter_yaw_deg": between(0.0, 180.0),
    }
    """Accepted values of each numeric field (:func:`scate_gym.config.check_bounds`)."""

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)
        if self.physics_hz % self.control_hz:
            raise ValueError(
                f"physics_hz ({self.physics_hz}) must be a multiple of control_hz "
                f"({self.control_hz})"
            )
        if not isinstance(self.reward, RewardConfig):
            raise ValueError(
                f"reward must be a RewardConfig or a dict of its fields, got {self.reward!r}"
            )


class OffRoadEnv(gym.Env):
    """See the module docstring. Keywords are the fields of :class:`EnvConfig`."""

    metadata = {"render_modes": []}  # noqa: RUF012 - gymnasium convention

    def __init__(self, **kwargs: Any) -> None:
        if isinstance(kwargs.get("reward"), dict):
            kwargs["reward"] = from_dict(RewardConfig, kwargs["reward"], where="reward")
        self.config = cfg = from_dict(EnvConfig, kwargs, where="ScaTE-OffRoad-v0")
        self.vehicle: VehicleSpec = load_vehicle(cfg.vehicle)
        self._fixed_terrain: Terrain | None = None
        if isinstance(cfg.scene, Terrain):
            self.scene_spec: SceneSpec | None = None
            self._fixed_terrain = cfg.scene
        elif isinstance(cfg.scene, SceneSpec):
            self.scene_spec = cfg.scene
        else:
            self.scene_spec = load_scene(cfg.scene)
        self.lidar_config: LidarConfig | None = (
            None if cfg.lidar is None else make_lidar_config(cfg.lidar)
        )
        self.lidar = Lidar(self.lidar_config) if self.lidar_config is not None else None
        self.world_config = WorldConfig(physics_hz=cfg.physics_hz, control_hz=cfg.control_hz)
        obs: dict[str, spaces.Space] = {}
        if self.lidar_config is not None:
            n = self.lidar_config.num_rays
            bound = self.lidar_config.max_range_m + 10.0
            obs["points"] = spaces.Box(-bound, bound, (n, 3), np.float32)
            obs["mask"] = spaces.MultiBinary(n)
        obs["state"] = spaces.Box(-_STATE_HIGH, _STATE_HIGH, (STATE_DIM,), np.float32)
        obs["goal"] = spaces.Box(-_MAX_GOAL_M, _MAX_GOAL_M, (2,), np.float32)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.world: World | None = None
        self.terrain: Terrain | None = None
        self._worlds: OrderedDict[Any, tuple[Terrain, World]] = OrderedDict()
        """Built worlds by terrain seed (``None`` for a fixed terrain), least recent first."""
        self._last_obs: dict[str, np.ndarray] | None = None
        self._held: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        """The last scan's world-frame points, hit mask and semantic classes."""

    # ------------------------------------------------------------------ episode
    def _terrain_seed(self, options: dict[str, Any]) -> int | None:
        """The terrain seed of this reset (``None`` for a fixed terrain)."""
        if self._fixed_terrain is not None:
            return None
        spec = self.scene_spec
        assert spec is not None
        if spec.layout_seed is not None:
            return spec.layout_seed
        if "terrain_seed" in options:
            seed = int(options["terrain_seed"])
            check_seed(spec, seed, self.config.split)
            return seed
        lo, hi = spec.train_seeds if self.config.split == "train" else spec.test_seeds
        return int(self.np_random.integers(lo, hi))

    def _world_for(self, seed: int | None) -> tuple[Terrain, World]:
        """The terrain and world of ``seed``: cached, or built (evicting the least recently
        used world beyond ``world_cache``)."""
        cached = self._worlds.get(seed)
        if cached is not None:
            self._worlds.move_to_end(seed)
            return cached
        while len(self._worlds) >= self.config.world_cache:
            _, (_, old) = self._worlds.popitem(last=False)
            old.close()
        if seed is None:
            assert self._fixed_terrain is not None
            terrain = self._fixed_terrain
        else:
            assert self.scene_spec is not None
            terrain = generate(self.scene_spec, seed)
        built = (terrain, World(terrain, self.vehicle, self.world_config))
        self._worlds[seed] = built
        return built

    def release_world(self, seed: int | None) -> None:
        """Close the cached world of terrain ``seed`` (nothing if none); if it is the current
        episode's, the env needs a ``reset`` before the next ``step``."""
        cached = self._worlds.pop(seed, None)
        if cached is not None:
            if cached[1] is self.world:
                self.world, self.terrain = None, None
            cached[1].close()

    @property
    def cached_terrain_seeds(self) -> list[int | None]:
        """Terrain seeds whose worlds are built, least recently used first."""
        return list(self._worlds)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"terrain_seed"})
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {unknown}; valid options are ['terrain_seed']"
            )
        terrain, self.world = self._world_for(self._terrain_seed(options))
        self.terrain = terrain
        cfg = self.config
        start = terrain.start
        jx, jy = self.np_random.uniform(-1.0, 1.0, 2) * cfg.start_jitter_m
        jyaw = math.radians(float(self.np_random.uniform(-1.0, 1.0)) * cfg.start_jitter_yaw_deg)
        pose = Pose2D(start.x_m + jx, start.y_m + jy, start.yaw_rad + jyaw)
        self._sensor_seed = int(self.np_random.integers(2**63))
        state = self.world.reset_vehicle(pose)
        self._goal = np.array([terrain.goal.x_m, terrain.goal.y_m])
        self._prev_distance = self._distance(state)
        self._steps = 0
        self._slow_s = 0.0
        period = 1.0 / cfg.control_hz
        limit = cfg.time_limit_s
        if limit is None:
            limit = max(30.0, 4.0 * self._prev_distance / self.vehicle.top_speed_mps)
        self._max_steps = max(1, round(limit / period))
        self._held = None
        obs, extra = self._observe(state)
        self._last_obs = obs
        info = self._info(state, extra, "running", {})
        return obs, info

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        act = np.asarray(action, dtype=np.float64)
        if act.shape != (2,):
            raise ValueError(f"action must have shape (2,) (throttle, steer), got {act.shape}")
        if not np.isfinite(act).all():
            raise ValueError(f"action must be finite, got {act.tolist()}")
        act = np.clip(act, -1.0, 1.0)
        state = self.world.step(act)
        self._steps += 1
        cfg, rw = self.config, self.config.reward
        assert self.terrain is not None
        event = end_event(
            state,
            self.terrain,
            rollover_tilt_deg=cfg.rollover_tilt_deg,
            bounds_margin_m=cfg.bounds_margin_m,
        )
        if event == "physics_diverged":
            assert self._last_obs is not None
            obs = {key: value.copy() for key, value in self._last_obs.items()}
            terms = {"physics_diverged": rw.physics_diverged}
            info = self._info(state, None, "physics_diverged", terms)
            return obs, float(sum(terms.values())), True, False, info
        obs, extra = self._observe(state)
        self._last_obs = obs
        distance = self._distance(state)
        static = self.vehicle.static_wheel_load_n
        impact = float(np.mean(np.maximum(0.0, state.wheel_force_peak_n / static - 1.0)))
        roll, pitch = state.rpy_rad[:2]
        terms = {
            "progress": rw.progress_per_m * (self._prev_distance - distance),
            "time": -rw.time_penalty,
            "tilt": -rw.tilt_penalty * float(roll * roll + pitch * pitch),
            "impact": -rw.impact_penalty * impact,
        }
        self._prev_distance = distance
        if abs(state.speed_mps) < cfg.stuck_speed_mps:
            self._slow_s += 1.0 / cfg.control_hz
        else:
            self._slow_s = 0.0
        outcome = event or self._outcome(distance)
        terminated = outcome in ("success", "rollover", "collision", "out_of_bounds")
        truncated = outcome in ("stuck", "timeout")
        if outcome != "running":
            terms[outcome] = getattr(rw, outcome)
        info = self._info(state, extra, outcome, terms)
        return obs, float(sum(terms.values())), terminated, truncated, info

    def _outcome(self, distance: float) -> str:
        """The goal and time outcomes, once :func:`~scate_gym.world.end_event` found none."""
        cfg, terrain = self.config, self.terrain
        assert terrain is not None
        if distance <= terrain.goal_radius_m:
            return "success"
        if self._slow_s >= cfg.stuck_time_s:
            return "stuck"
        if self._steps >= self._max_steps:
            return "timeout"
        return "running"

    # ------------------------------------------------------------------ helpers
    def _distance(self, state: VehicleState) -> float:
        return float(np.linalg.norm(state.position_m[:2] - self._goal))

    def _observe(self, state: VehicleState) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        obs: dict[str, np.ndarray] = {}
        extra: dict[str, Any] = {}
        if self.lidar is not None:
            assert self.world is not None
            fresh = self._steps % self.config.lidar_every == 0 or self._held is None
            if fresh:
                rng = np.random.default_rng((self._sensor_seed, self._steps))
                scan = self.lidar.scan(self.world, rng)
                mount = np.asarray(
                    self.lidar.config.mount_xyz_m or self.vehicle.resolved_lidar_mount_m,
                    np.float32,
                )
                # einsum, not a BLAS matmul: OpenBLAS threads left spinning slow the next cast.
                rot = self.lidar._mount_rot.astype(np.float32)
                ego = np.einsum("nj,ij->ni", scan.points_sensor, rot) + mount
                obs["points"] = np.where(scan.hit[:, None], ego, 0.0).astype(np.float32)
                self._held = (scan.points_world, scan.hit, scan.semantic)
            else:
                assert self._held is not None
                world_pts, hit, _ = self._held
                obs["points"] = world_to_chassis(world_pts, hit, state.position_m, state.rpy_rad)
            world_pts, hit, semantic = self._held
            obs["mask"] = hit.astype(np.int8)
            extra = {
                "lidar_semantic": semantic if fresh else semantic.copy(),
                "lidar_points_world": world_pts if fresh else world_pts.copy(),
                "lidar_fresh": fresh,
            }
        yaw = state.rpy_rad[2]
        d = self._goal - state.position_m[:2]
        cy, sy = math.cos(yaw), math.sin(yaw)
        goal = np.array([cy * d[0] + sy * d[1], -sy * d[0] + cy * d[1]], np.float32)
        obs["state"] = np.clip(
            np.concatenate(
                [
                    state.body_velocity_mps,
                    state.body_angular_velocity_radps,
                    state.rpy_rad[:2],
                    state.imu_accel_mps2,
                    [state.steer_angle_rad / math.radians(self.vehicle.max_steer_deg)],
                ]
            ).astype(np.float32),
            -_STATE_HIGH,
            _STATE_HIGH,
        )
        obs["goal"] = np.clip(goal, -_MAX_GOAL_M, _MAX_GOAL_M)
        return obs, extra

    def _info(
        self,
        state: VehicleState,
        extra: dict[str, Any] | None,
        outcome: str,
        terms: dict[str, float],
    ) -> dict[str, Any]:
        info: dict[str, Any] = {f.name: getattr(state, f.name) for f in dataclasses.fields(state)}
        info.update(extra or {})
        info["outcome"] = outcome
        info["reward_terms"] = terms
        info["distance_to_goal_m"] = self._distance(state)
        info["speed_mps"] = state.speed_mps
        return info

    def close(self) -> None:
        for _, world in self._worlds.values():
            world.close()
        self._worlds.clear()
        self.world = None
        self.terrain = None
        super().close()
