"""Table I against each vehicle's own ground truth, per terrain, and over training draws."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from scate_gym.collect.dataset import PUDataset
from scate_gym.collect.pipeline import CollectConfig, collect
from scate_gym.collect.runner import RunConfig
from scate_gym.semantics import OBSTACLE_CLASSES, SemanticClass
from scate_gym.terrain import generate, load_scene
from scate_gym.vehicle import load_vehicle
from scate_model.learn.data import TrainingData
from scate_model.learn.evaluate import (
    EvalResult,
    TerrainTruth,
    auroc,
    class_shares,
    evaluate,
    truth_rates,
)
from scate_model.learn.table import summarize_draws, table_rows, write_table
from tests.scate_gym.collect.scenes import write_small_random_scene

G, B, T = int(SemanticClass.GROUND), int(SemanticClass.BUMP), int(SemanticClass.TREE)


@pytest.fixture(scope="module")
def random_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The compact car on two test terrains of a small procedural scene, one 3 s run each."""
    scene = write_small_random_scene(tmp_path_factory.mktemp("scene"))
    folder = tmp_path_factory.mktemp("random_test")
    config = CollectConfig(
        vehicle="compact_car",
        scene=str(scene),
        runs=1,
        lidar="tiny",
        run=RunConfig(duration_s=3.0),
        tile_m=12.0,
        margin_m=3.0,
        terrain_seeds=(100, 101),
        split="test",
    )
    collect(config, folder, progress=False)
    return folder


def test_truth_rates_grade_on_the_vehicles_own_labels() -> None:
    # 4 ground points the vehicle can drive, 4 bumps it cannot, 2 trees
    sem = np.array([G] * 4 + [B] * 4 + [T] * 2)
    truth = np.array([True] * 4 + [False] * 6)
    # the map accepts the ground and 2 of the 4 bumps, rejects the trees
    score = np.array([0.9, 0.8, 0.7, 0.6, 0.9, 0.6, 0.1, 0.2, 0.0, 0.3])
    r = truth_rates(score, truth, sem)
    assert r["tpr_gt_traversable"] == 1.0
    assert r["tpr_gt_non_traversable"] == pytest.approx(4 / 6)
    assert r["mean_tpr_gt"] == pytest.approx(0.5 * (1.0 + 4 / 6))
    # the semantic AUROC would count the bumps as positives; this one does not
    assert r["auroc_gt"] == pytest.approx(auroc(score, truth))
    assert r["auroc_gt"] < 1.0 and auroc(score, sem != T) != r["auroc_gt"]
    one_side = truth_rates(score, np.ones(10, bool), sem)  # a truth without a negative
    assert math.isnan(one_side["auroc_gt"]) and math.isnan(one_side["tpr_gt_non_traversable"])
    with pytest.raises(ValueError, match="one length"):
        truth_rates(score, truth[:3], sem)


def test_class_shares_put_the_map_beside_the_truth() -> None:
    sem = np.array([B] * 4 + [G] * 2)
    score = np.array([0.9, 0.1, 0.2, 0.3, 0.9, 0.9])
    truth = np.array([True, True, True, False, True, True])
    shares = class_shares(score, sem, truth)
    assert shares["BUMP"] == {"points": 4, "map_traversable": 0.25, "truth_traversable": 0.75}
    assert shares["GROUND"]["map_traversable"] == 1.0 and "TREE" not in shares
    assert "truth_traversable" not in class_shares(score, sem)["BUMP"]


def _result(vehicle: str, method: str, auroc_: float, ckpt: str, group: int = -1, **kw):
    base = dict(
        method=method,
        vehicle=vehicle,
        auroc=auroc_,
        mean_tpr=0.9,
        tpr_traversable=0.9,
        tpr_non_traversable=0.9,
        mean_class_tpr=0.9,
        tpr={"BUMP": 0.5},
        points={"BUMP": 10},
        reg_pairs=1,
        reg_nll=0.0,
        reg_mae_rel=0.1,
        reg_coverage_1sigma=0.7,
        checkpoint=ckpt,
        group=group,
        scene="eval",
    )
    base.update(kw)
    return EvalResult(**base)


def test_draws_summarise_as_mean_min_max_and_count() -> None:
    assert summarize_draws([0.9, 0.7, 0.8]) == {
        "mean": pytest.approx(0.8),
        "min": 0.7,
        "max": 0.9,
        "n": 3,
    }
    nan = summarize_draws([0.9, float("nan")])
    assert math.isnan(nan["mean"]) and nan["n"] == 2
    with pytest.raises(ValueError, match="at least one draw"):
        summarize_draws([])


def test_a_group_of_seeds_is_one_row_with_its_spread(tmp_path: Path) -> None:
    results = [
        _result("suv", "scate", 0.90, "s0.pt", 0, auroc_gt=0.80),
        _result("suv", "scate", 0.96, "s1.pt", 0, auroc_gt=0.86),
        _result("suv", "scate", 0.93, "s2.pt", 0, auroc_gt=0.83),
        _result("suv", "nnpu", 0.85, "n.pt"),
        # the same draws on another dataset: a row of their own there
        _result("suv", "scate", 0.70, "s0.pt", 0, scene="random test 100-101"),
    ]
    rows = table_rows(results)
    assert [(r.scene, r.label, len(r.results)) for r in rows] == [
        ("eval", "scate", 3),
        ("eval", "nnpu", 1),
        ("random test 100-101", "scate", 1),
    ]
    assert rows[0].figure("auroc") == {"mean": pytest.approx(0.93), "min": 0.9, "max": 0.96, "n": 3}
    write_table(results, tmp_path)
    md = (tmp_path / "table_I.md").read_text()
    assert "| scate | 0.9300 (0.9000-0.9600, n=3) |" in md
    assert "0.8300 (0.8000-0.8600, n=3)" in md  # the own-truth AUROC
    assert "| nnpu | 0.8500 |" in md and "## random test 100-101" in md
    draws = list(csv.DictReader(io.StringIO((tmp_path / "table_I_draws.csv").read_text())))
    assert [d["draws"] for d in draws] == ["3", "1", "1"]
    assert draws[0]["auroc_min"] == "0.9000" and draws[0]["auroc_max"] == "0.9600"
    assert draws[0]["checkpoints"] == "s0.pt s1.pt s2.pt"
    per_ckpt = list(csv.DictReader(io.StringIO((tmp_path / "table_I.csv").read_text())))
    assert len(per_ckpt) == 5 and per_ckpt[1]["auroc_gt"] == "0.8600"


def test_a_group_of_two_vehicles_or_methods_is_refused() -> None:
    with pytest.raises(ValueError, match=r"mixes suv scate .* and compact_car scate"):
        table_rows(
            [_result("suv", "scate", 0.9, "a", 0), _result("compact_car", "scate", 0.9, "b", 0)]
        )
    with pytest.raises(ValueError, match="one vehicle and method"):
        table_rows([_result("suv", "scate", 0.9, "a", 1), _result("suv", "nnpu", 0.9, "b", 1)])


class _FakePredictor:
    """Scores a point 1 where x > 0, else 0; forces of one static load. No network."""

    method, vehicle, num_wheels, min_points, static_wheel_load_n = "fake", "compact_car", 4, 1, 1.0

    def features(self, points: np.ndarray) -> torch.Tensor:
        self._x = torch.from_numpy(np.asarray(points[:, 0], np.float32))
        return torch.zeros(len(points), 1)

    def score(self, feats: torch.Tensor) -> torch.Tensor:
        return (self._x > 0).float()

    def wheel_force(self, feats, speed, heading, wheel):
        return torch.ones(len(feats)), torch.ones(len(feats))


def test_evaluate_labels_each_point_on_its_own_terrain(random_dataset: Path) -> None:
    """Every tile's points go to the truth of the terrain that tile was collected on, once
    per terrain; the pooled and per-terrain figures are those of the labels returned."""
    data = TrainingData(random_dataset)
    calls: list[int] = []
    truth_of: dict[int, np.ndarray] = {}

    def truth(seed: int, xyz: np.ndarray, sem: np.ndarray) -> np.ndarray:
        calls.append(seed)
        labels = (xyz[:, 1] > 0) & ~np.isin(sem, list(OBSTACLE_CLASSES))
        truth_of[seed] = labels
        return labels

    result, cloud = evaluate(_FakePredictor(), data, truth=truth)
    assert sorted(calls) == [100, 101] and result.terrain_seeds == [100, 101]
    expected_seed = np.concatenate(
        [
            np.full(int(data.dataset.load_tile(i)["core"].sum()), data.dataset.tile_terrain_seed(i))
            for i in range(len(data.tiles))
        ]
    )
    np.testing.assert_array_equal(cloud.terrain_seed, expected_seed)
    assert result.scene == "small_random test 100-101" and result.split == "test"
    # the predictor's x > 0 against the truth's y > 0: rates by hand
    known = np.isin(cloud.semantic, list(range(10)))
    t, s = cloud.truth[known], cloud.score[known]
    assert result.tpr_gt_traversable == pytest.approx(float((s[t] >= 0.5).mean()))
    assert result.tpr_gt_non_traversable == pytest.approx(float((s[~t] < 0.5).mean()))
    assert result.auroc_gt == pytest.approx(auroc(s, t))
    assert set(result.per_terrain) == {"100", "101"}
    assert sum(f["points"] for f in result.per_terrain.values()) == len(cloud.score)
    sel = cloud.terrain_seed == 101
    np.testing.assert_array_equal(cloud.truth[sel], truth_of[101])
    assert result.per_terrain["101"]["auroc_gt"] == pytest.approx(
        auroc(cloud.score[sel & known], cloud.truth[sel & known])
    )
    shares = result.class_shares["GROUND"]
    ground = cloud.semantic == G
    assert shares["truth_traversable"] == pytest.approx(float(cloud.truth[ground].mean()))


def test_terrain_truth_rebuilds_each_terrain_and_labels_with_the_ground_truth(
    random_dataset: Path,
) -> None:
    manifest = PUDataset(random_dataset).manifest
    seen: list[int] = []

    def labeller(terrain, spec, xyz, sem):
        seen.append(terrain.seed)
        assert spec.name == "compact_car"
        return xyz[:, 0] > terrain.start.x_m  # a label that depends on the terrain

    truth = TerrainTruth(manifest, labeller=labeller)
    xyz = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [-5.0, 1.0, 0.0]])
    sem = np.array([G, G, T])
    spec = load_scene(manifest["config"]["scene"])
    for seed in (100, 101):
        np.testing.assert_array_equal(
            truth(seed, xyz, sem), xyz[:, 0] > generate(spec, seed).start.x_m
        )
    truth(100, xyz, sem)  # the same points again: from the cache
    assert seen == [100, 101]
    with pytest.raises(ValueError, match="records no scene"):
        TerrainTruth({"config": {}, "vehicle": manifest["vehicle"]}, labeller=labeller)


def test_the_default_truth_is_the_vehicles_ground_truth(random_dataset: Path) -> None:
    from scate_gym.ground_truth import ground_truth

    manifest = PUDataset(random_dataset).manifest
    truth = TerrainTruth(manifest)
    terrain = truth.terrain(100)
    rng = np.random.default_rng(0)
    xyz = np.c_[rng.uniform(-14, 14, (200, 2)), np.zeros(200)]
    sem = np.where(np.arange(200) % 5 == 0, T, G)
    labels = truth(100, xyz, sem)
    assert not labels[sem == T].any()
    expected = ground_truth(terrain, load_vehicle("compact_car")).at(xyz[:, 0], xyz[:, 1])
    np.testing.assert_array_equal(labels[sem == G], expected[sem == G])


def test_training_reads_a_dataset_of_several_terrains(random_dataset: Path) -> None:
    """scate-train's data pipeline draws crops from the tiles of every terrain."""
    from tests.scate_model.conftest import TINY_MODEL

    data = TrainingData(random_dataset)
    seeds = {data.dataset.tile_terrain_seed(i) for i in range(len(data.tiles))}
    assert seeds == {100, 101} and data.num_positive > 0
    rng = np.random.default_rng(0)
    largest = max(len(t.points) for t in data.tiles if len(t.track_xy))
    size = min(512, largest)
    drawn = {data.crop(rng, crop_points=size, model=TINY_MODEL).tile for _ in range(40)}
    assert {data.dataset.tile_terrain_seed(i) for i in drawn} == {100, 101}


def test_training_on_the_first_terrains_loads_their_tiles_only(random_dataset: Path) -> None:
    """``TrainingData(terrains=N)`` (``scate-train --terrains N``): the growth curve's data."""
    from scate_model.learn.data import DataError
    from scate_model.learn.train import dataset_record

    full = TrainingData(random_dataset)
    first = TrainingData(random_dataset, terrains=1)
    assert first.terrain_seeds == [100] and full.terrain_seeds == [100, 101]
    ds = first.dataset
    assert {ds.tile_terrain_seed(i) for i in first.tile_index} == {100}
    assert 0 < len(first.tiles) < len(full.tiles)
    for tile, i in zip(first.tiles, first.tile_index, strict=True):
        np.testing.assert_array_equal(tile.points, full.tiles[full.tile_index.index(i)].points)
    assert dataset_record(first)["terrain_seeds"] == [100]
    assert "terrain_seeds" not in dataset_record(full)
    with pytest.raises(DataError, match=r"terrains=3: .* holds 2 terrain\(s\).*give 1 to 2"):
        TrainingData(random_dataset, terrains=3)


@dataclasses.dataclass(frozen=True)
class _Config:
    seed: int = 0
    steps: int = 10


def _fakes(monkeypatch: pytest.MonkeyPatch, specs: dict[str, tuple[str, str, int]]) -> None:
    """``Predictor.from_checkpoint(path)`` gives a fake of (vehicle, method, seed) per path."""
    from scate_model.learn.predictor import Predictor

    def load(path, device="cpu"):
        fake = _FakePredictor()
        fake.vehicle, fake.method, seed = specs[str(path)]
        fake.config = _Config(seed=seed)
        return fake

    monkeypatch.setattr(Predictor, "from_checkpoint", staticmethod(load))


def test_eval_command_pools_draws_and_refuses_mixed_groups(
    random_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    from scate_model.cli.eval import main

    paths = {name: tmp_path / f"{name}.pt" for name in ("s0", "s1", "suv", "copy")}
    for i, p in enumerate(paths.values()):
        p.write_bytes(b"weights %d" % (i if p.stem != "copy" else 0))  # copy = s0's bytes
    _fakes(
        monkeypatch,
        {
            str(paths["s0"]): ("compact_car", "fake", 0),
            str(paths["s1"]): ("compact_car", "fake", 1),
            str(paths["suv"]): ("suv", "fake", 0),
            str(paths["copy"]): ("compact_car", "fake", 0),
        },
    )
    base = ["--data", str(random_dataset), "--quiet", "--no-figures"]
    out = tmp_path / "out"
    assert main(["--group", str(paths["s0"]), str(paths["suv"]), *base, "--out", str(out)]) == 2
    assert "--group mixes compact_car fake" in capsys.readouterr().err
    assert main(["--group", str(paths["s0"]), str(paths["copy"]), *base, "--out", str(out)]) == 2
    assert "are the same checkpoint" in capsys.readouterr().err
    assert main([*base, "--out", str(out)]) == 2
    assert "give checkpoints" in capsys.readouterr().err
    assert not out.exists()
    assert main(["--group", str(paths["s0"]), str(paths["s1"]), *base, "--out", str(out)]) == 0
    md = (out / "table_I.md").read_text()
    assert "## small_random test 100-101" in md and "Unseen terrain" in md
    assert "n=2)" in md and "AUROC (own truth)" in md and "Per terrain" in md
    terrains = list(csv.DictReader(io.StringIO((out / "table_I_terrains.csv").read_text())))
    assert sorted({r["terrain_seed"] for r in terrains}) == ["100", "101"] and len(terrains) == 4
    payload = json.loads((out / "results.json").read_text())
    assert payload["rows"][0]["checkpoints"] == [str(paths["s0"]), str(paths["s1"])]
    assert set(payload["checkpoint_sha256"]) == {str(paths["s0"]), str(paths["s1"])}


def test_test_split_datasets_are_refused_for_training(random_dataset: Path) -> None:
    from scate_model.learn.data import DataError, check_trainable

    manifest = PUDataset(random_dataset).manifest
    with pytest.raises(DataError, match=r"test-split terrains.*scate-eval only"):
        check_trainable(manifest, random_dataset)
    check_trainable({**manifest, "scene": {**manifest["scene"], "split": "train"}})
    check_trainable({"scene": {"name": "train", "terrain_seed": 0}})  # a fixed scene


def test_many_terrains_read_as_their_median_and_range(tmp_path: Path) -> None:
    per = {
        str(s): {"points": 10, "auroc": 0.5 + 0.04 * i, "mean_tpr": 0.7}
        for i, s in enumerate(range(100, 112))
    }
    write_table([_result("suv", "scate", 0.9, "a.pt", per_terrain=per)], tmp_path)
    md = (tmp_path / "table_I.md").read_text()
    # 12 terrains, AUROC 0.50 ... 0.94: median 0.72
    assert "Over the 12 terrains" in md and "| suv | scate | 0.7200 (0.5000-0.9400) |" in md
    rows = list(csv.DictReader(io.StringIO((tmp_path / "table_I_terrains.csv").read_text())))
    assert len(rows) == 12 and rows[-1]["auroc"] == "0.9400"


def test_scate_train_refuses_a_test_split_dataset(random_dataset: Path, tmp_path: Path, capsys):
    from scate_model.cli.train import main as train_main

    code = train_main(
        [
            "--data",
            str(random_dataset),
            "--method",
            "scate",
            "--out",
            str(tmp_path / "m.pt"),
            "--steps",
            "1",
        ]
    )
    assert code == 2
    assert "test-split terrains" in capsys.readouterr().err
    assert not (tmp_path / "m.pt").exists()
