"""``scate_model.learn.config``: the defaults are the shipped ScaTE recipe, recipes load by
name, and the config module imports nothing of the learning stage."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import pytest

import scate_model.learn.config as config_module
from scate_model.learn.checkpoint import load_checkpoint
from scate_model.learn.config import (
    METHODS,
    ModelConfig,
    TrainConfig,
    load_train_config,
    shipped_config_names,
)
from scate_model.learn.shipped import default_checkpoint


def test_defaults_are_the_shipped_scate_recipe() -> None:
    assert ModelConfig() == load_train_config("scate").model
    assert TrainConfig() == load_train_config("scate")


def test_every_method_has_a_shipped_recipe_of_that_method() -> None:
    assert set(shipped_config_names()) == set(METHODS)
    for method in METHODS:
        assert load_train_config(method).method == method


@pytest.mark.parametrize("vehicle", ["compact_car", "suv", "offroad_6x6"])
@pytest.mark.parametrize("method", METHODS)
def test_shipped_checkpoints_were_trained_with_their_recipe(vehicle: str, method: str) -> None:
    path = default_checkpoint(vehicle, method)
    if not path.is_file():
        pytest.skip(f"{path} is not shipped")
    ck = load_checkpoint(path)
    assert ck.config == load_train_config(method, seed=ck.config.seed)


def test_config_by_path_and_unknown_names(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text('method = "svdd"\nsteps = 7\n[model]\nscore_midpoint = "positives"\n')
    config = load_train_config(path, steps=None, seed=3)  # None: the file's value stays
    assert (config.method, config.steps, config.seed) == ("svdd", 7, 3)
    with pytest.raises(FileNotFoundError, match=r"'scat'.*\['nnpu', 'scate', 'soft_svdd'"):
        load_train_config("scat")
    with pytest.raises(FileNotFoundError, match=r"missing\.toml"):
        load_train_config(tmp_path / "missing.toml")


def test_otsu_default_names_the_recipe_for_other_methods() -> None:
    with pytest.raises(ValueError, match=r"load_train_config\('nnpu'\)"):
        TrainConfig(method="nnpu")
    model = dataclasses.replace(ModelConfig(), score_midpoint="positives")
    assert TrainConfig(method="nnpu", model=model).method == "nnpu"


def test_config_imports_nothing_of_the_learning_stage() -> None:
    """config <-> neighbours was a cycle: config now imports only scate_gym."""
    tree = ast.parse(Path(config_module.__file__).read_text())
    imported = {
        node.module
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module is not None
    }
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not {m for m in imported if m.startswith("scate_model")}, imported
