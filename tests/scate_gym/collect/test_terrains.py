"""Collection on procedural terrains: seed lists and splits, the refusal of test terrains for
training, per-terrain records in the manifest, the rebuilt terrain, and resuming."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from scate_gym.collect.dataset import TILE_FIELDS, PUDataset
from scate_gym.collect.pipeline import CollectConfig, collect
from scate_gym.collect.runner import RunConfig
from scate_gym.collect.terrains import (
    TerrainMismatchError,
    check_terrain_seeds,
    dataset_terrain,
    format_seeds,
    parse_seeds,
    split_range,
    terrain_digest,
)
from scate_gym.terrain import generate, load_scene
from tests.scate_gym.collect.scenes import write_small_random_scene


@pytest.fixture(scope="module")
def random_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_small_random_scene(tmp_path_factory.mktemp("scenes"))


def _config(
    scene: Path | str, terrain_seeds: tuple[int, ...] | None, split: str | None, **kw
) -> CollectConfig:
    base = dict(
        vehicle="compact_car",
        scene=str(scene),
        runs=1,
        lidar="tiny",
        run=RunConfig(duration_s=3.0),
        tile_m=12.0,
        margin_m=3.0,
        terrain_seeds=terrain_seeds,
        split=split,
    )
    base.update(kw)
    return CollectConfig(**base)


@pytest.fixture(scope="module")
def two_terrains(random_scene: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two test-split terrains, one 3 s run each."""
    folder = tmp_path_factory.mktemp("two_terrains")
    collect(_config(random_scene, (101, 100), "test"), folder, progress=False)
    return folder


def test_seed_lists_parse_inclusive_ranges_and_print_back() -> None:
    assert parse_seeds("1000000-1000004") == tuple(range(1000000, 1000005))
    assert parse_seeds("7, 1-3") == (7, 1, 2, 3)
    assert format_seeds([3, 1, 2, 7, 9, 10]) == "1-3,7,9-10"
    assert parse_seeds(format_seeds([3, 1, 2, 7, 9, 10])) == (1, 2, 3, 7, 9, 10)
    for bad, match in (("1x", "not an integer"), ("5-2", "ends before"), ("1,1", "twice")):
        with pytest.raises(ValueError, match=match):
            parse_seeds(bad)


def test_splits_are_disjoint_and_val_is_the_end_of_train() -> None:
    spec = load_scene("random")
    train, val, test = (split_range(spec, s) for s in ("train", "val", "test"))
    assert train == (0, 900000) and val == (900000, 1000000) and test == (1000000, 1000100)
    with pytest.raises(ValueError, match=r"unknown split 'dev'.*\['train', 'val', 'test'\]"):
        split_range(spec, "dev")
    with pytest.raises(ValueError, match="fixed layout"):
        split_range(load_scene("eval"), "train")


def test_test_terrains_are_refused_for_training_and_validation() -> None:
    spec = load_scene("random")
    for split in ("train", "val"):
        with pytest.raises(ValueError, match=rf"1000003 belong to the test split.*never.*{split}"):
            check_terrain_seeds(spec, (5, 1000003), split)
    with pytest.raises(ValueError, match=r"outside the test split.*'val'"):
        check_terrain_seeds(spec, (950000,), "test")
    with pytest.raises(ValueError, match=r"outside the train split.*'no split'"):
        check_terrain_seeds(spec, (2000000,), "train")
    check_terrain_seeds(spec, (0, 899999), "train")  # no error


def test_bad_collections_fail_before_writing(tmp_path: Path, random_scene: Path) -> None:
    cases = [
        (dict(terrain_seeds=(104,), split="train"), "belong to the test split"),
        (dict(terrain_seeds=(95,), split="train"), r"outside the train split.*'val'"),
        (dict(terrain_seeds=None, split=None), r"procedural.*--terrain-seeds"),
    ]
    for i, (kw, match) in enumerate(cases):
        with pytest.raises(ValueError, match=match):
            collect(_config(random_scene, kw["terrain_seeds"], kw["split"]), tmp_path / str(i),
                    progress=False)  # fmt: skip
        assert not (tmp_path / str(i)).exists()
    with pytest.raises(ValueError, match="fixed layout"):
        collect(_config("eval", (1,), "train"), tmp_path / "fixed", progress=False)
    with pytest.raises(ValueError, match="go together"):
        _config(random_scene, (1,), None)
    with pytest.raises(ValueError, match="distinct"):
        _config(random_scene, (1, 1), "train")


def test_collect_command_refuses_test_terrains_for_training(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from scate_gym.cli.collect import main

    out = tmp_path / "data"
    args = ["--vehicle", "suv", "--scene", "random", "--out", str(out), "--runs", "1"]
    assert main([*args, "--terrain-seeds", "0-2,1000000", "--split", "train"]) == 2
    assert "1000000 belong to the test split" in capsys.readouterr().err
    assert main([*args, "--terrain-seeds", "0-x", "--split", "train"]) == 2
    assert "not an integer or an inclusive range" in capsys.readouterr().err
    assert main([*args, "--terrain-seeds", "0-2"]) == 2
    assert "go together" in capsys.readouterr().err
    assert not out.exists()


def test_collect_command_collects_a_split_of_terrains(
    random_scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from scate_gym.cli.collect import main

    out = tmp_path / "val"
    args = ["--vehicle", "compact_car", "--scene", str(random_scene), "--out", str(out)]
    args += ["--runs", "1", "--run-duration-s", "2", "--lidar", "tiny", "--quiet"]
    assert main([*args, "--terrain-seeds", "90", "--split", "val"]) == 0
    assert f"{out} (1 val terrain): " in capsys.readouterr().out
    data = PUDataset(out)
    assert data.split == "val" and data.terrain_seeds == [90]
    assert data.manifest["config"]["split"] == "val"


def test_a_random_dataset_records_its_split_seeds_and_terrains(
    two_terrains: Path, random_scene: Path
) -> None:
    data = PUDataset(two_terrains)
    manifest = data.manifest
    assert data.split == "test" and data.terrain_seeds == [101, 100]
    assert manifest["config"]["terrain_seeds"] == [101, 100]
    assert sorted(manifest["runs"]) == [f"s{s:07d}_run_00000.npz" for s in (100, 101)]
    spec = load_scene(random_scene)
    for seed in (100, 101):
        assert manifest["scene"]["terrain_sha256"][str(seed)] == terrain_digest(
            generate(spec, seed)
        )
    seeds = [data.tile_terrain_seed(i) for i in range(len(data))]
    assert set(seeds) == {100, 101}
    for i, seed in enumerate(seeds):
        assert data.tiles[i]["file"].startswith(f"s{seed:07d}_tile_")
    # each terrain's points lie where that terrain's own runs drove: both terrains' tiles
    # share the world frame, so the per-tile seed is what tells them apart
    assert manifest["counts"]["points"] == sum(t["points"] for t in data.tiles)
    per_terrain = {s: manifest["terrains"][str(s)]["counts"]["points"] for s in (100, 101)}
    assert sum(per_terrain.values()) == manifest["counts"]["points"]
    assert manifest["counts"]["sim_time_s"] == pytest.approx(2 * 3.0)


def test_the_terrain_is_rebuilt_and_checked_from_the_manifest(
    two_terrains: Path, random_scene: Path, tmp_path: Path
) -> None:
    manifest = PUDataset(two_terrains).manifest
    terrain = dataset_terrain(manifest, 100)
    assert terrain.seed == 100
    assert np.array_equal(terrain.heights_m, generate(load_scene(random_scene), 100).heights_m)
    with pytest.raises(ValueError, match="not in this dataset"):
        dataset_terrain(manifest, 102)
    with pytest.raises(ValueError, match="holds 2 terrains"):
        dataset_terrain(manifest)
    changed = json.loads(json.dumps(manifest))
    changed["scene"]["terrain_sha256"]["100"] = "0" * 64
    with pytest.raises(TerrainMismatchError, match="rebuilds differently"):
        dataset_terrain(changed, 100)


class _Stop(Exception):
    pass


def test_an_interrupted_collection_resumes_to_the_same_dataset(
    two_terrains: Path, random_scene: Path, tmp_path: Path
) -> None:
    """Stopped after the first terrain's run (that terrain built, the second not), the same
    call resumes and gives the dataset of the uninterrupted collection, bit for bit."""
    folder = tmp_path / "resumed"

    def stop(k: int) -> None:
        if k == 0:
            raise _Stop

    config = _config(random_scene, (101, 100), "test")
    with pytest.raises(_Stop):
        collect(config, folder, progress=False, on_run_done=stop)
    partial = json.loads((folder / "manifest.json").read_text())
    assert "tiles" not in partial and list(partial["runs"]) == ["s0000101_run_00000.npz"]
    with pytest.raises(Exception, match="not finished"):
        PUDataset(folder)
    collect(config, folder, progress=False)
    a, b = PUDataset(two_terrains), PUDataset(folder)
    assert [t["file"] for t in a.tiles] == [t["file"] for t in b.tiles]
    for i in range(len(a)):
        ta, tb = a.load_tile(i), b.load_tile(i)
        for key in TILE_FIELDS:
            np.testing.assert_array_equal(ta[key], tb[key], err_msg=f"{a.tiles[i]['file']}:{key}")
        np.testing.assert_array_equal(a.load_semantic(i), b.load_semantic(i))
    # another terrain list is another configuration
    with pytest.raises(ValueError, match="another configuration"):
        collect(_config(random_scene, (101, 100, 102), "test"), folder, progress=False)


def test_training_runs_are_seeded_per_terrain(random_scene: Path, tmp_path: Path) -> None:
    """A terrain's runs do not depend on which other terrains the collection holds: terrain
    3 alone gives the tiles it gives beside terrain 4."""
    one = collect(_config(random_scene, (3,), "train"), tmp_path / "one", progress=False)
    two = collect(_config(random_scene, (4, 3), "train"), tmp_path / "two", progress=False)
    assert one["scene"]["split"] == "train"
    a, b = PUDataset(tmp_path / "one"), PUDataset(tmp_path / "two")
    mine = [i for i in range(len(b)) if b.tile_terrain_seed(i) == 3]
    assert [t["file"] for t in a.tiles] == [b.tiles[i]["file"] for i in mine] and mine
    for i, j in enumerate(mine):
        ta, tb = a.load_tile(i), b.load_tile(j)
        for key in TILE_FIELDS:
            np.testing.assert_array_equal(ta[key], tb[key])
    assert len(two["tiles"]) > len(one["tiles"])
