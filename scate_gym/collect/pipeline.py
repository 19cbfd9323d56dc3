"""``collect(config, out_dir)``: drive, fuse, label and write a PU dataset, resumably.

Runs are independent units seeded by ``SeedSequence([seed, run_index])``: a run already on disk
(and matching the manifest) is skipped, so an interrupted collection resumes without losing or
duplicating work, and the result equals an uninterrupted one. The fused map, the labels and the
tiles are rebuilt from the run files whenever the set of runs changes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scate_gym.collect.dataset import (
    SCHEMA_VERSION,
    DatasetError,
    load_run,
    read_manifest,
    save_run,
    write_manifest,
    write_tile,
)
from scate_gym.collect.labelling import LABEL_FIELDS, label_points, wheel_tracks
from scate_gym.collect.mapping import merge_voxel_maps
from scate_gym.collect.runner import RunConfig, collect_run
from scate_gym.lidar import LidarConfig, make_lidar_config
from scate_gym.lock import folder_entries
from scate_gym.progress import progress_bar
from scate_gym.provenance import run_header, sha256_file
from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Terrain, generate, load_scene
from scate_gym.vehicle import VehicleSpec, load_vehicle

__all__ = ["CollectConfig", "build_tiles", "collect"]


@dataclass(frozen=True)
class CollectConfig:
    """A whole collection."""

    vehicle: str
    scene: str
    seed: int = 0
    """Seed of the runs; also the terrain seed of scenes without a fixed layout."""
    runs: int = 8
    lidar: Any = "os128"
    """LiDAR preset name or a dict of ``LidarConfig`` fields."""
    run: RunConfig = field(default_factory=RunConfig)
    tile_m: float = 25.0
    margin_m: float = 8.0

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise ValueError(f"runs must be >= 1, got {self.runs}")
        if self.tile_m <= 0 or self.margin_m < 0:
            raise ValueError("tile_m must be > 0 and margin_m >= 0")

    def as_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        lidar = self.lidar
        d["lidar"] = lidar if isinstance(lidar, (str, dict)) else dataclasses.asdict(lidar)
        return json_clean(d)


def json_clean(value: Any) -> Any:
    """Tuples to lists, recursively, so a config compares equal to its JSON round trip."""
    if isinstance(value, dict):
        return {k: json_clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_clean(v) for v in value]
    return value


def _setup(config: CollectConfig) -> tuple[VehicleSpec, Terrain, LidarConfig]:
    vehicle = load_vehicle(config.vehicle)
    spec = load_scene(config.scene)
    lidar = make_lidar_config(config.lidar)
    seed = spec.layout_seed if spec.layout_seed is not None else config.seed
    return vehicle, generate(spec, seed), lidar


def _new_manifest(config: CollectConfig, vehicle: VehicleSpec, terrain: Terrain) -> dict:
    header = run_header()
    return {
        "schema_version": SCHEMA_VERSION,
        **header,
        "python": header["versions"]["python"],
        "config": config.as_json(),
        "vehicle": json_clean(dataclasses.asdict(vehicle)),
        "scene": {"name": terrain.name, "terrain_seed": terrain.seed},
        "runs": {},
    }


def _check_folder(out: Path, config: CollectConfig) -> dict | None:
    if not out.exists():
        return None
    if not (out / "manifest.json").exists():
        if folder_entries(out):  # the lock file of a running command is not content
            raise DatasetError(
                f"{out} exists and is not a scate-collect dataset (no manifest.json); "
                "choose an empty or new folder"
            )
        return None
    manifest = read_manifest(out)
    ours, theirs = config.as_json(), manifest.get("config", {})
    if ours != theirs:
        keys = sorted(k for k in set(ours) | set(theirs) if ours.get(k) != theirs.get(k))
        raise DatasetError(
            f"{out / 'manifest.json'} was collected with another configuration (differs in "
            f"{keys}: {[theirs.get(k) for k in keys]} there, {[ours.get(k) for k in keys]} "
            "here); use another --out folder or the same arguments"
        )
    return manifest


def collect(
    config: CollectConfig,
    out_dir: str | Path,
    *,
    progress: bool = True,
    on_run_done: Callable[[int], None] | None = None,
    record: str | Path | None = None,
) -> dict[str, Any]:
    """Collect (or resume) a dataset in ``out_dir``; returns the final manifest.

    ``record``: write the first run collected in this call to this Rerun ``.rrd`` file.

    Raises:
        ValueError: unknown vehicle, scene or LiDAR preset (before anything is written).
        DatasetError: ``out_dir`` holds another configuration, another schema version, or a
            corrupt run file (named; nothing is deleted).
    """
    out = Path(out_dir)
    vehicle, terrain, lidar = _setup(config)
    manifest = _check_folder(out, config) or _new_manifest(config, vehicle, terrain)
    out.mkdir(parents=True, exist_ok=True)
    write_manifest(out, manifest)
    total_s = config.runs * config.run.duration_s
    bar = progress_bar(
        total_s,
        f"{config.vehicle} on {config.scene}",
        "sim s",
        enabled=progress,
        bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]",
    )
    try:
        for i in range(config.runs):
            name = f"run_{i:05d}.npz"
            path = out / "runs" / name
            if path.exists():
                known = manifest["runs"].get(name)
                load_run(path, known["sha256"] if known else None)  # verifies the file
                if not known:  # written, then interrupted before the manifest update
                    manifest["runs"][name] = {"sha256": sha256_file(path)}
                    write_manifest(out, manifest)
                bar.update(config.run.duration_s)
                continue
            run = collect_run(
                terrain,
                vehicle,
                lidar,
                config.run,
                np.random.SeedSequence([config.seed, i]),
                start_at_scene_start=(i == 0),
                progress=bar.update,
                record=record,
            )
            record = None  # only the first run collected here
            sha = save_run(path, run)
            manifest["runs"][name] = {
                "sha256": sha,
                "voxels": len(run.voxels),
                "sim_time_s": run.sim_time_s,
                "events": run.events,
            }
            write_manifest(out, manifest)
            if on_run_done is not None:
                on_run_done(i)
    finally:
        bar.close()
    inputs = sorted(v["sha256"] for v in manifest["runs"].values())
    if manifest.get("build", {}).get("inputs") != inputs or "tiles" not in manifest:
        manifest.update(build_tiles(out, config, vehicle, manifest))
        manifest["build"] = {"inputs": inputs}
        write_manifest(out, manifest)
    return manifest


def build_tiles(
    out: Path, config: CollectConfig, vehicle: VehicleSpec, manifest: dict
) -> dict[str, Any]:
    """Fuse all runs, label the points and write the tiles; returns manifest entries."""
    names = sorted(manifest["runs"])
    runs = [load_run(out / "runs" / n, manifest["runs"][n]["sha256"]) for n in names]
    voxels = merge_voxel_maps([r.voxels for r in runs])
    points = voxels.points
    half_width = 0.5 * vehicle.wheel_width_m
    tracks = wheel_tracks(runs, spacing_m=0.5 * half_width)
    labels = label_points(points, tracks, radius_m=half_width)
    positive = np.any(np.isfinite(labels["force_peak_n"]), axis=1)
    track_xy = np.concatenate([t.xyz[:, :2] for t in tracks]) if tracks else np.zeros((0, 2))
    tiles = []
    t, m = config.tile_m, config.margin_m
    ix = np.floor(points[:, 0] / t).astype(np.int64)
    iy = np.floor(points[:, 1] / t).astype(np.int64)
    for cx, cy in sorted(set(zip(ix.tolist(), iy.tolist(), strict=True))):
        x0, y0 = cx * t, cy * t
        inside = (
            (points[:, 0] >= x0 - m)
            & (points[:, 0] < x0 + t + m)
            & (points[:, 1] >= y0 - m)
            & (points[:, 1] < y0 + t + m)
        )
        sel = np.nonzero(inside)[0]
        core = (ix[sel] == cx) & (iy[sel] == cy)
        in_tile = (
            (track_xy[:, 0] >= x0)
            & (track_xy[:, 0] < x0 + t)
            & (track_xy[:, 1] >= y0)
            & (track_xy[:, 1] < y0 + t)
        )
        arrays = {
            "points": points[sel].astype(np.float32),
            "core": core,
            "positive": positive[sel],
            "track_xy": track_xy[in_tile].astype(np.float32),
            **{k: labels[k][sel] for k in LABEL_FIELDS},
        }
        name = f"tile_{cx:+04d}_{cy:+04d}"
        file, sha, sem_file, sem_sha = write_tile(out, name, arrays, voxels.classes[sel])
        tiles.append(
            {
                "file": file,
                "sha256": sha,
                "semantic_file": sem_file,
                "semantic_sha256": sem_sha,
                "core_bounds_m": [x0, x0 + t, y0, y0 + t],
                "margin_m": m,
                "points": int(core.sum()),
                "positives": int(positive[sel][core].sum()),
            }
        )
    counts = {
        "points": len(points),
        "positives": int(positive.sum()),
        "positives_per_wheel": [
            int(np.isfinite(labels["force_peak_n"][:, w]).sum())
            for w in range(labels["force_peak_n"].shape[1])
        ],
        "per_class": {
            SemanticClass(c).name: int((voxels.classes == c).sum())
            for c in np.unique(voxels.classes).tolist()
        },
        "sim_time_s": float(sum(r.sim_time_s for r in runs)),
        "events": [e for r in runs for e in r.events],
    }
    return {"tiles": tiles, "counts": counts}
