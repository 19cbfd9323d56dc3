"""``collect(config, out_dir)``: drive, fuse, label and write a PU dataset, resumably.

Runs are independent units: on a fixed-layout scene run ``i`` is seeded by
``SeedSequence([seed, i])``; on a procedural scene, whose terrains are listed in
``terrain_seeds`` (one split, :mod:`scate_gym.collect.terrains`), run ``i`` of terrain ``t``
by ``SeedSequence([seed, t, i])``, and its files carry the prefix ``s<t>_`` (seven digits:
``runs/s1000000_run_00000.npz``, ``tiles/s1000000_tile_+000_+000.npz``). A run already on
disk (and matching the manifest) is skipped, so an interrupted collection resumes without
losing or duplicating work, and the result equals an uninterrupted one. A terrain's tiles are
built from its runs once they are all on disk, and rebuilt whenever that set of runs changes;
every tile entry names its ``terrain_seed``.

The labelling rule is part of the config and so of the manifest: ``safe_positives`` (default on)
leaves the contacts of unsafe steps unlabeled (:func:`~scate_gym.collect.labelling.unsafe_steps`).
A config with it off reads as configs always did (the two fields left out), so a dataset from
before the rule reads as ``safe_positives = False`` (:func:`labelling_rule`) and resumes only with
the rule off: one dataset never mixes rules. The stranding reset
(:attr:`~scate_gym.collect.runner.RunConfig.strand_reset_s`, default on) is recorded the same
way: a dataset from before it reads as ``strand_reset_s = None`` and resumes only with it off.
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
from scate_gym.collect.labelling import (
    LABEL_FIELDS,
    MAX_UNSAFE_WINDOW_S,
    label_points,
    unsafe_steps,
    wheel_tracks,
)
from scate_gym.collect.mapping import merge_voxel_maps
from scate_gym.collect.runner import RunConfig, collect_run
from scate_gym.collect.terrains import (
    SPLITS,
    TerrainMismatchError,
    check_terrain_seeds,
    terrain_digest,
)
from scate_gym.lidar import LidarConfig, make_lidar_config
from scate_gym.lock import folder_entries
from scate_gym.progress import progress_bar
from scate_gym.provenance import run_header, sha256_file
from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Terrain, generate, load_scene
from scate_gym.terrain_spec import SceneSpec
from scate_gym.vehicle import VehicleSpec, load_vehicle

__all__ = ["CollectConfig", "build_tiles", "collect", "labelling_rule"]


@dataclass(frozen=True)
class CollectConfig:
    """A whole collection."""

    vehicle: str
    scene: str
    seed: int = 0
    """Seed of the runs."""
    runs: int = 8
    """Runs per terrain."""
    lidar: Any = "os128"
    """LiDAR preset name or a dict of ``LidarConfig`` fields."""
    run: RunConfig = field(default_factory=RunConfig)
    tile_m: float = 25.0
    margin_m: float = 8.0
    terrain_seeds: tuple[int, ...] | None = None
    """Terrains of a procedural scene, in collection order; ``None`` for a fixed layout."""
    split: str | None = None
    """The split ``terrain_seeds`` lie in (``train``, ``val``, ``test``); with them only."""
    safe_positives: bool = True
    """Contacts of unsafe steps (chassis strike, with ``unsafe_window_s`` around) are not
    positives."""
    unsafe_window_s: float = 1.0
    """Time before and after an unsafe step whose contacts are unsafe too [s], in
    [0, ``MAX_UNSAFE_WINDOW_S``]; with ``safe_positives`` only."""

    def __post_init__(self) -> None:
        if not isinstance(self.safe_positives, bool):
            raise ValueError(f"safe_positives must be True or False, got {self.safe_positives!r}")
        w = self.unsafe_window_s
        if (
            isinstance(w, bool)
            or not isinstance(w, (int, float))
            or not 0 <= w <= MAX_UNSAFE_WINDOW_S
        ):
            raise ValueError(
                f"unsafe_window_s must be a number in [0, {MAX_UNSAFE_WINDOW_S}] s, got {w!r}"
            )
        object.__setattr__(self, "unsafe_window_s", float(w))
        if self.runs < 1:
            raise ValueError(f"runs must be >= 1, got {self.runs}")
        if self.tile_m <= 0 or self.margin_m < 0:
            raise ValueError("tile_m must be > 0 and margin_m >= 0")
        if (self.terrain_seeds is None) != (self.split is None):
            raise ValueError(
                "terrain_seeds and split go together: give both (a procedural scene) or neither "
                f"(a fixed layout); got terrain_seeds={self.terrain_seeds}, split={self.split!r}"
            )
        if self.split is not None and self.split not in SPLITS:
            raise ValueError(f"unknown split {self.split!r}; valid splits are {list(SPLITS)}")
        if self.terrain_seeds is not None:
            seeds = self.terrain_seeds
            if not seeds or len(set(seeds)) != len(seeds):
                raise ValueError(f"terrain_seeds must be distinct and non-empty, got {seeds}")
            object.__setattr__(self, "terrain_seeds", tuple(int(t) for t in seeds))

    @property
    def multi_terrain(self) -> bool:
        """True for a procedural scene's collection (``terrain_seeds`` given)."""
        return self.terrain_seeds is not None

    def as_json(self) -> dict[str, Any]:
        """The config as JSON values; ``terrain_seeds`` and ``split`` only where given, so a
        fixed-layout collection's config reads as it always did."""
        d = dataclasses.asdict(self)
        lidar = self.lidar
        d["lidar"] = lidar if isinstance(lidar, (str, dict)) else dataclasses.asdict(lidar)
        if self.terrain_seeds is None:
            del d["terrain_seeds"], d["split"]
        if not self.safe_positives:
            del d["safe_positives"], d["unsafe_window_s"]
        if self.run.strand_reset_s is None:
            del d["run"]["strand_reset_s"]
        return json_clean(d)


def labelling_rule(manifest: dict[str, Any]) -> dict[str, Any]:
    """The positive-labelling rule a dataset was built with: ``{"safe_positives": bool,
    "unsafe_window_s": float | None}``; a manifest without the fields (collected before the
    rule, or with it off) reads as ``safe_positives = False``."""
    config = manifest.get("config", {})
    if not config.get("safe_positives", False):
        return {"safe_positives": False, "unsafe_window_s": None}
    return {"safe_positives": True, "unsafe_window_s": float(config["unsafe_window_s"])}


def json_clean(value: Any) -> Any:
    """Tuples to lists, recursively, so a config compares equal to its JSON round trip."""
    if isinstance(value, dict):
        return {k: json_clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_clean(v) for v in value]
    return value


def _terrain_seeds(config: CollectConfig, spec: SceneSpec) -> list[int]:
    """The terrain seeds to collect; checks them against the scene's splits."""
    if spec.layout_seed is not None:
        if config.multi_terrain:
            raise ValueError(
                f"scene {spec.name!r} has a fixed layout (layout_seed = {spec.layout_seed}); "
                "terrain seeds and a split are for procedural scenes such as 'random'"
            )
        return [int(spec.layout_seed)]
    if not config.multi_terrain:
        raise ValueError(
            f"scene {spec.name!r} is procedural: name its terrains and their split, e.g. "
            "--terrain-seeds 0-9 --split train (terrain_seeds=..., split=...)"
        )
    assert config.terrain_seeds is not None and config.split is not None
    check_terrain_seeds(spec, config.terrain_seeds, config.split)
    return list(config.terrain_seeds)


def _setup(config: CollectConfig) -> tuple[VehicleSpec, SceneSpec, list[int], LidarConfig]:
    vehicle = load_vehicle(config.vehicle)
    spec = load_scene(config.scene)
    lidar = make_lidar_config(config.lidar)
    return vehicle, spec, _terrain_seeds(config, spec), lidar


def _new_manifest(config: CollectConfig, vehicle: VehicleSpec, spec: SceneSpec) -> dict:
    header = run_header()
    scene: dict[str, Any] = {"name": spec.name}
    if config.multi_terrain:
        scene.update(split=config.split, terrain_seeds=list(config.terrain_seeds or ()))
    else:
        scene["terrain_seed"] = int(spec.layout_seed)  # type: ignore[arg-type]
    scene["terrain_sha256"] = {}
    return {
        "schema_version": SCHEMA_VERSION,
        **header,
        "python": header["versions"]["python"],
        "config": config.as_json(),
        "vehicle": json_clean(dataclasses.asdict(vehicle)),
        "scene": scene,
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
        hint = ""
        if {"safe_positives", "unsafe_window_s"} & set(keys):
            rule = labelling_rule(manifest)
            hint = (
                f"; its positives were labelled with safe_positives={rule['safe_positives']}"
                + (
                    f", unsafe_window_s={rule['unsafe_window_s']}"
                    if rule["safe_positives"]
                    else " (a dataset from before the rule reads so)"
                )
                + ", and one dataset never mixes labelling rules"
            )
        there = theirs.get("run", {}).get("strand_reset_s")
        if "run" in keys and ours["run"].get("strand_reset_s") != there:
            hint += f"; it was driven with strand_reset_s={there}" + (
                " (a dataset from before the rule reads so: --strand-reset-s 0)"
                if there is None
                else ""
            )
        raise DatasetError(
            f"{out / 'manifest.json'} was collected with another configuration (differs in "
            f"{keys}: {[theirs.get(k) for k in keys]} there, {[ours.get(k) for k in keys]} "
            f"here){hint}; use another --out folder or the same arguments"
        )
    return manifest


def _terrain(spec: SceneSpec, seed: int, manifest: dict, out: Path) -> Terrain:
    """Generate terrain ``seed`` and record (or check) its digest in the manifest."""
    terrain = generate(spec, seed)
    digest = terrain_digest(terrain)
    known = manifest["scene"].setdefault("terrain_sha256", {})
    if known.get(str(seed), digest) != digest:
        raise TerrainMismatchError(
            f"terrain {seed} of scene {spec.name!r} generates differently from the one the runs "
            f"in {out} were collected on: the scene file or the terrain generator changed; "
            "use a new --out folder"
        )
    known[str(seed)] = digest
    return terrain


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
    ``on_run_done(k)`` is called after the ``k``-th run (counted over all terrains, from 0) is
    written.

    Raises:
        ValueError: unknown vehicle, scene, LiDAR preset or split; terrain seeds on a fixed
            layout, none on a procedural scene, or seeds outside their split (a test-split seed
            for ``train`` or ``val`` is named as such); all before anything is written.
        DatasetError: ``out_dir`` holds another configuration, another schema version, or a
            corrupt run file (named; nothing is deleted).
        TerrainMismatchError: a terrain generates differently from the one already collected.
    """
    out = Path(out_dir)
    vehicle, spec, seeds, lidar = _setup(config)
    manifest = _check_folder(out, config) or _new_manifest(config, vehicle, spec)
    out.mkdir(parents=True, exist_ok=True)
    write_manifest(out, manifest)
    total_s = len(seeds) * config.runs * config.run.duration_s
    label = f"{config.vehicle} on {config.scene}"
    if config.multi_terrain:
        label += f" ({len(seeds)} {config.split} terrains)"
    bar = progress_bar(
        total_s,
        label,
        "sim s",
        enabled=progress,
        bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]",
    )
    count = 0
    try:
        for seed in seeds:
            prefix = f"s{seed:07d}_" if config.multi_terrain else ""
            terrain: Terrain | None = None
            for i in range(config.runs):
                name = f"{prefix}run_{i:05d}.npz"
                path = out / "runs" / name
                if path.exists():
                    known = manifest["runs"].get(name)
                    load_run(path, known["sha256"] if known else None)  # verifies the file
                    if not known:  # written, then interrupted before the manifest update
                        manifest["runs"][name] = {"sha256": sha256_file(path)}
                        write_manifest(out, manifest)
                    bar.update(config.run.duration_s)
                    count += 1
                    continue
                if terrain is None:
                    terrain = _terrain(spec, seed, manifest, out)
                entropy = [config.seed, seed, i] if config.multi_terrain else [config.seed, i]
                run = collect_run(
                    terrain,
                    vehicle,
                    lidar,
                    config.run,
                    np.random.SeedSequence(entropy),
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
                if config.multi_terrain:
                    manifest["runs"][name]["terrain_seed"] = seed
                write_manifest(out, manifest)
                if on_run_done is not None:
                    on_run_done(count)
                count += 1
            if config.multi_terrain:
                _build_terrain(out, config, vehicle, manifest, seed, prefix)
    finally:
        bar.close()
    if config.multi_terrain:
        if "tiles" not in manifest:
            per = [manifest["terrains"][str(t)] for t in seeds]
            manifest["tiles"] = [tile for p in per for tile in p["tiles"]]
            manifest["counts"] = _sum_counts([p["counts"] for p in per])
            write_manifest(out, manifest)
        return manifest
    inputs = sorted(v["sha256"] for v in manifest["runs"].values())
    if manifest.get("build", {}).get("inputs") != inputs or "tiles" not in manifest:
        manifest.update(build_tiles(out, config, vehicle, manifest))
        for tile in manifest["tiles"]:
            tile["terrain_seed"] = seeds[0]
        manifest["build"] = {"inputs": inputs}
        write_manifest(out, manifest)
    return manifest


def _build_terrain(
    out: Path, config: CollectConfig, vehicle: VehicleSpec, manifest: dict, seed: int, prefix: str
) -> None:
    """Build the tiles of terrain ``seed`` from its runs unless they are built from these
    very runs already; records them under ``manifest["terrains"][str(seed)]``."""
    names = [f"{prefix}run_{i:05d}.npz" for i in range(config.runs)]
    inputs = sorted(manifest["runs"][n]["sha256"] for n in names)
    terrains = manifest.setdefault("terrains", {})
    if terrains.get(str(seed), {}).get("inputs") == inputs:
        return
    manifest.pop("tiles", None)  # the dataset is unfinished until every terrain is built
    built = build_tiles(out, config, vehicle, manifest, runs=names, prefix=prefix)
    for tile in built["tiles"]:
        tile["terrain_seed"] = seed
    terrains[str(seed)] = {**built, "inputs": inputs}
    write_manifest(out, manifest)


def _sum_counts(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """The counts of several terrains' tiles together."""
    per_class: dict[str, int] = {}
    for p in parts:
        for name, n in p["per_class"].items():
            per_class[name] = per_class.get(name, 0) + n
    order = [c.name for c in SemanticClass]
    return {
        "points": sum(p["points"] for p in parts),
        "positives": sum(p["positives"] for p in parts),
        "positives_per_wheel": np.sum([p["positives_per_wheel"] for p in parts], axis=0)
        .astype(int)
        .tolist(),
        "per_class": {k: per_class[k] for k in order if k in per_class},
        "sim_time_s": float(sum(p["sim_time_s"] for p in parts)),
        "events": [e for p in parts for e in p["events"]],
    }


def build_tiles(
    out: Path,
    config: CollectConfig,
    vehicle: VehicleSpec,
    manifest: dict,
    *,
    runs: list[str] | None = None,
    prefix: str = "",
) -> dict[str, Any]:
    """Fuse the runs named in ``runs`` (default: all of the manifest's), label the points and
    write the tiles, their names starting with ``prefix``; returns manifest entries (``tiles``,
    ``counts``)."""
    names = sorted(manifest["runs"]) if runs is None else sorted(runs)
    loaded = [load_run(out / "runs" / n, manifest["runs"][n]["sha256"]) for n in names]
    voxels = merge_voxel_maps([r.voxels for r in loaded])
    points = voxels.points
    half_width = 0.5 * vehicle.wheel_width_m
    unsafe = None
    if config.safe_positives:
        hz = config.run.control_hz
        unsafe = [unsafe_steps(r, hz, config.unsafe_window_s) for r in loaded]
    tracks = wheel_tracks(loaded, spacing_m=0.5 * half_width, unsafe=unsafe)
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
        name = f"{prefix}tile_{cx:+04d}_{cy:+04d}"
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
        "sim_time_s": float(sum(r.sim_time_s for r in loaded)),
        "events": [e for r in loaded for e in r.events],
    }
    return {"tiles": tiles, "counts": counts}
