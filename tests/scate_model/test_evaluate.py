"""Table I's rates: the paper's two-class mean TPR and the per-class diagnostic."""

from __future__ import annotations

import numpy as np
import pytest

from scate_gym.semantics import SemanticClass
from scate_model.evaluate import NEGATIVE_CLASSES, POSITIVE_CLASSES, classification_rates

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
