"""Validation of :mod:`scate_gym.ground_truth` by driving: does the label predict the crossing?

Each *trial* puts one feature on flat ground (:func:`trial_terrain`): a bump of one shape, a
ridge across the path, a pothole, a plateau with planar ramps, or a rough patch. The vehicle
starts at rest 12 m before the feature's centre, facing it (+x), and drives straight across
at ``speed_mps`` with a speed-held, line-held controller (:func:`drive_across`). The feature
lies either on the centreline (between the wheel tracks) or under the left wheels (``side``).

Outcome: the crossing *fails* on a chassis strike (``state.chassis_strike``), a stall (less
than 0.3 m of progress in 3 s), an ``end_event`` (rollover, collision, ...) or the time limit;
it *succeeds* when the vehicle's centre reaches the far side (the feature's far edge plus half
the vehicle's length plus 1 m).

Label: the crossing is *traversable* iff every pose of it (the vehicle centre every cell
from the start to the far side, heading 0) passes :func:`scate_gym.ground_truth.pose_reasons`
as one path driven at the crossing speed (``path=True``: the chassis in the ride model's
driven pose), the checks the cell label of :func:`scate_gym.ground_truth.ground_truth` is
built from. The cell reduction (every vertex under the wheels' straight tracks
``traversable``, :func:`track_label`) is recorded too; it cannot see a bump between the
tracks, which strikes the chassis with no wheel touching it, so it is not the figure of
agreement.

Three fixed grids of feature sizes (:data:`GRIDS`): ``tune`` and ``confirm`` (the label's
constants were set on them) and ``holdout`` (other sizes and seed, driven after they were
fixed; its agreement is the figure that counts). Every size runs from clearly easy to clearly
impossible for the shipped vehicles.

``python -m scate_gym.ground_truth_check [--vehicle V ...] [--grid tune confirm holdout]
[--jobs N] [--json FILE] [--out DIR] [--outcomes FILE ...]`` runs the trials and writes the
agreement tables; ``--outcomes`` reuses the driving outcomes of earlier ``--json`` files (they
do not depend on the label) and labels every trial afresh.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from scate_gym import __version__
from scate_gym.ground_truth import VehicleLimits, ground_truth, pose_reasons, vehicle_limits
from scate_gym.io import atomic_write_json, atomic_write_text
from scate_gym.provenance import run_header
from scate_gym.terrain import generate
from scate_gym.terrain_spec import (
    BaseSpec,
    BumpGroup,
    BumpSpec,
    PotholeGroup,
    PotholeSpec,
    RoughSpec,
    SceneSpec,
    SlopeSpec,
)
from scate_gym.terrain_types import Terrain
from scate_gym.vehicle import VehicleSpec, load_vehicle, vehicle_names
from scate_gym.world import World, end_event

__all__ = [
    "CLASSES",
    "GRIDS",
    "Feature",
    "TrialResult",
    "agreement_table",
    "drive_across",
    "features",
    "main",
    "run_trial",
    "track_label",
    "trial_label",
    "trial_terrain",
]

CLASSES = ("bump", "ridge", "pothole", "slope", "rough")
"""Feature classes of the trials (a bump's shape is in its name: cosine, gaussian, mound)."""
_RUN_UP_M = 12.0
_STALL_S = 3.0
_STALL_M = 0.3


@dataclass(frozen=True)
class Feature:
    """One feature of a trial, centred on the origin unless ``side``.

    Attributes:
        kind: one of :data:`CLASSES`.
        size_m: bump / ridge height, pothole depth, ramp rise, rough amplitude [m].
        radius_m: bump radius, ridge half-width, pothole radius, rough semi-axis [m]; for a
            slope the ramp angle [deg].
        shape: bump or ridge shape (``cosine``, ``gaussian``, ``mound``), else ``""``.
        side: under the left wheel track (True) or on the centreline (False).
        seed: the terrain seed (rough patches' noise).
        feature_m: rough patches' lump size [m].
    """

    kind: str
    size_m: float
    radius_m: float
    shape: str = ""
    side: bool = False
    seed: int = 0
    feature_m: float = 0.5

    def __post_init__(self) -> None:
        if self.kind not in CLASSES:
            raise ValueError(f"kind {self.kind!r}: use one of {list(CLASSES)}")

    @property
    def name(self) -> str:
        shape = f"_{self.shape}" if self.shape else ""
        side = "_side" if self.side else ""
        return f"{self.kind}{shape}_{self.size_m:g}_{self.radius_m:g}{side}_s{self.seed}"

    def extent_m(self) -> float:
        """Half length of the feature along x [m]."""
        if self.kind == "slope":
            return 2.0 + self.size_m / math.tan(math.radians(self.radius_m)) + 1.0
        if self.kind == "rough":
            return 1.3 * self.radius_m
        if self.kind == "ridge":
            return self.radius_m
        return self.radius_m


def _bump_radius(shape: str, height: float, radius: float) -> float:
    """The radius grown, as :class:`~scate_gym.terrain_spec.BumpGroup` does, so that no flank
    is steeper than its ``max_slope_deg``."""
    steepest = BumpGroup._STEEPEST[shape]
    return max(radius, steepest * height / math.tan(math.radians(BumpGroup.max_slope_deg)))


def _pothole_radius(depth: float, radius: float) -> float:
    least = math.pi / 2 * depth / math.tan(math.radians(PotholeGroup.max_slope_deg))
    return max(radius, least)


def trial_terrain(feature: Feature, spec: VehicleSpec, cell_m: float = 0.1) -> Terrain:
    """Flat ground, ``feature`` at x = 0 (under the left wheel track when ``feature.side``),
    the start ``12 m`` before it facing +x, the goal on the far side (module docstring)."""
    y = 0.5 * spec.track_m if feature.side else 0.0
    reach = feature.extent_m()
    far = reach + 0.5 * spec.chassis_size_m[0] + 1.0
    half_x = math.ceil(max(_RUN_UP_M, far) + 6.0)
    half_y = math.ceil(max(7.0, reach + 3.0 if feature.kind != "slope" else 10.0))
    f = feature
    kw: dict = {}
    if f.kind == "bump":
        kw["bumps"] = (
            BumpSpec((0.0, y), f.size_m, _bump_radius(f.shape, f.size_m, f.radius_m), f.shape),
        )
    elif f.kind == "ridge":
        r = _bump_radius(f.shape, f.size_m, f.radius_m)
        kw["bumps"] = (BumpSpec((0.0, 0.0), f.size_m, r, f.shape, length_m=6.0, yaw_deg=90.0),)
    elif f.kind == "pothole":
        kw["potholes"] = (PotholeSpec((0.0, y), f.size_m, _pothole_radius(f.size_m, f.radius_m)),)
    elif f.kind == "slope":
        kw["slopes"] = (SlopeSpec((0.0, 0.0), f.size_m, f.radius_m, top_m=(4.0, 8.0)),)
    else:
        radius = (f.radius_m, f.radius_m)
        kw["rough"] = (RoughSpec((0.0, y), radius, f.size_m, feature_m=f.feature_m),)
    scene = SceneSpec(
        name=f.name,
        size_m=(2.0 * half_x, 2.0 * half_y),
        start=(-_RUN_UP_M, 0.0, 0.0),
        goal=(far, 0.0),
        goal_radius_m=1.0,
        cell_size_m=cell_m,
        layout_seed=f.seed,
        clearance_m=1.0,
        base=BaseSpec(wavelengths_m=()),
        **kw,
    )
    return generate(scene, f.seed)


@dataclass(frozen=True)
class TrialResult:
    """One crossing: what happened and what the label predicted.

    Attributes:
        vehicle, feature (its name), kind, shape, side, size_m, radius_m: the trial.
        succeeded: the vehicle reached the far side.
        end: why it failed (``chassis_strike``, ``stall``, ``timeout`` or an ``end_event``
            reason), else None.
        progress_m: the furthest x its centre reached [m].
        time_s: simulated time [s].
        label: every pose of the route passes the ground truth's checks.
        track_label: every vertex under the wheel tracks is ``traversable``.
        blocking: how many poses fail; reasons: their reason codes.
        wall_s: wall time of the trial [s].
    """

    vehicle: str
    feature: str
    kind: str
    shape: str
    side: bool
    size_m: float
    radius_m: float
    succeeded: bool
    end: str | None
    progress_m: float
    time_s: float
    label: bool
    track_label: bool
    blocking: int
    reasons: tuple[int, ...]
    wall_s: float

    @property
    def agrees(self) -> bool:
        return self.succeeded == self.label


def drive_across(
    world: World, goal_x_m: float, *, speed_mps: float = 2.5, time_limit_s: float | None = None
) -> tuple[bool, str | None, float, float]:
    """Drive ``world``'s vehicle from its start along y = 0 in +x until its centre passes
    ``goal_x_m`` [m]: throttle ``1.5 (v_ref - v) + 0.15``, steer ``-(1.5 yaw + 0.3 y)``.

    Returns:
        (succeeded, end reason or None, furthest x [m], simulated time [s]).
    """
    terrain = world.terrain
    state = world.reset_vehicle(terrain.start)
    x0 = float(state.position_m[0])
    if time_limit_s is None:
        time_limit_s = (goal_x_m - x0) / (0.4 * speed_mps) + 10.0
    hz = world.config.control_hz
    window = round(_STALL_S * hz)
    xs: list[float] = []
    best = x0
    for n in range(round(time_limit_s * hz)):
        x, y = float(state.position_m[0]), float(state.position_m[1])
        yaw = float(state.rpy_rad[2])
        throttle = float(np.clip(1.5 * (speed_mps - state.speed_mps) + 0.15, -1.0, 1.0))
        steer = float(np.clip(-(1.5 * yaw + 0.3 * y), -1.0, 1.0))
        state = world.step(np.array([throttle, steer]))
        x = float(state.position_m[0])
        best = max(best, x)
        t = (n + 1) / hz
        end = end_event(state, terrain)
        if end is None and state.chassis_strike:
            end = "chassis_strike"
        xs.append(x)
        if end is None and len(xs) > window and x - xs[-1 - window] < _STALL_M:
            end = "stall"
        if end is not None:
            return False, end, best, t
        if x >= goal_x_m:
            return True, None, best, t
    return False, "timeout", best, time_limit_s


def trial_label(
    terrain: Terrain, spec: VehicleSpec, limits: VehicleLimits | None = None
) -> tuple[bool, int, tuple[int, ...]]:
    """The ground truth's verdict on the straight crossing of ``terrain``: (every pose of the
    vehicle along it, centre every cell from the start to the goal at heading 0, passes
    :func:`~scate_gym.ground_truth.pose_reasons`; how many do not; their distinct reasons)."""
    cell = terrain.cell_size_m
    x = np.arange(terrain.start.x_m, terrain.goal.x_m + 0.5 * cell, cell)
    poses = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    reasons = pose_reasons(terrain, spec, poses, limits, path=True)
    bad = reasons != 0
    return not bad.any(), int(bad.sum()), tuple(sorted({int(r) for r in reasons[bad]}))


def track_label(
    terrain: Terrain, spec: VehicleSpec, limits: VehicleLimits | None = None
) -> tuple[bool, int, tuple[int, ...]]:
    """The cell reduction: (every vertex under a wheel track from the start to the goal is
    ``traversable`` in :func:`~scate_gym.ground_truth.ground_truth`, how many are not, their
    distinct reason codes)."""
    truth = ground_truth(terrain, spec, limits)
    cell = terrain.cell_size_m
    x = np.arange(terrain.start.x_m, terrain.goal.x_m + 0.5 * spec.chassis_size_m[0], cell)
    wheel_y = np.unique(np.asarray(spec.wheel_positions_m)[:, 1])
    xx, yy = np.meshgrid(x, wheel_y)
    ok = truth.at(xx, yy)
    ny, nx = truth.traversable.shape
    j = np.clip(np.rint((xx - truth.x_min_m) / cell).astype(int), 0, nx - 1)
    i = np.clip(np.rint((yy - truth.y_min_m) / cell).astype(int), 0, ny - 1)
    reasons = tuple(sorted({int(r) for r in truth.reason[i, j][~ok]}))
    return bool(ok.all()), int((~ok).sum()), reasons


def run_trial(
    vehicle: str | Path,
    feature: Feature,
    *,
    speed_mps: float = 2.5,
    outcome: dict | None = None,
) -> TrialResult:
    """Build the trial terrain, label it, drive it (module docstring).

    ``outcome``: a row of an earlier run of the same trial (``succeeded``, ``end``,
    ``progress_m``, ``time_s``) to reuse instead of driving; the label is computed afresh.
    """
    t0 = time.perf_counter()
    spec = load_vehicle(vehicle)
    terrain = trial_terrain(feature, spec)
    limits = replace(vehicle_limits(spec), speed_mps=speed_mps)
    label, blocking, reasons = trial_label(terrain, spec, limits)
    track, _, _ = track_label(terrain, spec, limits)
    if outcome is not None:
        ok, end = bool(outcome["succeeded"]), outcome["end"]
        best, t = float(outcome["progress_m"]), float(outcome["time_s"])
    else:
        world = World(terrain, spec)
        try:
            ok, end, best, t = drive_across(world, terrain.goal.x_m, speed_mps=speed_mps)
        finally:
            world.close()
    return TrialResult(
        vehicle=spec.name,
        feature=feature.name,
        kind=feature.kind,
        shape=feature.shape,
        side=feature.side,
        size_m=feature.size_m,
        radius_m=feature.radius_m,
        succeeded=ok,
        end=end,
        progress_m=best,
        time_s=t,
        label=label,
        track_label=track,
        blocking=blocking,
        reasons=reasons,
        wall_s=time.perf_counter() - t0,
    )


# The grids, fixed before any outcome was seen. (kind: sizes, radii / angles, shapes, sides)
GRIDS: dict[str, dict] = {
    "tune": {
        "seed": 0,
        "bump": ((0.1, 0.25, 0.4, 0.55), (1.5,)),
        "ridge": ((0.1, 0.2, 0.3, 0.4), (0.8,)),
        "pothole": ((0.1, 0.25, 0.4), (0.6, 1.2)),
        "slope": ((1.2,), (8.0, 14.0, 20.0, 26.0)),
        "rough": ((0.05, 0.1, 0.15, 0.2), (4.0,)),
        "rough_feature_m": 0.5,
    },
    "confirm": {
        "seed": 1,
        "bump": ((0.175, 0.325, 0.475, 0.625), (1.1,)),
        "ridge": ((0.15, 0.25, 0.35, 0.45), (0.5,)),
        "pothole": ((0.175, 0.325), (0.9, 1.5)),
        "slope": ((1.0,), (11.0, 17.0, 23.0, 29.0)),
        "rough": ((0.075, 0.125, 0.175, 0.225), (3.0,)),
        "rough_feature_m": 0.8,
    },
    "holdout": {
        "seed": 2,
        "bump": ((0.14, 0.29, 0.44, 0.59), (1.3,)),
        "ridge": ((0.125, 0.225, 0.325, 0.425), (0.65,)),
        "pothole": ((0.14, 0.29), (0.75, 1.3)),
        "slope": ((1.1,), (9.5, 15.5, 21.5, 27.5)),
        "rough": ((0.06, 0.11, 0.16, 0.21), (3.5,)),
        "rough_feature_m": 0.65,
    },
}
"""Feature sizes of each grid: bumps of 3 shapes and ridges of 2 at each height [m] and radius
(half-width) [m]; potholes at each depth and radius; ramps of each rise [m] at each angle
[deg]; rough patches of each amplitude and semi-axis [m]. Bumps and potholes are crossed on
the centreline and under the left wheels; ridges, ramps and rough patches span the path."""


def features(grid: str) -> list[Feature]:
    """The trials of ``grid`` (a :data:`GRIDS` key), in a fixed order."""
    if grid not in GRIDS:
        raise ValueError(f"unknown grid {grid!r}; valid grids are {sorted(GRIDS)}")
    g = GRIDS[grid]
    seed = g["seed"]
    out = []
    sizes, radii = g["bump"]
    for shape in ("cosine", "gaussian", "mound"):
        for h in sizes:
            for r in radii:
                for side in (False, True):
                    out.append(Feature("bump", h, r, shape, side, seed))
    sizes, radii = g["ridge"]
    for shape in ("cosine", "gaussian"):
        for h in sizes:
            for r in radii:
                out.append(Feature("ridge", h, r, shape, False, seed))
    sizes, radii = g["pothole"]
    for d in sizes:
        for r in radii:
            for side in (False, True):
                out.append(Feature("pothole", d, r, "", side, seed))
    sizes, angles = g["slope"]
    for h in sizes:
        for a in angles:
            out.append(Feature("slope", h, a, "", False, seed))
    sizes, radii = g["rough"]
    for amp in sizes:
        for r in radii:
            out.append(Feature("rough", amp, r, "", False, seed, g["rough_feature_m"]))
    return out


def agreement_table(results: Sequence[TrialResult]) -> list[dict]:
    """Confusion counts and agreement per (vehicle, class) and per vehicle (class ``all``).

    Each row: ``vehicle``, ``class``, ``n``, ``tt`` (labelled traversable, crossed), ``tf``
    (labelled traversable, failed), ``ft`` (labelled not, crossed), ``ff`` (labelled not,
    failed), ``agreement`` = (tt + ff) / n.
    """
    rows = []
    vehicles = list(dict.fromkeys(r.vehicle for r in results))
    for v in vehicles:
        mine = [r for r in results if r.vehicle == v]
        groups = [(c, [r for r in mine if r.kind == c]) for c in CLASSES] + [("all", mine)]
        for cls, sel in groups:
            if not sel:
                continue
            tt = sum(r.label and r.succeeded for r in sel)
            tf = sum(r.label and not r.succeeded for r in sel)
            ft = sum(not r.label and r.succeeded for r in sel)
            ff = sum(not r.label and not r.succeeded for r in sel)
            n = len(sel)
            rows.append(
                {
                    "vehicle": v,
                    "class": cls,
                    "n": n,
                    "tt": tt,
                    "tf": tf,
                    "ft": ft,
                    "ff": ff,
                    "agreement": (tt + ff) / n,
                }
            )
    return rows


def _markdown(tables: dict[str, list[dict]]) -> str:
    lines = []
    for grid, rows in tables.items():
        lines += [f"### grid `{grid}`", ""]
        lines += [
            "| vehicle | class | n | label T, crossed | label T, failed | label F, crossed "
            "| label F, failed | agreement |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for r in rows:
            name = f"**{r['class']}**" if r["class"] == "all" else r["class"]
            lines.append(
                f"| {r['vehicle']} | {name} | {r['n']} | {r['tt']} | {r['tf']} | {r['ft']} "
                f"| {r['ff']} | {100 * r['agreement']:.1f} % |"
            )
        lines.append("")
    return "\n".join(lines)


def _csv(tables: dict[str, list[dict]]) -> str:
    buf = io.StringIO()
    fields = ["grid", "vehicle", "class", "n", "tt", "tf", "ft", "ff", "agreement"]
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for grid, rows in tables.items():
        for r in rows:
            w.writerow({"grid": grid, **r, "agreement": f"{r['agreement']:.4f}"})
    return buf.getvalue()


def _run(job: tuple[str, Feature, float, dict | None]) -> TrialResult:
    vehicle, feature, speed, outcome = job
    return run_trial(vehicle, feature, speed_mps=speed, outcome=outcome)


def _outcomes(paths: Sequence[Path]) -> dict[tuple[str, str], dict]:
    """(vehicle, feature name) -> trial row, from earlier ``--json`` files."""
    rows: dict[tuple[str, str], dict] = {}
    for path in paths:
        try:
            payload = json.loads(Path(path).read_text())
            for grid_rows in payload["trials"].values():
                for r in grid_rows:
                    rows[(r["vehicle"], r["feature"])] = r
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(
                f"--outcomes {path}: not a ground_truth_check --json file ({exc})"
            ) from exc
    return rows


def main(argv: list[str] | None = None) -> int:
    """``python -m scate_gym.ground_truth_check``: drive every vehicle across every feature of
    the chosen grids, compare with the ground truth, write the tables."""
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(
        prog="python -m scate_gym.ground_truth_check", description=main.__doc__
    )
    p.add_argument("--vehicle", nargs="+", default=vehicle_names(), help="names or TOML paths")
    p.add_argument("--grid", nargs="+", default=list(GRIDS), choices=sorted(GRIDS))
    p.add_argument("--speed-mps", type=float, default=2.5)
    p.add_argument("--jobs", type=int, default=1, help="worker processes")
    p.add_argument("--limit", type=int, help="run only the first N trials of each grid")
    p.add_argument(
        "--outcomes",
        type=Path,
        nargs="+",
        default=[],
        help="--json files of earlier runs: reuse their driving outcomes (which do not depend "
        "on the label), drive only the trials they lack, label every trial afresh",
    )
    p.add_argument("--json", type=Path, help="write every trial and the tables here")
    p.add_argument("--out", type=Path, help="write agreement.csv and agreement.md here")
    args = p.parse_args(argv)
    if args.jobs < 1:
        p.error(f"--jobs must be >= 1, got {args.jobs}")
    if not 0.5 <= args.speed_mps <= 8.0:
        p.error(f"--speed-mps must lie in [0.5, 8] [m/s], got {args.speed_mps}")
    try:
        specs = [load_vehicle(v) for v in args.vehicle]
    except ValueError as exc:
        p.error(str(exc))
    for spec in specs:  # measure (or read) each climb limit once, before the workers start
        vehicle_limits(spec)
    try:
        earlier = _outcomes(args.outcomes)
    except ValueError as exc:
        p.error(str(exc))
    t0 = time.perf_counter()
    results: dict[str, list[TrialResult]] = {}
    for grid in args.grid:
        feats = features(grid)[: args.limit]
        jobs = [
            (str(v), f, args.speed_mps, earlier.get((s.name, f.name)))
            for v, s in zip(args.vehicle, specs, strict=True)
            for f in feats
        ]
        done: list[TrialResult] = []
        pool = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None
        try:
            stream = pool.map(_run, jobs, chunksize=1) if pool else map(_run, jobs)
            for r in stream:
                done.append(r)
                flag = "ok " if r.agrees else "DIS"
                print(
                    f"{flag} {grid:7s} {len(done):3d}/{len(jobs)} {r.vehicle:12s} "
                    f"{r.feature:34s} label={int(r.label)} crossed={int(r.succeeded)} "
                    f"end={r.end} reasons={list(r.reasons)} ({r.wall_s:.1f} s)",
                    flush=True,
                )
        finally:
            if pool is not None:
                pool.shutdown()
        results[grid] = done
    wall = time.perf_counter() - t0
    tables = {g: agreement_table(rs) for g, rs in results.items()}
    print(_markdown(tables))
    n = sum(len(rs) for rs in results.values())
    print(f"{n} trials in {wall:.0f} s wall ({args.jobs} jobs)")
    if args.out:
        atomic_write_text(args.out / "agreement.csv", _csv(tables))
        atomic_write_text(args.out / "agreement.md", _markdown(tables))
    if args.json:
        payload = {
            **run_header(argv),
            "command": ["python", "-m", "scate_gym.ground_truth_check", *argv],
            "version": __version__,
            "wall_s": wall,
            "limits": {
                s.name: asdict(replace(vehicle_limits(s), speed_mps=args.speed_mps)) for s in specs
            },
            "tables": tables,
            "trials": {g: [asdict(r) for r in rs] for g, rs in results.items()},
        }
        atomic_write_json(args.json, payload)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
