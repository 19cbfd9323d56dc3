"""End-to-end PU collection on a small scene: labels, vehicle differences, resumability.

``short_dataset`` (one run of a few seconds) keeps the manifest, refusal and corruption checks
in the fast tier; the full two-vehicle collection (``datasets``), the killed-and-resumed
collection and the recorded one are marked ``slow``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from scate_gym.collect.dataset import TILE_FIELDS, DatasetError, PUDataset
from scate_gym.collect.pipeline import CollectConfig, collect
from scate_gym.collect.runner import RunConfig
from scate_gym.collect.stats import dataset_stats
from scate_gym.semantics import OBSTACLE_CLASSES, SemanticClass


def _config(scene: Path, vehicle: str, runs: int = 2, duration_s: float = 40.0) -> CollectConfig:
    return CollectConfig(
        vehicle=vehicle,
        scene=str(scene),
        runs=runs,
        lidar="tiny",
        run=RunConfig(duration_s=duration_s),
        tile_m=12.0,
        margin_m=3.0,
        safe_positives=False,  # every contact: these tests are about the explorer's coverage
    )


@pytest.fixture(scope="module")
def short_dataset(small_scene: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One 6 s run of the compact car: a dataset in seconds."""
    folder = tmp_path_factory.mktemp("short")
    collect(_config(small_scene, "compact_car", runs=1, duration_s=6.0), folder, progress=False)
    return folder


@pytest.fixture(scope="module")
def datasets(small_scene: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = {}
    for vehicle in ("compact_car", "offroad_6x6"):
        folder = tmp_path_factory.mktemp(vehicle)
        collect(_config(small_scene, vehicle), folder, progress=False)
        out[vehicle] = folder
    return out


def test_short_collection_labels_ground_wheel_contacts_only(short_dataset: Path) -> None:
    data = PUDataset(short_dataset)
    assert len(data) > 0
    n_positive = 0
    for i in range(len(data)):
        tile, sem = data.load_tile(i), data.load_semantic(i)
        assert set(TILE_FIELDS) <= set(tile)
        peak = tile["force_peak_n"]
        assert (np.isfinite(peak).any(axis=1) == tile["positive"]).all()
        assert (np.isfinite(tile["speed_mps"]) == np.isfinite(peak)).all()
        assert (peak[np.isfinite(peak)] > 0).all()
        on_obstacles = np.isin(sem[tile["positive"]], list(OBSTACLE_CLASSES))
        assert not on_obstacles.any()
        n_positive += int(tile["positive"].sum())
    assert 0 < n_positive < sum(t["points"] for t in data.tiles)


@pytest.mark.slow
@pytest.mark.parametrize("vehicle", ["compact_car", "offroad_6x6"])
def test_positives_are_ground_only_and_cover_the_scene(
    datasets: dict[str, Path], vehicle: str
) -> None:
    data = PUDataset(datasets[vehicle])
    classes, positive = [], []
    for i in range(len(data)):
        tile, sem = data.load_tile(i), data.load_semantic(i)
        assert set(TILE_FIELDS) <= set(tile)
        classes.append(sem[tile["core"]])
        positive.append(tile["positive"][tile["core"]])
        # NaN exactly where a wheel has no label; a positive has at least one wheel's label.
        peak = tile["force_peak_n"]
        assert (np.isfinite(peak).any(axis=1) == tile["positive"]).all()
        assert (np.isfinite(tile["speed_mps"]) == np.isfinite(peak)).all()
    cls, pos = np.concatenate(classes), np.concatenate(positive)
    on_obstacles = np.isin(cls[pos], list(OBSTACLE_CLASSES))
    assert not on_obstacles.any(), np.unique(cls[pos][on_obstacles])
    assert (cls != SemanticClass.TREE).sum() < len(cls)  # obstacles were seen, though
    for c in (SemanticClass.GROUND, SemanticClass.BUMP, SemanticClass.POTHOLE):
        assert (pos & (cls == c)).sum() > 10, c.name
    fraction = pos.mean()
    assert 0.01 < fraction < 0.3, fraction


@pytest.mark.slow
def test_labels_differ_by_vehicle(datasets: dict[str, Path]) -> None:
    car = dataset_stats(PUDataset(datasets["compact_car"]))["per_class"]["BUMP"]
    truck = dataset_stats(PUDataset(datasets["offroad_6x6"]))["per_class"]["BUMP"]
    # Relative to its static wheel load, the compact car's wheels take the harder impacts.
    assert car["peak_rel_p90"] > truck["peak_rel_p90"]
    assert car["peak_rel_max"] > truck["peak_rel_max"]


def test_manifest_records_config_and_counts(short_dataset: Path) -> None:
    manifest = json.loads((short_dataset / "manifest.json").read_text())
    assert manifest["schema_version"] == 1
    assert manifest["vehicle"]["name"] == "compact_car"
    assert manifest["config"]["runs"] == 1
    assert {"command", "package_version", "versions", "git_commit", "machine"} <= manifest.keys()
    assert manifest["python"] == manifest["versions"]["python"]
    assert len(manifest["runs"]) == 1
    assert manifest["counts"]["points"] == sum(t["points"] for t in manifest["tiles"])


def test_other_configuration_in_folder_is_refused(short_dataset: Path, small_scene: Path) -> None:
    folder = short_dataset
    before = {p: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}
    with pytest.raises(DatasetError, match=r"another configuration.*runs"):
        collect(_config(small_scene, "compact_car", runs=3, duration_s=6.0), folder, progress=False)
    after = {p: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}
    assert before == after


def test_other_stranding_rule_is_refused_naming_it(short_dataset: Path, small_scene: Path):
    config = _config(small_scene, "compact_car", runs=1, duration_s=6.0)
    older = dataclasses.replace(config, run=RunConfig(duration_s=6.0, strand_reset_s=None))
    with pytest.raises(DatasetError, match=r"driven with strand_reset_s=5\.0"):
        collect(older, short_dataset, progress=False)


def test_corrupt_tile_and_other_schema_are_named(short_dataset: Path, tmp_path: Path):
    folder = tmp_path / "copy"
    shutil.copytree(short_dataset, folder)
    data = PUDataset(folder)
    tile = folder / "tiles" / data.tiles[0]["file"]
    tile.write_bytes(tile.read_bytes()[:100])
    with pytest.raises(DatasetError, match=rf"corrupt or truncated file .*{tile.name}"):
        data.load_tile(0)
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["schema_version"] = 99
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=r"schema version 99.*reads version 1"):
        PUDataset(folder)


def test_bad_names_fail_before_writing(tmp_path: Path, small_scene: Path) -> None:
    with pytest.raises(ValueError, match=r"unknown vehicle 'tank'"):
        collect(_config(small_scene, "tank"), tmp_path / "a", progress=False)
    with pytest.raises(ValueError, match=r"moon"):
        collect(CollectConfig(vehicle="suv", scene="moon"), tmp_path / "b", progress=False)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_collect_command_writes_a_dataset_and_its_statistics(
    small_scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from scate_gym.cli.collect import main

    out = tmp_path / "data"
    args = ["--vehicle", "compact_car", "--scene", str(small_scene), "--out", str(out)]
    args += ["--runs", "1", "--run-duration-s", "4", "--lidar", "tiny", "--quiet"]
    assert main(args) == 0
    assert f"{out}: " in capsys.readouterr().out and len(PUDataset(out)) > 0
    stats_json, png = tmp_path / "stats.json", tmp_path / "eye.png"
    assert main(["stats", str(out), "--png", str(png), "--json", str(stats_json)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "per_class" in json.loads(stats_json.read_text())
    bad = ["--vehicle", "tank", "--scene", str(small_scene), "--out", str(tmp_path / "bad")]
    assert main(bad) == 2
    assert "unknown vehicle 'tank'" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def _tiles(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    data = PUDataset(folder)
    return {t["file"]: data.load_tile(i) for i, t in enumerate(data.tiles)}


@pytest.mark.slow
def test_killed_collection_resumes_to_the_same_dataset(small_scene: Path, tmp_path: Path):
    args = ["--vehicle", "compact_car", "--scene", str(small_scene), "--runs", "3",
            "--run-duration-s", "8", "--lidar", "tiny", "--quiet"]  # fmt: skip
    reference = tmp_path / "reference"
    cmd = [sys.executable, "-m", "scate_gym.cli.collect", *args]
    subprocess.run([*cmd, "--out", str(reference)], check=True, capture_output=True, timeout=600)
    killed = tmp_path / "killed"
    proc = subprocess.Popen([*cmd, "--out", str(killed)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + 300
    while not (killed / "runs" / "run_00000.npz").exists():
        assert proc.poll() is None, "collection ended before it could be killed"
        assert time.monotonic() < deadline
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (killed / "tiles").exists()
    subprocess.run([*cmd, "--out", str(killed)], check=True, capture_output=True, timeout=600)
    a, b = _tiles(reference), _tiles(killed)
    assert a.keys() == b.keys()
    for name in a:
        for key in TILE_FIELDS:
            np.testing.assert_array_equal(a[name][key], b[name][key], err_msg=f"{name}:{key}")


@pytest.mark.slow
def test_record_writes_a_valid_rerun_file_and_leaves_the_data_alone(
    small_scene: Path, tmp_path: Path, datasets: dict[str, Path]
) -> None:
    pytest.importorskip("rerun")
    from tests.scate_gym.test_recording import printed_chunks, verify

    rrd = tmp_path / "run0.rrd"
    folder = tmp_path / "recorded"
    collect(_config(small_scene, "compact_car"), folder, progress=False, record=rrd)
    verify(rrd)
    entities = printed_chunks(rrd)
    assert "/world/vehicle" in entities and "/world/lidar/semantic" in entities
    # Recording only reads: the dataset equals the unrecorded one.
    a, b = _tiles(datasets["compact_car"]), _tiles(folder)
    assert a.keys() == b.keys()
    for name in a:
        for key in TILE_FIELDS:
            np.testing.assert_array_equal(a[name][key], b[name][key])
