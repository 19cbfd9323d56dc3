"""The oracle scores LiDAR points by the vehicle's own ground truth
(:mod:`scate_gym.ground_truth`) when it has the terrain: a block too high for the compact car,
though of no obstacle class, is non-traversable in its map."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scate_gym.semantics import SemanticClass
from scate_model.nav.agents import OracleAgent
from tests.conftest import grid, make_terrain

SIZE = (20.0, 12.0)


def _block_terrain(height_m: float = 0.6):
    x, y = grid(SIZE)
    h = np.where((np.abs(x) < 1.0) & (np.abs(y) < 1.0), height_m, 0.0)
    return make_terrain(h, size_m=SIZE)


def test_points_on_terrain_the_vehicle_cannot_drive_score_zero() -> None:
    terrain = _block_terrain()
    pts = np.array([[0.0, 0.0, 0.6], [-6.0, 3.0, 0.0], [5.0, -3.0, 0.0]], np.float32)
    sem = np.array([SemanticClass.BUMP, SemanticClass.GROUND, SemanticClass.TREE], np.int64)
    agent = OracleAgent("compact_car", terrain=terrain, smppi={"num_samples": 8, "horizon": 5})
    np.testing.assert_array_equal(agent.point_scores(pts, sem), [0.0, 1.0, 0.0])
    truth = agent.truth()
    assert truth is not None and truth.vehicle == "compact_car"
    assert agent.truth() is truth  # computed once per terrain
    agent.terrain = _block_terrain(0.0)  # the runner sets the next episode's terrain
    assert agent.truth() is not truth
    np.testing.assert_array_equal(agent.point_scores(pts, sem), [1.0, 1.0, 0.0])
    by_class = OracleAgent("compact_car", terrain=terrain, vehicle_truth=False)
    np.testing.assert_array_equal(by_class.point_scores(pts, sem), [1.0, 1.0, 0.0])
    assert by_class.truth() is None
    without = OracleAgent("compact_car")
    np.testing.assert_array_equal(without.point_scores(pts, sem), [1.0, 1.0, 0.0])


def test_the_oracle_map_blocks_the_cells_of_a_block_too_high_for_the_vehicle() -> None:
    terrain = _block_terrain()
    xs, ys = np.meshgrid(np.arange(-6.0, 6.0, 0.1), np.arange(-4.0, 4.0, 0.1))
    pts = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)]).astype(np.float32)
    on_block = (np.abs(pts[:, 0]) < 1.0) & (np.abs(pts[:, 1]) < 1.0)
    pts[on_block, 2] = 0.6
    sem = np.where(on_block, int(SemanticClass.BUMP), int(SemanticClass.GROUND))
    agent = OracleAgent(
        "compact_car",
        terrain=terrain,
        costmap={"size_m": 20.0, "cell_size_m": 0.25, "inflate_m": 0.0},
        smppi={"num_samples": 8, "horizon": 5},
    )
    agent.reset()
    agent.costmap.recentre(np.zeros(2))
    agent._perceive(
        {"mask": np.ones(len(pts), bool)},
        {"lidar_points_world": pts, "lidar_semantic": sem},
        np.zeros(2),
    )
    look = agent.costmap.lookup(torch.tensor([[0.0, 0.0], [-4.0, 2.0]]))
    thr = agent.costmap.config.traversable_threshold
    assert float(look.score[0]) < thr <= float(look.score[1])
    assert bool(look.known.all())
    assert float(look.height_m[0]) == pytest.approx(0.6, abs=0.05)  # true heights
