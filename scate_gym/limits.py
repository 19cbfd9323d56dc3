"""A vehicle's physical limits, measured in the simulator: the steepest ramp it can climb.

ScaTE learns each vehicle's *own* traversability, so a vehicle-blind ground truth (every
terrain point traversable for every vehicle) counts a weak vehicle's correct refusals as
misses. This module measures, with the same PyBullet world the benchmark drives in, how steep
a planar ramp a vehicle climbs, so that an evaluation can mark the terrain beyond that limit
(:mod:`scate_model.learn.evaluate`'s vehicle-aware rates).

The trial (:func:`climb_trial`): a straight planar ramp of ``angle_deg`` in +x, its foot and
crest rounded by a gaussian of 0.3 m as the scene slopes are (:mod:`scate_gym.terrain`), the
scene friction (1.0). The vehicle starts at rest ``run_up_m`` before the foot, facing up the
ramp, settles on its brakes, then drives at full throttle, wheel straight. It *climbs* when its
chassis reaches ``rise_m`` up the ramp within the time limit without rolling over, touching the
ground with the chassis, or sliding back. :func:`max_climb_angle_deg` bisects the angle.

:func:`climb_limit_deg` is the measured limit that :mod:`scate_gym.ground_truth` uses: the
from-rest figure (``run_up_m = 0``), taken from :data:`SHIPPED_CLIMB_DEG` for a shipped vehicle
whose physics are unchanged, else from a cache file keyed by :func:`spec_digest`, else measured
once (about a minute of one core) and written to that cache.

Frames: world x along the ramp (uphill), z up; heights in metres, angles in degrees.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter

from scate_gym import __version__
from scate_gym.io import atomic_write_json
from scate_gym.io import cache_dir as _cache_root
from scate_gym.provenance import run_header
from scate_gym.semantics import SemanticClass
from scate_gym.terrain import _SLOPE_ROUNDING_M, Pose2D, Terrain
from scate_gym.vehicle import GRAVITY_MPS2, VehicleSpec, load_vehicle, vehicle_names
from scate_gym.world import World, WorldConfig, end_event

__all__ = [
    "SHIPPED_CLIMB_DEG",
    "ClimbTrial",
    "cache_dir",
    "climb_limit_deg",
    "climb_trial",
    "drive_torque_bound_deg",
    "main",
    "max_climb_angle_deg",
    "ramp_terrain",
    "spec_digest",
]

SHIPPED_CLIMB_DEG: dict[str, float] = {
    "bf00c302a15567fe": 16.4453125,  # compact_car
    "d5d463ec79a215df": 21.8203125,  # suv
    "9b455a81268ca2f1": 16.4453125,  # offroad_6x6
}
"""Steepest ramp climbed from rest [deg] (``benchmarks/results/vehicles/limits.json``,
``run_up_m = 0``), keyed by :func:`spec_digest` of the shipped vehicle TOML it was measured on.
Editing a shipped vehicle's physics changes its digest, so its limit is measured again."""

_NOT_PHYSICAL = ("name", "color_rgba", "lidar_mount_m")
"""Spec fields that do not change how the vehicle drives; :func:`spec_digest` leaves them out."""


@dataclass(frozen=True)
class ClimbTrial:
    """The outcome of one :func:`climb_trial`.

    Attributes:
        angle_deg: the ramp's angle [deg].
        climbed: the chassis rose ``rise_m`` within the time limit, upright.
        reached_m: the highest chassis rise above its start [m].
        time_s: simulated time until it climbed, or the time limit [s].
        end: why it stopped early (``end_event``'s reason, ``"chassis_strike"``,
            ``"slid_back"``), or None.
    """

    angle_deg: float
    climbed: bool
    reached_m: float
    time_s: float
    end: str | None


def ramp_terrain(
    angle_deg: float, *, rise_m: float, run_up_m: float, cell_m: float = 0.1
) -> Terrain:
    """A flat approach, a planar ramp of ``angle_deg`` rising ``rise_m + 1`` m, a plateau.

    The foot of the ramp is at x = 0; the approach is ``run_up_m + 8`` m long, the plateau
    10 m, the map 12 m wide (y in [-6, 6]). Class SLOPE on the ramp, GROUND elsewhere.
    """
    if not 0.0 < angle_deg < 80.0:
        raise ValueError(f"angle_deg must be in (0, 80) [deg], got {angle_deg}")
    if not rise_m > 0 or not run_up_m >= 0:
        raise ValueError(f"rise_m must be > 0 and run_up_m >= 0, got {rise_m}, {run_up_m}")
    height = rise_m + 1.0
    ramp = height / math.tan(math.radians(angle_deg))
    x0 = -(run_up_m + 8.0)
    nx = math.ceil((ramp + 10.0 - x0) / cell_m) + 1
    ny = round(12.0 / cell_m) + 1
    x = x0 + cell_m * np.arange(nx)
    profile = np.clip(x * math.tan(math.radians(angle_deg)), 0.0, height)
    profile = gaussian_filter(profile, _SLOPE_ROUNDING_M / cell_m, mode="nearest")
    heights = np.tile(profile, (ny, 1)).astype(np.float64)
    classes = np.full((ny, nx), int(SemanticClass.GROUND), np.int8)
    classes[:, (x > 0.0) & (x < ramp)] = int(SemanticClass.SLOPE)
    start = Pose2D(-run_up_m, 0.0, 0.0)
    return Terrain(
        name=f"ramp_{angle_deg:g}deg",
        seed=0,
        heights_m=heights,
        classes=classes,
        cell_size_m=cell_m,
        x_min_m=x0,
        y_min_m=-6.0,
        obstacles=(),
        start=start,
        goal=Pose2D(ramp + 5.0, 0.0),
        goal_radius_m=1.0,
    )


def climb_trial(
    spec: VehicleSpec,
    angle_deg: float,
    *,
    rise_m: float = 4.0,
    run_up_m: float = 0.0,
    time_limit_s: float = 40.0,
    config: WorldConfig | None = None,
) -> ClimbTrial:
    """Drive ``spec`` at full throttle up a ramp of ``angle_deg`` (module docstring).

    Args:
        spec: the vehicle.
        angle_deg: ramp angle in (0, 80) [deg].
        rise_m: the chassis rise that counts as climbed [m] (the ramp rises 1 m more). The
            default 4 m measures the sustained limit: on ramps of 1.5 m rise the suv and the
            6x6 climb 4.7 and 3.0 deg above their drive-torque bound from rest, with 4 m
            they stop within 0.6 deg of it (``python -m scate_gym.limits --vehicle suv
            offroad_6x6 --run-up-m 0 --rise-m 1.5`` against ``python -m scate_gym.limits``;
            ``benchmarks/results/vehicles``).
        run_up_m: flat distance from the start (the chassis origin) to the ramp's foot [m];
            0 puts the vehicle's centre at the foot, its front wheels on the ramp.
        time_limit_s: simulated time allowed [s].
        config: simulation rates (default :class:`~scate_gym.world.WorldConfig`).
    """
    terrain = ramp_terrain(angle_deg, rise_m=rise_m, run_up_m=run_up_m)
    world = World(terrain, spec, config)
    try:
        state = world.reset_vehicle(terrain.start)
        z0 = float(state.position_m[2])
        best, steps = 0.0, round(time_limit_s * world.config.control_hz)
        action = np.array([1.0, 0.0])
        for i in range(steps):
            state = world.step(action)
            rise = float(state.position_m[2]) - z0
            best = max(best, rise)
            t = (i + 1) / world.config.control_hz
            end = end_event(state, terrain)
            if end is None and state.chassis_strike:
                end = "chassis_strike"
            if end is None and best > 0.3 and rise < best - 0.3:
                end = "slid_back"  # fell 0.3 m below its highest point: it will not climb
            if end is not None:
                return ClimbTrial(angle_deg, False, best, t, end)
            if rise >= rise_m:
                return ClimbTrial(angle_deg, True, best, t, None)
        return ClimbTrial(angle_deg, False, best, time_limit_s, None)
    finally:
        world.close()


def max_climb_angle_deg(
    spec: VehicleSpec,
    *,
    low_deg: float = 2.0,
    high_deg: float = 45.0,
    resolution_deg: float = 0.5,
    **trial_kwargs,
) -> tuple[float, list[ClimbTrial]]:
    """The steepest ramp ``spec`` climbs, by bisection between ``low_deg`` and ``high_deg``.

    Assumes a vehicle that climbs a ramp climbs every gentler one (checked at the ends only).
    Returns the steepest angle that was climbed (``low_deg`` when it climbs none of the tried
    ones; ``high_deg`` when it climbs that) to within ``resolution_deg``, and every trial.

    Raises:
        ValueError: ``low_deg >= high_deg`` or a resolution <= 0.
    """
    if not 0.0 < low_deg < high_deg or not resolution_deg > 0:
        raise ValueError(
            f"need 0 < low_deg < high_deg and resolution_deg > 0, got {low_deg}, {high_deg}, "
            f"{resolution_deg}"
        )
    trials = [climb_trial(spec, high_deg, **trial_kwargs)]
    if trials[-1].climbed:
        return high_deg, trials
    trials.append(climb_trial(spec, low_deg, **trial_kwargs))
    if not trials[-1].climbed:
        return low_deg, trials
    lo, hi = low_deg, high_deg
    while hi - lo > resolution_deg:
        mid = 0.5 * (lo + hi)
        trials.append(climb_trial(spec, mid, **trial_kwargs))
        lo, hi = (mid, hi) if trials[-1].climbed else (lo, mid)
    return lo, trials


def drive_torque_bound_deg(spec: VehicleSpec) -> float:
    """The steepest grade the drive torque can hold the vehicle on at rest [deg]:
    ``asin(drive_torque / (wheel_radius * mass * g))``, 90 when the torque exceeds the weight.
    Traction and rolling resistance only lower it."""
    ratio = spec.drive_torque_nm / (spec.wheel_radius_m * spec.mass_kg * GRAVITY_MPS2)
    return math.degrees(math.asin(min(1.0, ratio)))


def spec_digest(spec: VehicleSpec) -> str:
    """The first 16 hex digits of the sha256 of ``spec``'s physical fields (all but its name,
    colour and LiDAR mount), as sorted JSON: two TOMLs that drive alike share a digest."""
    fields = {k: v for k, v in asdict(spec).items() if k not in _NOT_PHYSICAL}
    text = json.dumps(fields, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def cache_dir() -> Path:
    """Where measured limits are cached: :func:`scate_gym.io.cache_dir`'s ``limits``
    sub-folder."""
    return _cache_root("limits")


def climb_limit_deg(spec: VehicleSpec, *, measure: bool = True) -> float:
    """The steepest ramp ``spec`` climbs from rest [deg] (:func:`max_climb_angle_deg`, defaults).

    Looked up in :data:`SHIPPED_CLIMB_DEG`, then in ``cache_dir() / f"{spec_digest(spec)}.json"``;
    otherwise measured (about 10 climb trials, 20-60 s of one core) and cached atomically.

    Raises:
        LookupError: not known and ``measure`` is False.
    """
    digest = spec_digest(spec)
    if digest in SHIPPED_CLIMB_DEG:
        return SHIPPED_CLIMB_DEG[digest]
    path = cache_dir() / f"{digest}.json"
    try:
        return float(json.loads(path.read_text())["max_climb_deg"])
    except (OSError, ValueError, KeyError, TypeError):
        pass  # absent or unreadable: measure again
    if not measure:
        raise LookupError(
            f"no measured climb limit for vehicle {spec.name!r} (digest {digest}); call "
            "climb_limit_deg(spec) with measure=True or run python -m scate_gym.limits"
        )
    angle, trials = max_climb_angle_deg(spec)
    payload = {
        "vehicle": spec.name,
        "digest": digest,
        "max_climb_deg": angle,
        "run_up_m": 0.0,
        "version": __version__,
        "trials": [asdict(t) for t in trials],
    }
    atomic_write_json(path, payload)
    return angle


def main(argv: list[str] | None = None) -> int:
    """``python -m scate_gym.limits [--vehicle V ...] [--run-up-m 0 5] [--json FILE]``: the
    steepest ramp each vehicle climbs from each run-up, and its drive-torque bound."""
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(prog="python -m scate_gym.limits", description=main.__doc__)
    p.add_argument("--vehicle", nargs="+", default=vehicle_names(), help="names or TOML paths")
    p.add_argument("--run-up-m", nargs="+", type=float, default=[0.0, 5.0])
    p.add_argument("--rise-m", type=float, default=4.0)
    p.add_argument("--resolution-deg", type=float, default=0.5)
    p.add_argument("--json", type=Path, help="write the results here (atomically)")
    args = p.parse_args(argv)
    rows = []
    for name in args.vehicle:
        spec = load_vehicle(name)
        for run_up in args.run_up_m:
            t0 = time.perf_counter()
            angle, trials = max_climb_angle_deg(
                spec, resolution_deg=args.resolution_deg, rise_m=args.rise_m, run_up_m=run_up
            )
            rows.append(
                {
                    "vehicle": spec.name,
                    "run_up_m": run_up,
                    "rise_m": args.rise_m,
                    "max_climb_deg": angle,
                    "drive_torque_bound_deg": drive_torque_bound_deg(spec),
                    "trials": [asdict(t) for t in trials],
                    "wall_s": time.perf_counter() - t0,
                }
            )
            r = rows[-1]
            print(
                f"{spec.name:12s} run-up {run_up:4.1f} m: climbs {angle:5.1f} deg "
                f"(drive-torque bound {r['drive_torque_bound_deg']:5.1f} deg, "
                f"{len(trials)} trials, {r['wall_s']:.0f} s)",
                flush=True,
            )
    if args.json:
        payload = {
            **run_header(argv),
            "command": ["python", "-m", "scate_gym.limits", *argv],
            "version": __version__,
            "results": rows,
        }
        atomic_write_json(args.json, payload)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
