"""One collection run: a fresh world, the explorer driving, scans fused, wheel tracks kept.

A run is a pure function of (terrain, vehicle, config, run seed): it builds its own
:class:`~scate_gym.world.World`, so runs are independent and a resumed collection reproduces
an uninterrupted one exactly.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scate_gym.collect.explorer import Explorer, ExplorerConfig
from scate_gym.collect.mapping import PoseDrift, VoxelMap, merge_voxel_maps
from scate_gym.lidar import Lidar, LidarConfig
from scate_gym.semantics import NO_HIT
from scate_gym.terrain import Terrain
from scate_gym.vehicle import VehicleSpec
from scate_gym.world import VehicleState, World, WorldConfig, end_event

__all__ = ["STALL_SPEED_MPS", "RunConfig", "RunRecord", "collect_run", "stuck_on_chassis"]

STALL_SPEED_MPS = 0.3
"""Below this forward speed [m/s] a vehicle is stalled: with its chassis on the ground, one step
of being stranded (:attr:`RunConfig.strand_reset_s`); with the throttle open, part of the
labelling's stall rule (:func:`scate_gym.collect.labelling.unsafe_steps`)."""


@dataclass(frozen=True)
class RunConfig:
    """What one run does."""

    duration_s: float = 60.0
    """Simulated time per run [s]."""
    scan_hz: float = 2.0
    """LiDAR scans fused per simulated second [Hz]."""
    voxel_m: float = 0.1
    drift_m_per_sqrt_m: float = 0.0
    drift_deg_per_sqrt_m: float = 0.0
    control_hz: int = 10
    explorer: ExplorerConfig = field(default_factory=ExplorerConfig)
    strand_reset_s: float | None = 5.0
    """A vehicle stranded this long (a chassis strike on every step, slower than
    :data:`STALL_SPEED_MPS`: high-centred on a bump, say, which backing up does not undo) is
    put down at a random free pose, as after a collision (event ``stranded``) [s]; ``None``:
    never, so that a stranded vehicle sits out the rest of its run. The contacts before it keep
    their labels; the labelling rule (``safe_positives``) decides about those."""

    def __post_init__(self) -> None:
        r = self.strand_reset_s
        if r is not None:
            if isinstance(r, bool) or not isinstance(r, (int, float)) or r <= 0:
                raise ValueError(f"strand_reset_s must be a number > 0 [s] or None, got {r!r}")
            object.__setattr__(self, "strand_reset_s", float(r))
        if self.duration_s <= 0 or self.scan_hz <= 0 or self.voxel_m <= 0:
            raise ValueError("duration_s, scan_hz and voxel_m must be > 0")
        if self.scan_hz > self.control_hz:
            raise ValueError(f"scan_hz ({self.scan_hz}) must not exceed control_hz")


@dataclass
class RunRecord:
    """The outcome of one run. Per-step arrays have ``T`` rows (control steps), per-wheel ``W``.

    ``segment`` numbers the episodes within the run: the explorer restarts after a rollover,
    collision, leaving the map or being stranded, and wheel tracks must not be joined across a
    restart.
    """

    voxels: VoxelMap
    contact_xyz: np.ndarray
    """(T, W, 3) float64 wheel contact points in the (drifted) map frame [m]."""
    in_contact: np.ndarray
    """(T, W) bool."""
    force_mean_n: np.ndarray
    """(T, W) period-mean vertical wheel force [N]."""
    force_peak_n: np.ndarray
    """(T, W) filtered peak vertical wheel force [N]."""
    imu_peak_z_mps2: np.ndarray
    """(T,) largest |vertical acceleration| in the period [m/s^2]."""
    speed_mps: np.ndarray
    """(T,) forward speed [m/s]."""
    heading_rad: np.ndarray
    """(T,) yaw in the map frame [rad]."""
    chassis_strike: np.ndarray
    """(T,) bool."""
    segment: np.ndarray
    """(T,) int32 episode number within the run."""
    events: list[str]
    """Why each episode but the last ended: rollover, collision, out_of_bounds,
    physics_diverged, stranded."""
    sim_time_s: float


def collect_run(
    terrain: Terrain,
    vehicle: VehicleSpec,
    lidar: LidarConfig,
    config: RunConfig,
    seed: np.random.SeedSequence,
    *,
    start_at_scene_start: bool,
    progress: Callable[[float], None] | None = None,
    record: str | Path | None = None,
) -> RunRecord:
    """Drive one run and return what it saw and felt.

    Args:
        seed: the run's seed; it alone decides start pose, targets, speeds, noise, drift.
        start_at_scene_start: begin at the scene's start pose (else a random free pose).
        progress: called with the simulated seconds of each control step.
        record: also write the run to this Rerun ``.rrd`` file (needs the ``viz`` extra); the
            recorder only reads what the run observes, so the data is the same either way.
    """
    explorer_seed, noise_seed, drift_seed = seed.spawn(3)
    explorer = Explorer(terrain, vehicle, np.random.default_rng(explorer_seed), config.explorer)
    noise_rng = np.random.default_rng(noise_seed)
    drift = PoseDrift(
        config.drift_m_per_sqrt_m, config.drift_deg_per_sqrt_m, np.random.default_rng(drift_seed)
    )
    sensor = Lidar(lidar)
    world = World(terrain, vehicle, WorldConfig(control_hz=config.control_hz))
    steps = round(config.duration_s * config.control_hz)
    scan_every = max(1, round(config.control_hz / config.scan_hz))
    dt = 1.0 / config.control_hz
    n = vehicle.num_wheels
    rec = {
        "contact_xyz": np.zeros((steps, n, 3)),
        "in_contact": np.zeros((steps, n), bool),
        "force_mean_n": np.zeros((steps, n)),
        "force_peak_n": np.zeros((steps, n)),
        "imu_peak_z_mps2": np.zeros(steps),
        "speed_mps": np.zeros(steps),
        "heading_rad": np.zeros(steps),
        "chassis_strike": np.zeros(steps, bool),
        "segment": np.zeros(steps, np.int32),
    }
    recorder = None
    if record is not None:
        from scate_gym.recording import EpisodeRecorder

        recorder = EpisodeRecorder(
            record, terrain, vehicle, recording_name=f"collect {vehicle.name} {terrain.name}"
        )
    maps: list[VoxelMap] = []
    pending_pts: list[np.ndarray] = []
    pending_cls: list[np.ndarray] = []
    events: list[str] = []
    try:
        pose = terrain.start if start_at_scene_start else explorer.random_free_pose()
        state = world.reset_vehicle(pose)
        if recorder is not None:
            recorder.log_reset({}, _info(state))
        segment = 0
        strand_steps = None if config.strand_reset_s is None else round(config.strand_reset_s / dt)
        stranded = 0
        for t in range(steps):
            yaw = float(state.rpy_rad[2])
            action = explorer.act(
                float(state.position_m[0]), float(state.position_m[1]), yaw, state.speed_mps, dt
            )
            before = state.position_m[:2].copy()
            if recorder is not None:
                recorder.log_agent(action=action)
            state = world.step(action)
            obs: dict[str, np.ndarray] = {}
            info = _info(state) if recorder is not None else {}
            drift.advance(float(np.linalg.norm(state.position_m[:2] - before)))
            centre = state.position_m[:2]
            rec["contact_xyz"][t] = drift.apply(state.wheel_contact_point_m, centre)
            rec["in_contact"][t] = state.wheel_in_contact
            rec["force_mean_n"][t] = state.wheel_force_mean_n
            rec["force_peak_n"][t] = state.wheel_force_peak_n
            rec["imu_peak_z_mps2"][t] = state.imu_accel_peak_z_mps2
            rec["speed_mps"][t] = state.speed_mps
            rec["heading_rad"][t] = math.remainder(state.rpy_rad[2] + drift.yaw, math.tau)
            rec["chassis_strike"][t] = state.chassis_strike
            rec["segment"][t] = segment
            event = end_event(state, terrain)
            stranded = stranded + 1 if stuck_on_chassis(state) else 0
            if event is None and strand_steps is not None and stranded >= strand_steps:
                event = "stranded"
            if event is None and t % scan_every == 0:
                scan = sensor.scan(world, noise_rng)
                keep = scan.hit & (scan.semantic != NO_HIT)
                pending_pts.append(drift.apply(scan.points_world[keep], centre))
                pending_cls.append(scan.semantic[keep])
                if recorder is not None:
                    obs = {"points": scan.points_sensor, "mask": scan.hit}
                    info.update(lidar_points_world=scan.points_world, lidar_semantic=scan.semantic)
                if len(pending_pts) >= 16:
                    maps.append(_flush(pending_pts, pending_cls, config.voxel_m))
            if recorder is not None:
                recorder.log_step(obs, info | {"outcome": event or "running"})
            if event is not None:
                # Keep the record up to the event. Before a collision the wheels were beside
                # the obstacle: drop their last second of contacts so that no point on it can
                # become positive.
                back = round(config.control_hz) if event == "collision" else 0
                rec["in_contact"][max(0, t - back) : t + 1] = False
                events.append(event)
                stranded = 0
                explorer.reset()
                state = world.reset_vehicle(explorer.random_free_pose())
                segment += 1
            if progress is not None:
                progress(dt)
    finally:
        world.close()
        if recorder is not None:
            recorder.close()
    if pending_pts:
        maps.append(_flush(pending_pts, pending_cls, config.voxel_m))
    return RunRecord(
        voxels=merge_voxel_maps(maps),
        events=events,
        sim_time_s=steps * dt,
        **rec,
    )


def stuck_on_chassis(state: VehicleState) -> bool:
    """Whether the chassis touches the terrain while the vehicle is slower than
    :data:`STALL_SPEED_MPS` (one step of being stranded)."""
    return bool(state.chassis_strike) and abs(state.speed_mps) < STALL_SPEED_MPS


def _info(state: VehicleState) -> dict:
    """The env-style ``info`` of a state, for the recorder."""
    return {f.name: getattr(state, f.name) for f in dataclasses.fields(state)} | {
        "speed_mps": state.speed_mps
    }


def _flush(points: list[np.ndarray], classes: list[np.ndarray], voxel_m: float) -> VoxelMap:
    vm = VoxelMap.from_points(np.concatenate(points), np.concatenate(classes), voxel_m)
    points.clear()
    classes.clear()
    return vm
