"""The on-disk PU dataset: a manifest, one file per collection run, one file per spatial tile.

Layout of a dataset folder::

    manifest.json                 schema version, package version, vehicle spec, scene, seeds,
                                  config, counts, and the sha256 of every file below; the
                                  scene's terrain seed(s), split and terrain digests
    runs/run_00000.npz            one collection run (RunRecord): voxel map and wheel tracks
    tiles/tile_+002_-001.npz      the fused, labelled cloud of one tile (see TILE_FIELDS)
    tiles/tile_+002_-001.semantic.npy
                                  semantic class per point of that tile: evaluation only

Tiles are squares of ``tile_m`` on a grid anchored at the map origin, each holding its points
plus a ``margin_m`` border of its neighbours' (``core`` marks its own), so that a training crop
of radius up to ``margin_m`` around any driven point lies in one tile: training never loads
more than one tile at a time. Every file is written to a temporary name and renamed, so a file
that exists is complete; the manifest names each file's sha256, so a corrupt or truncated one is
detected on load.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from scate_gym.collect.labelling import LABEL_FIELDS
from scate_gym.collect.mapping import VoxelMap
from scate_gym.collect.runner import RunRecord
from scate_gym.io import atomic_write_bytes
from scate_gym.provenance import sha256_file

__all__ = [
    "SCHEMA_VERSION",
    "TILE_FIELDS",
    "DatasetError",
    "PUDataset",
    "load_run",
    "save_run",
]

SCHEMA_VERSION = 1
TILE_FIELDS = ("points", "core", "positive", "track_xy", *LABEL_FIELDS)
"""Arrays of a tile file: ``points`` (N, 3) float32 world frame [m]; ``core`` (N,) bool;
``positive`` (N,) bool (some wheel touched the point); each label (N, W) float32 with NaN where
wheel W never touched; ``track_xy`` (M, 2) float32 contact samples of all wheels in the tile
(crop centres along the driven path) [m]."""

_RUN_ARRAYS = (
    "contact_xyz",
    "in_contact",
    "force_mean_n",
    "force_peak_n",
    "imu_peak_z_mps2",
    "speed_mps",
    "heading_rad",
    "chassis_strike",
    "segment",
)


class DatasetError(ValueError):
    """A dataset folder or file is not what was expected (message names the file)."""


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    import io

    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _npy_bytes(array: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def save_run(path: Path, run: RunRecord) -> str:
    """Write a run atomically; returns its sha256."""
    arrays = {k: getattr(run, k) for k in _RUN_ARRAYS}
    arrays.update(
        voxel_keys=run.voxels.keys,
        voxel_sums=run.voxels.sums,
        voxel_counts=run.voxels.counts,
        voxel_classes=run.voxels.classes,
        events=np.array(run.events, dtype="U32"),
        sim_time_s=np.array(run.sim_time_s),
    )
    atomic_write_bytes(path, _npz_bytes(arrays))
    return sha256_file(path)


def _load_npz(path: Path, expected_sha: str | None, names: tuple[str, ...]) -> dict[str, Any]:
    if expected_sha is not None:
        actual = sha256_file(path)
        if actual != expected_sha:
            raise DatasetError(
                f"corrupt or truncated file {path}: sha256 {actual[:12]}..., the manifest "
                f"expects {expected_sha[:12]}...; delete it to recollect it"
            )
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [n for n in names if n not in data.files]
            if missing:
                raise DatasetError(f"file {path} lacks arrays {missing}; expected {list(names)}")
            return {n: data[n] for n in data.files}
    except (OSError, ValueError, EOFError) as exc:
        if isinstance(exc, DatasetError):
            raise
        raise DatasetError(f"corrupt or truncated file {path}: {exc}") from exc


def load_run(path: Path, expected_sha: str | None = None) -> RunRecord:
    """Read a run file, checking its sha256 when given."""
    names = (*_RUN_ARRAYS, "voxel_keys", "voxel_sums", "voxel_counts", "voxel_classes")
    d = _load_npz(path, expected_sha, names)
    voxels = VoxelMap(d["voxel_keys"], d["voxel_sums"], d["voxel_counts"], d["voxel_classes"])
    return RunRecord(
        voxels=voxels,
        events=[str(e) for e in d["events"]],
        sim_time_s=float(d["sim_time_s"]),
        **{k: d[k] for k in _RUN_ARRAYS},
    )


def write_manifest(folder: Path, manifest: dict[str, Any]) -> None:
    atomic_write_bytes(folder / "manifest.json", json.dumps(manifest, indent=2).encode())


def read_manifest(folder: Path) -> dict[str, Any]:
    path = folder / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise DatasetError(f"{folder} is not a scate-collect dataset: no {path.name}") from exc
    except json.JSONDecodeError as exc:
        raise DatasetError(f"corrupt manifest {path}: {exc}") from exc
    version = manifest.get("schema_version")
    if version != SCHEMA_VERSION:
        raise DatasetError(
            f"manifest {path} has schema version {version!r}; this scate-gym reads version "
            f"{SCHEMA_VERSION}"
        )
    return manifest


def write_tile(folder: Path, name: str, arrays: dict[str, np.ndarray], semantic: np.ndarray):
    """Write one tile and its semantic file atomically; returns (file, sha, sem file, sha)."""
    tile = folder / "tiles" / f"{name}.npz"
    sem = folder / "tiles" / f"{name}.semantic.npy"
    atomic_write_bytes(tile, _npz_bytes(arrays))
    atomic_write_bytes(sem, _npy_bytes(semantic))
    return tile.name, sha256_file(tile), sem.name, sha256_file(sem)


class PUDataset:
    """Read access to a finished dataset, one tile at a time.

    Raises:
        DatasetError: no manifest, another schema version, an unfinished collection, or a
            corrupt file (named in the message).
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.manifest = read_manifest(self.folder)
        if "tiles" not in self.manifest:
            raise DatasetError(
                f"{self.folder / 'manifest.json'}: collection not finished (no tiles yet); "
                "rerun scate-collect with the same arguments to resume it"
            )
        self.tiles: list[dict[str, Any]] = self.manifest["tiles"]

    def __len__(self) -> int:
        return len(self.tiles)

    @property
    def num_wheels(self) -> int:
        return 2 * len(self.manifest["vehicle"]["axles_x_m"])

    @property
    def split(self) -> str | None:
        """The seed split of a procedural scene's dataset (``train``, ``val``, ``test``);
        ``None`` for a fixed-layout scene."""
        return self.manifest.get("scene", {}).get("split")

    @property
    def terrain_seeds(self) -> list[int]:
        """The terrain seeds of the dataset, in collection order (one for a fixed scene).

        Raises:
            DatasetError: the manifest records no scene (a dataset not made by scate-collect).
        """
        from scate_gym.collect.terrains import dataset_terrain_seeds

        if "scene" not in self.manifest:
            raise DatasetError(f"{self.folder / 'manifest.json'} records no scene and seeds")
        return dataset_terrain_seeds(self.manifest)

    def tile_terrain_seed(self, index: int) -> int:
        """The seed of the terrain tile ``index`` was collected on (see :attr:`terrain_seeds`
        for the errors)."""
        seed = self.tiles[index].get("terrain_seed")
        return int(seed) if seed is not None else self.terrain_seeds[0]

    def load_tile(self, index: int) -> dict[str, np.ndarray]:
        """Arrays :data:`TILE_FIELDS` of tile ``index`` (sha256 checked)."""
        entry = self.tiles[index]
        return _load_npz(self.folder / "tiles" / entry["file"], entry["sha256"], TILE_FIELDS)

    def load_semantic(self, index: int) -> np.ndarray:
        """(N,) int8 semantic class per point of tile ``index``. Evaluation only."""
        entry = self.tiles[index]
        path = self.folder / "tiles" / entry["semantic_file"]
        actual = sha256_file(path)
        if actual != entry["semantic_sha256"]:
            raise DatasetError(f"corrupt or truncated file {path}: sha256 does not match")
        return np.load(path, allow_pickle=False)
