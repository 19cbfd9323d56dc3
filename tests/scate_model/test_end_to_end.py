"""Collect a small scene with the simulator, train ScaTE on it in well under a minute, evaluate;
and the ``scate-train`` / ``scate-eval`` commands on the synthetic dataset.

The tiny LiDAR and network keep this fast; the evaluation runs on the collected scene itself
(every obstacle point is unlabeled in training, so its class is still unseen), which is what a
smoke-sized end-to-end check can afford. The shipped models are evaluated on the separate
``eval`` scene (benchmarks/results/model/). The collected run and the test that trains in
worker processes are marked ``slow``; the other command tests read the synthetic dataset (no
physics) and stay in the fast tier.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch

from scate_gym.collect.pipeline import CollectConfig, collect
from scate_gym.collect.runner import RunConfig
from scate_model.cli import eval as eval_cli
from scate_model.cli import train as train_cli
from scate_model.learn.data import TrainingData
from scate_model.learn.evaluate import evaluate
from scate_model.learn.predictor import Predictor
from scate_model.learn.train import train
from tests.scate_gym.collect.conftest import SMALL_SCENE
from tests.scate_model.conftest import TINY_MODEL, tiny_config, tiny_config_toml


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("e2e")
    scene = root / "small.toml"
    scene.write_text(SMALL_SCENE)
    config = CollectConfig(
        vehicle="compact_car",
        scene=str(scene),
        runs=2,
        lidar="tiny",
        run=RunConfig(duration_s=30.0),
        tile_m=12.0,
        margin_m=3.0,
    )
    collect(config, root / "data", progress=False)
    return root / "data"


@pytest.mark.slow
def test_tiny_end_to_end_run_separates_obstacles(small_dataset: Path) -> None:
    """ScaTE with the positive centre as a prototype (``centre_prototype``).

    On this scene it reaches AUROC 0.946 and 0.984 with seeds 0 and 1. The paper's default
    (free prototypes) gives 0.057 and 0.975: the sign of its ranking depends on the seed, as in
    benchmarks/results/model/. That open problem is reported there, not hidden here.
    """
    data = TrainingData(small_dataset)
    model = dataclasses.replace(TINY_MODEL, centre_prototype=True)
    config = tiny_config("scate", steps=120, crop_points=1024, batch_size=2, model=model)
    ckpt = train(config, data, generator=torch.Generator().manual_seed(0), progress=False)
    result, _ = evaluate(Predictor(ckpt), data)
    assert result.auroc >= 0.8, result
    assert result.reg_pairs > 0 and result.reg_coverage_1sigma > 0.3


def test_train_and_eval_commands(synthetic_dataset: Path, tmp_path: Path, capsys) -> None:
    config = tmp_path / "c.toml"
    config.write_text(tiny_config_toml())
    ckpt = tmp_path / "ck" / "nnpu.pt"
    argv = ["--data", str(synthetic_dataset), "--method", "nnpu", "--out", str(ckpt)]
    assert train_cli.main([*argv, "--config", str(config), "--quiet"]) == 0
    assert ckpt.exists() and (tmp_path / "ck" / "nnpu.run" / "losses.csv").exists()
    out = tmp_path / "eval"
    assert (
        eval_cli.main(
            ["--ckpt", str(ckpt), "--data", str(synthetic_dataset), "--out", str(out), "--quiet"]
        )
        == 0
    )
    table = (out / "table_I.md").read_text()
    assert "| nnpu |" in table and "suv AUROC" in table
    rows = json.loads((out / "results.json").read_text())["results"]
    assert rows[0]["method"] == "nnpu" and 0.0 <= rows[0]["auroc"] <= 1.0
    assert (out / "suv_nnpu.png").stat().st_size > 10_000
    # bad input: a typo in the config, a dataset folder that is not one
    config.write_text("stpes = 3\n")
    assert train_cli.main([*argv, "--config", str(config)]) == 2
    assert "stpes" in capsys.readouterr().err
    assert train_cli.main(["--data", str(tmp_path), "--method", "scate", "--out", str(ckpt)]) == 2
    assert "not a scate-collect dataset" in capsys.readouterr().err


def test_train_restarts_keep_the_lowest_final_objective(synthetic_dataset: Path, tmp_path: Path):
    from scate_model.learn.checkpoint import load_checkpoint
    from scate_model.learn.train import final_objective

    config = tmp_path / "c.toml"
    config.write_text(tiny_config_toml())
    ckpt, work = tmp_path / "scate.pt", tmp_path / "run"
    argv = ["--data", str(synthetic_dataset), "--method", "scate", "--out", str(ckpt)]
    argv += ["--config", str(config), "--work", str(work), "--seed", "5", "--quiet"]
    assert train_cli.main([*argv, "--restarts", "2"]) == 0
    scores = {s: final_objective(work / f"seed{s}" / "losses.csv") for s in (5, 6)}
    record = json.loads((work / "restarts.json").read_text())
    best = min(scores, key=scores.get)
    assert record["selected_seed"] == best and set(record["objective"]) == {"5", "6"}
    kept, run = load_checkpoint(ckpt), load_checkpoint(work / f"seed{best}" / "model.pt")
    assert kept.meta["restarts"] == record and kept.config.seed == best
    assert all(torch.equal(kept.model[k], run.model[k]) for k in run.model)
    assert train_cli.main([*argv, "--restarts", "0"]) == 2


@pytest.mark.slow
def test_train_jobs_train_the_seeds_in_processes_to_the_same_checkpoint(
    synthetic_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    """``--jobs 2 --threads 2`` trains the two seeds in two one-thread processes; the kept
    checkpoint and the restart record equal those of ``--threads 1`` without ``--jobs``. A
    worker's error (run folders of another config) comes back as the CLI's error."""
    from scate_model.learn.checkpoint import load_checkpoint

    config = tmp_path / "c.toml"
    config.write_text(tiny_config_toml())
    argv = ["--data", str(synthetic_dataset), "--method", "scate", "--config", str(config)]
    argv += ["--restarts", "2", "--quiet"]
    threads = torch.get_num_threads()
    try:
        one, two = tmp_path / "one.pt", tmp_path / "two.pt"
        assert train_cli.main([*argv, "--out", str(one), "--threads", "1"]) == 0
        assert train_cli.main([*argv, "--out", str(two), "--threads", "2", "--jobs", "2"]) == 0
    finally:
        torch.set_num_threads(threads)
    a, b = load_checkpoint(one), load_checkpoint(two)
    assert a.meta["restarts"] == b.meta["restarts"]
    assert a.model.keys() == b.model.keys()
    assert all(torch.equal(a.model[k], b.model[k]) for k in a.model)
    for seed in (0, 1):  # both seeds trained to the end, in their own run folders
        run = load_checkpoint(tmp_path / "two.run" / f"seed{seed}" / "model.pt")
        assert run.meta["step"] == 3 and run.config.seed == seed
    assert train_cli.main([*argv, "--out", str(two), "--jobs", "0"]) == 2
    capsys.readouterr()
    other = tmp_path / "other.toml"
    other.write_text(config.read_text().replace("steps = 3", "steps = 4"))
    argv[argv.index(str(config))] = str(other)
    try:
        assert train_cli.main([*argv, "--out", str(two), "--threads", "2", "--jobs", "2"]) == 2
    finally:
        torch.set_num_threads(threads)
    assert "belongs to another run" in capsys.readouterr().err


def test_final_objective_is_the_mean_cls_of_the_last_steps(tmp_path: Path) -> None:
    from scate_model.learn.train import final_objective

    path = tmp_path / "losses.csv"
    rows = ["step,total,reg,cls,svdd,ce,lr"] + [f"{i},0,0,{i},0,0,0.01" for i in range(60)]
    path.write_text("\n".join(rows) + "\n")
    assert final_objective(path) == sum(range(10, 60)) / 50
    assert final_objective(path, window=5) == sum(range(55, 60)) / 5
    path.write_text("step,total\n")
    with pytest.raises(ValueError, match="cls"):
        final_objective(path)
