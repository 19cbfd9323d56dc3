"""Wilson intervals: every rate k/n lies inside its interval, which lies inside [0, 1]."""

from __future__ import annotations

import pytest

from scate_gym.bench.report import wilson_interval

N_MAX = 200


def test_every_rate_lies_inside_its_interval() -> None:
    bad = []
    for n in range(1, N_MAX + 1):
        previous = (-1.0, -1.0)
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            rate = k / n
            if not (0.0 <= lo <= rate <= hi <= 1.0 and lo < hi):
                bad.append((k, n, lo, hi))
            # more successes never move the interval down
            if not (lo >= previous[0] and hi >= previous[1]):
                bad.append((k, n, lo, hi, "not monotone"))
            previous = (lo, hi)
    assert not bad, f"{len(bad)} intervals out of order, first {bad[:5]}"


def test_all_and_none_reach_the_ends() -> None:
    for n in range(1, N_MAX + 1):
        assert wilson_interval(n, n)[1] == 1.0
        assert wilson_interval(0, n)[0] == 0.0


def test_no_episodes_give_the_whole_range() -> None:
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_known_value() -> None:
    # 95 % Wilson interval of 5/10 (Wilson 1927; Newcombe 1998, method 3)
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4)
    assert hi == pytest.approx(0.7634, abs=1e-4)
