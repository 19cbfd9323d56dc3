"""The :class:`EpisodeRecorder`: one episode, one :class:`rerun.RecordingStream`, one ``.rrd``
file (entity tree and agent debug dict: :mod:`scate_gym.recording`)."""

from __future__ import annotations

import os
import uuid
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from scate_gym.recording.blueprint import blueprint
from scate_gym.recording.config import RecorderConfig, require_rerun
from scate_gym.recording.planner import (
    check_debug_keys,
    costmap_mesh,
    plan_strip,
    predicted_points,
    rollout_strips,
)
from scate_gym.recording.scene import static_scene
from scate_gym.recording.vehicle import (
    LoggedScan,
    WheelGeometry,
    contact_points,
    events,
    lidar_points,
    plot_scalars,
    vehicle_static,
    wheel_cylinders,
)
from scate_gym.terrain import Terrain
from scate_gym.vehicle import VehicleSpec

__all__ = ["EpisodeRecorder"]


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
        self._lidar: LoggedScan | None = None
        self._wheels = WheelGeometry.of(vehicle)
        self._closed = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # The stream writes to this file for the whole episode; close() renames it onto path.
        self._partial = self.path.with_name(self.path.name + ".partial")
        self.rec = self._rr.RecordingStream(
            application_id=self.config.application_id,
            recording_id=recording_id or uuid.uuid4().hex,
        )
        self.rec.save(self._partial, default_blueprint=blueprint())
        self.rec.send_recording_name(recording_name or self.path.stem)
        for entity, archetypes in (
            *static_scene(self._rr, terrain, self.config.terrain_cell_m),
            *vehicle_static(self._rr, vehicle),
        ):
            self.rec.log(entity, *archetypes, static=True)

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
        action ``(2,)`` (throttle, steer) it chose and its debug dict (see
        :mod:`scate_gym.recording`). Call between ``agent.act(obs, info)`` and
        ``env.step(action)``."""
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
        rec.log("world/vehicle/wheels", wheel_cylinders(rr, self.vehicle, self._wheels, info))
        self._lidar = None
        if step % self.config.lidar_every_k == 0 and "points" in obs:
            points, self._lidar = lidar_points(rr, self.config, obs, info, position, quat)
            rec.log("world/lidar/semantic", points)
        contacts = contact_points(rr, self.vehicle, info)
        if contacts is not None:
            rec.log("world/contacts", contacts)
        for path, value in plot_scalars(info, reward):
            self._scalar(path, value)
        for text, level in events(info):
            rec.log("events", rr.TextLog(text, level=level))

    def _scalar(self, path: str, value: Any) -> None:
        self.rec.log(path, self._rr.Scalars(np.atleast_1d(np.asarray(value, dtype=np.float64))))

    def _set_or_clear(self, path: str, archetype: Any | None) -> None:
        """Log ``archetype`` to ``path``, or clear ``path`` if it had data and now has none."""
        if archetype is not None:
            self.rec.log(path, archetype)
            self._present.add(path)
        elif path in self._present:
            self.rec.log(path, self._rr.Clear(recursive=False))
            self._present.discard(path)

    def _log_debug(self, debug: Mapping[str, Any] | None) -> None:
        debug = debug or {}
        check_debug_keys(debug)
        rr, terrain = self._rr, self.terrain
        scores = debug.get("point_scores")
        if scores is not None:
            # No scan logged at this step (lidar_every_k): the last one stays on screen.
            if self._lidar is not None:
                radius = self.config.lidar_point_radius_m
                self.rec.log(
                    "world/lidar/predicted", predicted_points(rr, self._lidar, scores, radius)
                )
            self._present.add("world/lidar/predicted")
        else:
            self._set_or_clear("world/lidar/predicted", None)
        costmap = debug.get("costmap")
        self._set_or_clear(
            "world/costmap", None if costmap is None else costmap_mesh(rr, terrain, costmap)
        )
        with_rollouts = debug.get("rollouts") is not None and self.config.max_rollouts > 0
        self._set_or_clear(
            "world/plan/rollouts",
            rollout_strips(rr, terrain, debug, self.config.max_rollouts) if with_rollouts else None,
        )
        plan = debug.get("plan")
        self._set_or_clear(
            "world/plan/chosen", None if plan is None else plan_strip(rr, terrain, plan)
        )
        for name, value in (debug.get("costs") or {}).items():
            self._scalar(f"plots/costs/{name}", float(value))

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
