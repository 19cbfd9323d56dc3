"""``scate-diag``: each subcommand's figures on the synthetic dataset and a tiny checkpoint."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import scate_gym  # noqa: F401 - registers the environments
from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Obstacle, Pose2D
from scate_model.cli.diag import main
from scate_model.learn.data import TrainingData
from scate_model.learn.diagnose import _rates, balanced_accuracy
from scate_model.learn.evaluate import evaluate
from scate_model.learn.predictor import Predictor
from scate_model.learn.train import train
from scate_model.nav.agents import SMPPIAgent
from scate_model.nav.diagnose import cost_terms, costmap_classes
from tests.conftest import make_terrain
from tests.scate_model.conftest import tiny_config, tiny_config_toml
from tests.scate_model.nav.test_agents import FAST, LIDAR, MAP
from tests.scate_model.nav.test_costmap import HeightPredictor

GROUND, TREE = int(SemanticClass.GROUND), int(SemanticClass.TREE)


@pytest.fixture(scope="module")
def ckpt(synthetic_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 4-step ScaTE checkpoint, with its run folder (losses.csv) as ``<work>/model.pt``."""
    work = tmp_path_factory.mktemp("diag") / "run"
    data = TrainingData(synthetic_dataset)
    train(tiny_config(steps=4), data, generator=torch.Generator().manual_seed(0), out_dir=work,
          progress=False)  # fmt: skip
    return work / "model.pt"


def _run(argv: list[str], out: Path) -> dict | list:
    assert main([*argv, "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_balanced_accuracy_is_the_mean_of_the_two_rates() -> None:
    score = np.array([0.9, 0.8, 0.2, 0.6])
    semantic = np.array([GROUND, GROUND, TREE, TREE])
    rates = balanced_accuracy(score, semantic, np.array([0.5, 0.7, 1.0]))
    np.testing.assert_allclose(rates, [0.75, 1.0, 0.5])  # (1 + .5)/2, (1 + 1)/2, (0 + 1)/2
    with pytest.raises(ValueError, match="need terrain and obstacle points"):
        balanced_accuracy(score[:2], semantic[:2], np.array([0.5]))


def test_a_rule_and_the_grid_agree_on_a_threshold_between_two_float32_values() -> None:
    """The rules' rates and :func:`balanced_accuracy` compare in float64 alike, so a threshold
    just above a float32 score puts that score on the same side in both."""
    score = np.array([0.3, 0.3, 0.3, 0.9], dtype=np.float32)
    semantic = np.array([GROUND, GROUND, TREE, TREE])
    t = float(np.float32(0.3)) + 1e-9
    assert _rates(score, semantic, t)["mean_tpr"] == balanced_accuracy(score, semantic, [t])[0]
    assert _rates(score, semantic, t)["tpr_traversable"] == 0.0


def test_class_scores_match_the_eval_cloud(ckpt: Path, synthetic_dataset: Path, tmp_path: Path):
    r = _run(["class-scores", str(ckpt), str(synthetic_dataset), "--percentiles", "10", "90"],
             tmp_path / "c.json")  # fmt: skip
    _, cloud = evaluate(Predictor.from_checkpoint(ckpt), TrainingData(synthetic_dataset))
    assert set(r["classes"]) == {"GROUND", "TREE"}
    for name, c in (("GROUND", GROUND), ("TREE", TREE)):
        s = cloud.score[cloud.semantic == c]
        assert r["classes"][name]["points"] == len(s)
        np.testing.assert_allclose(r["classes"][name]["percentiles"], np.percentile(s, [10, 90]))
    assert r["best"]["mean_tpr"] >= r["mean_tpr"] - 1e-9  # the best threshold is at least 0.5's
    assert main(["class-scores", str(ckpt), str(tmp_path)]) == 2  # not a dataset


def test_thresholds_score_each_rule_on_the_data(
    ckpt: Path, synthetic_dataset: Path, tmp_path: Path
) -> None:
    argv = ["thresholds", str(ckpt), str(synthetic_dataset), "--train-data", str(synthetic_dataset)]
    r = _run([*argv, "--tiles", "1", "--shares", "0.9"], tmp_path / "t.json")
    rules = {x["rule"]: x for x in r["rules"]}
    assert {"0.5", "Otsu, training tiles' scores", "Otsu, their logit"} <= set(rules)
    assert ("contact share 0.9" in rules) == r["stored_quantiles"]
    _, cloud = evaluate(Predictor.from_checkpoint(ckpt), TrainingData(synthetic_dataset))
    for x in rules.values():
        expected = balanced_accuracy(cloud.score, cloud.semantic, np.array([x["threshold"]]))[0]
        assert x["mean_tpr"] == pytest.approx(expected)
        assert x["mean_tpr"] == pytest.approx(
            0.5 * (x["tpr_traversable"] + x["tpr_non_traversable"])
        )
        assert x["mean_tpr"] <= r["best"]["mean_tpr"] + 1e-3  # the grid's best bounds every rule
    assert main([*argv, "--shares", "1.5"]) == 2


def test_pu_auc_reads_the_positives_of_the_drawn_tiles(
    ckpt: Path, synthetic_dataset: Path, tmp_path: Path
) -> None:
    rows = _run(["pu-auc", str(synthetic_dataset), str(ckpt), "--tiles", "1"], tmp_path / "p.json")
    data = TrainingData(synthetic_dataset)
    (row,) = rows
    assert row["points"] == int(data.dataset.load_tile(0)["core"].sum())
    assert row["positive_share"] == pytest.approx(float(data.tiles[0].positive.mean()))
    assert 0.0 <= row["pu_auc"] <= 1.0 and 0.0 <= row["train_pn_auc"] <= 1.0


def test_crop_prior_counts_terrain_among_unlabeled_crop_points(
    synthetic_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "c.toml"
    config.write_text('method = "nnpu"\n' + tiny_config_toml())
    rows = _run(["crop-prior", str(synthetic_dataset), "--config", str(config), "--batches", "2"],
                tmp_path / "cp.json")  # fmt: skip
    (row,) = rows
    # crops centred near the driven ground strip: unlabeled points mostly ground, some labelled
    assert 0.5 < row["terrain_share_of_unlabeled"] <= 1.0 and row["class_prior"] == 0.5
    assert 0.0 < row["labelled_share"] < 0.5
    assert main(["crop-prior", str(synthetic_dataset), "--config", "nnpu_typo"]) == 2
    assert "['nnpu', 'scate', 'soft_svdd', 'svdd']" in capsys.readouterr().err


def test_seeds_table_counts_a_checkpoint_once_and_reads_its_objective(
    ckpt: Path, tmp_path: Path
) -> None:
    from scate_model.learn.train import final_objective

    row = {"checkpoint": str(ckpt), "vehicle": "suv", "method": "scate", "auroc": 0.7,
           "mean_tpr": 0.6, "tpr_traversable": 0.5, "tpr_non_traversable": 0.7}  # fmt: skip
    copy = tmp_path / "copy.pt"
    copy.write_bytes(ckpt.read_bytes())
    for name, path in (("a", copy), ("b", ckpt)):
        (tmp_path / name).mkdir()
        payload = {"results": [{**row, "checkpoint": str(path)}]}
        (tmp_path / name / "results.json").write_text(json.dumps(payload))
    r = _run(["seeds", str(tmp_path / "a"), str(tmp_path / "b"), "--summary"], tmp_path / "s.json")
    (only,) = r["rows"]  # the same weights in two files: one row, the last one's
    assert only["checkpoint"] == str(ckpt) and only["seed"] == 0 and only["steps"] == 4
    assert only["objective"] == pytest.approx(final_objective(ckpt.parent / "losses.csv"))
    (summary,) = r["summary"]
    assert summary["seeds"] == [0] and summary["auroc_mean"] == 0.7
    assert summary["paper_order"] == {"auroc_mean": None, "mean_tpr_mean": None}
    assert main(["seeds", str(tmp_path)]) == 2  # no results.json


@pytest.fixture(scope="module")
def tree_env():
    tree = Obstacle("cylinder", TREE, (0.0, 3.0, 3.0), (0.5, 0.5, 6.0))
    terrain = make_terrain(size_m=(40.0, 16.0), obstacles=(tree,), start=Pose2D(-6.0, 0.0, 0.0),
                           goal=Pose2D(15.0, 0.0, 0.0))  # fmt: skip
    e = gym.make("ScaTE-OffRoad-v0", vehicle="compact_car", scene=terrain, lidar=LIDAR)
    yield e
    e.close()


def test_cost_terms_split_each_rollout_total_into_its_terms(tree_env: gym.Env) -> None:
    torch.set_num_threads(1)
    agent = SMPPIAgent("compact_car", predictor=HeightPredictor(), costmap=MAP, **FAST)
    r = cost_terms(tree_env, agent, seed=0, steps=5, every=2, ahead=3, behind=2)
    assert [p["step"] for p in r["plans"]] == [0, 2, 4] and r["steps"] == 5
    assert all({"uncertainty", "stabilizing", "goal"} <= set(p["costs"]) for p in r["plans"])
    ahead = [x["ahead_m"] for x in r["rollouts"]]
    assert len(ahead) == 5 and ahead[:3] == sorted(ahead[:3], reverse=True)
    assert min(ahead[:3]) >= max(ahead[3:])
    for x in r["rollouts"]:
        if np.isfinite(x["total"]):
            # the controller's total adds SMPPI's own action-smoothness cost (>= 0) to the terms
            assert x["total"] >= sum(x["terms"].values()) - 1e-3
        assert {"wheels_blocked", "wheels_unseen"} <= set(x["uncertainty_parts"])
    with pytest.raises(ValueError, match="steps and every"):
        cost_terms(tree_env, agent, seed=0, steps=0)


def test_costmap_classes_label_cells_by_the_true_class(tree_env: gym.Env) -> None:
    torch.set_num_threads(1)
    agent = SMPPIAgent("compact_car", predictor=HeightPredictor(), costmap=MAP, **FAST)
    r = costmap_classes(tree_env, agent, seed=0, steps=3)
    assert r["known_cells"] > 0 and "GROUND" in r["classes"]
    ground = r["classes"]["GROUND"]
    below = list(ground["query_below"].values())  # levels 0.5, 0.4, ... 0.1
    assert below == sorted(below, reverse=True) and all(0.0 <= b <= 1.0 for b in below)
    # HeightPredictor scores flat ground 1: most ground cells are traversable
    assert ground["query_q10_q50"][1] >= 0.5 and below[0] < 0.5
    assert "GROUND" in r["force"]
