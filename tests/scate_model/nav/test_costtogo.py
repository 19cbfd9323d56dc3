"""Cost-to-go: a distance in metres that goes round impassable cells."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scate_model.nav.costtogo import CostToGo

N, CELL = 80, 0.25  # a 20 m window, origin at (0, 0)


def test_open_ground_is_close_to_the_straight_line() -> None:
    ctg = CostToGo(N, CELL)
    free = np.zeros((N, N), bool)
    dist = ctg.compute(free, ~free, (0.0, 0.0), (10.0, 10.0), goal_radius_m=0.0)
    yy, xx = np.mgrid[0:N, 0:N] * CELL
    euclid = np.hypot(xx - 10.0, yy - 10.0)
    assert dist[40, 40] == pytest.approx(0.0, abs=1e-6)
    assert np.all(dist >= euclid - 1e-6)
    assert np.all(dist <= euclid * 1.09 + 1e-6)  # 8-connected grid: at most ~8 % longer


def test_a_wall_is_gone_round_and_blocked_cells_are_unreachable() -> None:
    ctg = CostToGo(N, CELL)
    blocked = np.zeros((N, N), bool)
    blocked[10:70, 38:42] = True  # a 15 m wall at x = 9.5..10.5 m, rows y = 2.5..17.5 m
    dist = ctg.compute(blocked, np.ones((N, N), bool), (0.0, 0.0), (15.0, 10.0))
    start = dist[40, 20]  # (5, 10): the goal is 10 m away, straight through the wall
    detour = 2 * math.hypot(5.0, 7.75)  # round either end of the wall (its cells' edges)
    assert start == pytest.approx(detour, rel=0.1)
    assert np.isinf(dist[40, 40])
    no_wall = ctg.compute(np.zeros((N, N), bool), np.ones((N, N), bool), (0.0, 0.0), (15.0, 10.0))
    assert no_wall[40, 20] == pytest.approx(10.0, abs=0.01)


def test_goal_outside_the_window_uses_the_border() -> None:
    ctg = CostToGo(N, CELL)
    free = np.zeros((N, N), bool)
    dist = ctg.compute(free, ~free, (0.0, 0.0), (50.0, 10.0))
    assert dist[40, 79] == pytest.approx(50.0 - 79 * CELL, abs=1e-6)
    assert dist[40, 0] == pytest.approx(50.0, rel=0.01)
    assert np.all(np.diff(dist[40]) < 0)  # falls towards the goal


def test_speckle_is_ignored_and_inflation_costs_more() -> None:
    ctg = CostToGo(N, CELL, inflate_m=1.0, inflate_weight=3.0)
    blocked = np.zeros((N, N), bool)
    blocked[40, 40] = True  # one false alarm
    known = np.ones((N, N), bool)
    w = ctg.weights(blocked, known)
    assert np.all(np.isfinite(w)) and np.all(w == 1.0)
    blocked[30:34, 30:34] = True  # a 1 m obstacle
    w = ctg.weights(blocked, known)
    assert np.isinf(w[31, 31]) and w[31, 35] == 3.0 and w[31, 40] == 1.0
    unknown = ctg.weights(np.zeros((N, N), bool), np.zeros((N, N), bool))
    assert np.all(unknown == 1.0)


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="inflate_weight"):
        CostToGo(N, CELL, inflate_weight=0.5)
    ctg = CostToGo(N, CELL)
    with pytest.raises(ValueError, match=r"\(80, 80\)"):
        ctg.compute(np.zeros((3, 3), bool), np.zeros((3, 3), bool), (0, 0), (1, 1))
    with pytest.raises(ValueError, match="finite"):
        ctg.compute(np.zeros((N, N), bool), np.zeros((N, N), bool), (0, 0), (np.nan, 1))
