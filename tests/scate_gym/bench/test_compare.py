"""Paired comparisons: discordant counts, the exact McNemar p, unpaired and absent methods."""

from __future__ import annotations

import pytest
from scipy.stats import binomtest

from scate_gym.bench.compare import (
    ALL_SCENES,
    compare_markdown,
    mcnemar_exact_p,
    paired_comparisons,
)
from tests.scate_gym.bench.test_report import row


def _pairs(vehicle: str, scene: str, a: str, b: str, counts: dict[tuple[bool, bool], int]) -> list:
    """Rows of methods ``a`` and ``b`` on episodes (seeds) with the given (a ok, b ok) counts."""
    rows, seed = [], 0
    for (ok_a, ok_b), n in counts.items():
        for _ in range(n):
            rows.append(row(vehicle, scene, a, seed, "success" if ok_a else "collision"))
            rows.append(row(vehicle, scene, b, seed, "success" if ok_b else "stuck"))
            seed += 1
    return rows


def test_mcnemar_p_is_scipys_two_sided_binomial_test() -> None:
    for b, c in [(0, 6), (1, 9), (7, 3), (10, 10), (0, 1), (25, 11)]:
        expected = binomtest(b, b + c, 0.5, alternative="two-sided").pvalue
        assert mcnemar_exact_p(b, c) == pytest.approx(min(1.0, expected), rel=1e-12)
    assert mcnemar_exact_p(0, 0) == 1.0
    assert mcnemar_exact_p(0, 6) == pytest.approx(2 * 0.5**6)
    with pytest.raises(ValueError, match="b must be an integer >= 0"):
        mcnemar_exact_p(-1, 3)


def test_counts_p_and_verdict_from_known_discordant_pairs() -> None:
    rows = _pairs("suv", "scenario_1", "oracle", "scate", {(True, True): 5, (True, False): 9})
    rows += _pairs("suv", "scenario_2", "oracle", "scate", {(False, False): 4, (False, True): 1})
    # scenario_2's seeds restart at 0: its episodes differ by scene, so they pair separately
    got = {(c.scene, c.method): c for c in paired_comparisons(rows)}
    pooled = got[(ALL_SCENES, "oracle")]
    assert (pooled.pairs, pooled.both, pooled.only_method, pooled.only_reference) == (19, 5, 9, 1)
    assert pooled.neither == 4 and pooled.unpaired_method == pooled.unpaired_reference == 0
    assert pooled.p_value == pytest.approx(binomtest(9, 10, 0.5).pvalue)
    assert pooled.p_value < 0.05 and pooled.winner == "oracle"
    assert pooled.verdict == "oracle beats scate"
    s1 = got[("scenario_1", "oracle")]
    assert (s1.only_method, s1.only_reference) == (9, 0) and s1.winner == "oracle"
    s2 = got[("scenario_2", "oracle")]
    assert (s2.only_method, s2.only_reference, s2.neither) == (0, 1, 4)
    assert s2.winner is None and s2.verdict == "no difference at p < 0.05"


def test_a_difference_short_of_the_level_is_no_verdict_and_alpha_is_a_parameter() -> None:
    rows = _pairs("suv", "s", "geometric", "scate", {(True, False): 5, (False, True): 0})
    (c,) = paired_comparisons(rows, by_scene=False)
    assert c.p_value == pytest.approx(0.0625) and c.winner is None
    (loose,) = paired_comparisons(rows, by_scene=False, alpha=0.1)
    assert loose.winner == "geometric"
    # the reference wins when it solves the discordant pairs
    rows = _pairs("suv", "s", "pure_pursuit", "scate", {(False, True): 8})
    (c,) = paired_comparisons(rows, by_scene=False)
    assert c.winner == "scate" and c.verdict == "scate beats pure_pursuit"
    with pytest.raises(ValueError, match="alpha"):
        paired_comparisons(rows, alpha=1.5)


def test_unpaired_episodes_are_left_out_and_counted() -> None:
    rows = _pairs("suv", "s", "oracle", "scate", {(True, False): 3})
    rows.append(row("suv", "s", "oracle", 90, "success"))  # scate lacks seed 90
    rows.append(row("suv", "s", "oracle", 91, "success"))
    rows.append(row("suv", "s", "scate", 92, "collision"))  # oracle lacks seed 92
    t = row("suv", "random", "oracle", 0, "success")
    t["terrain_seed"] = "1000001"
    u = row("suv", "random", "scate", 0, "success")
    u["terrain_seed"] = "1000002"  # same seed, another terrain: not the same episode
    (c,) = paired_comparisons([*rows, t, u], by_scene=False)
    assert (c.pairs, c.only_method, c.unpaired_method, c.unpaired_reference) == (3, 3, 3, 2)


def test_an_absent_method_or_reference_gives_no_comparison() -> None:
    rows = _pairs("suv", "s", "oracle", "scate", {(True, True): 2})
    rows += [row("compact_car", "s", "oracle", 0, "success")]  # no scate for the car
    got = paired_comparisons(rows, methods=["oracle", "geometric"], by_scene=False)
    assert [(c.vehicle, c.method) for c in got] == [("suv", "oracle")]
    assert paired_comparisons(rows, reference="nnpu") == []
    md = "\n".join(
        compare_markdown(got, reference="scate", alpha=0.05, vehicles_without_reference=["x"])
    )
    assert "## Paired comparisons against `scate`" in md and "- x: no `scate` rows" in md
    assert "| oracle | all | 2 | 2 | 0 | 0 | 0 | 0 / 0 | 1 |" in md


def test_the_same_episode_twice_is_refused() -> None:
    rows = _pairs("suv", "s", "oracle", "scate", {(True, True): 1})
    with pytest.raises(ValueError, match="appears twice"):
        paired_comparisons([*rows, rows[0]])
