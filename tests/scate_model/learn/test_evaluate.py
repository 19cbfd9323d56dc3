"""Table I's rates (the paper's two-class mean TPR, the per-class diagnostic) and its tables."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from scate_gym.semantics import SemanticClass
from scate_model.learn.evaluate import (
    NEGATIVE_CLASSES,
    POSITIVE_CLASSES,
    EvalResult,
    classification_rates,
)
from scate_model.learn.table import figure_names, row_labels, write_table

TERRAIN = [int(c) for c in POSITIVE_CLASSES]
OBSTACLES = [int(c) for c in NEGATIVE_CLASSES]


def _semantic(per_class: int = 10) -> np.ndarray:
    return np.repeat(np.array(TERRAIN + OBSTACLES, dtype=np.int8), per_class)


def test_a_collapse_onto_one_side_gives_the_papers_half_and_six_tenths_per_class() -> None:
    """The paper's collapsed SVDDs have mean TPR 0.5000; over the 10 semantic classes the
    same collapse reads 0.6 (6 terrain classes right, 4 obstacle classes wrong)."""
    sem = _semantic()
    r = classification_rates(np.full(len(sem), 0.9), sem)
    assert r["mean_tpr"] == 0.5
    assert r["tpr_traversable"] == 1.0 and r["tpr_non_traversable"] == 0.0
    assert r["mean_class_tpr"] == pytest.approx(0.6)
    assert r["points"]["TREE"] == 10


def test_rates_pool_points_not_classes() -> None:
    # 900 ground points all right, 100 bump points all wrong; 200 trees all right
    sem = np.r_[
        np.full(900, int(SemanticClass.GROUND)),
        np.full(100, int(SemanticClass.BUMP)),
        np.full(200, int(SemanticClass.TREE)),
    ]
    score = np.r_[np.full(900, 0.8), np.full(100, 0.2), np.full(200, 0.1)]
    r = classification_rates(score, sem)
    assert r["tpr_traversable"] == pytest.approx(0.9)
    assert r["tpr_non_traversable"] == 1.0
    assert r["mean_tpr"] == pytest.approx(0.95)
    assert r["tpr"] == {"GROUND": 1.0, "BUMP": 0.0, "TREE": 1.0}
    assert r["mean_class_tpr"] == pytest.approx(2 / 3)
    # 0.5 itself counts as traversable
    assert classification_rates(np.r_[0.5, 0.5], np.r_[TERRAIN[0], OBSTACLES[0]])["mean_tpr"] == 0.5


def test_rates_need_both_classes() -> None:
    with pytest.raises(ValueError, match="0 obstacle points"):
        classification_rates(np.ones(3), np.full(3, int(SemanticClass.GROUND)))


def _result(method: str, vehicle: str, auroc: float, checkpoint: str) -> EvalResult:
    return EvalResult(
        method=method,
        vehicle=vehicle,
        auroc=auroc,
        mean_tpr=0.9,
        tpr_traversable=0.9,
        tpr_non_traversable=0.9,
        mean_class_tpr=0.9,
        tpr={"GROUND": 0.9},
        points={"GROUND": 10},
        reg_pairs=1,
        reg_nll=0.0,
        reg_mae_rel=0.1,
        reg_coverage_1sigma=0.7,
        checkpoint=checkpoint,
    )


def test_two_checkpoints_of_one_method_keep_their_own_rows_and_figures(tmp_path) -> None:
    """Two seeds of suv ScaTE side by side: neither row of table_I.md nor either figure may
    stand for the other (the Markdown summary once kept only the last of them)."""
    results = [
        _result("scate", "suv", 0.9111, "a/seed0.pt"),
        _result("scate", "suv", 0.9222, "b/seed1.pt"),
        _result("nnpu", "suv", 0.9333, "c/nnpu.pt"),
        _result("scate", "compact_car", 0.9444, "d/scate.pt"),
    ]
    assert row_labels(results) == [
        "scate (a/seed0.pt)",
        "scate (b/seed1.pt)",
        "nnpu",
        "scate",
    ]
    assert figure_names(results) == [
        "suv_scate.png",
        "suv_scate_2.png",
        "suv_nnpu.png",
        "compact_car_scate.png",
    ]
    write_table(results, tmp_path)
    md = (tmp_path / "table_I.md").read_text()
    for auroc in ("0.9111", "0.9222", "0.9333", "0.9444"):
        assert auroc in md
    assert "| scate (a/seed0.pt) |" in md and "| suv | scate (b/seed1.pt) |" in md
    rows = list(csv.DictReader(io.StringIO((tmp_path / "table_I.csv").read_text())))
    assert [r["checkpoint"] for r in rows] == [
        "a/seed0.pt",
        "b/seed1.pt",
        "c/nnpu.pt",
        "d/scate.pt",
    ]
