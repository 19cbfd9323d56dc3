"""The navigator's fused local map: thinning, the scan window, the crop, and the agent's input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import scate_gym  # noqa: F401 - registers the environments
from scate_model.nav.agents import SMPPIAgent
from scate_model.nav.fusion import FusionConfig, ScanFusion, thin
from tests.conftest import make_terrain
from tests.scate_model.nav.test_agents import FAST, LIDAR, MAP, _drive
from tests.scate_model.nav.test_costmap import HeightPredictor


def _scan(x: float, n: int = 5) -> np.ndarray:
    """``n`` points at 0.3 m spacing along y at world x = ``x`` [m], z = 0."""
    y = np.arange(n, dtype=np.float32) * 0.3
    return np.stack([np.full(n, x, np.float32), y, np.zeros(n, np.float32)], axis=1)


def test_thin_gives_the_mean_point_of_each_voxel() -> None:
    pts = np.array([[0.01, 0.01, 0.0], [0.03, 0.05, 0.06], [0.51, 0.0, 0.0]], np.float32)
    out = thin(pts, 0.1)
    assert out.shape == (2, 3) and out.dtype == np.float32
    rows = sorted(map(tuple, np.round(out, 4)))
    assert rows[0] == pytest.approx((0.02, 0.03, 0.03))
    assert rows[1] == pytest.approx((0.51, 0.0, 0.0))
    assert thin(np.zeros((0, 3)), 0.1).shape == (0, 3)


def test_the_window_holds_the_last_scans_only() -> None:
    fusion = ScanFusion(FusionConfig(scans=3, radius_m=100.0))
    for k in range(4):
        cloud = fusion.add(_scan(float(k)), (0.0, 0.0))
    assert len(fusion) == 3
    assert sorted(set(np.round(cloud[:, 0], 3))) == [1.0, 2.0, 3.0]  # scan 0 dropped out
    assert len(cloud) == 15
    fusion.reset()
    assert len(fusion) == 0
    assert set(np.round(fusion.add(_scan(9.0), (0.0, 0.0))[:, 0], 3)) == {9.0}


def test_points_beyond_the_radius_and_non_finite_rows_are_left_out() -> None:
    fusion = ScanFusion(FusionConfig(scans=2, radius_m=5.0))
    scan = np.concatenate([_scan(3.0), _scan(8.0), [[np.nan, 0.0, 0.0]]]).astype(np.float32)
    cloud = fusion.add(scan, (0.0, 0.0))
    assert np.isfinite(cloud).all()
    assert set(np.round(cloud[:, 0], 3)) == {3.0}
    # the crop follows the vehicle: from x = 6 both scans' points lie within 5 m
    assert set(np.round(fusion.add(_scan(3.0), (6.0, 0.0))[:, 0], 3)) == {3.0, 8.0}


def test_one_scan_passes_the_scan_through_unthinned_and_uncropped() -> None:
    fusion = ScanFusion(FusionConfig(scans=1, radius_m=1.0))
    scan = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [50.0, 0.0, 0.0]], np.float32)
    np.testing.assert_array_equal(fusion.add(scan, (0.0, 0.0)), scan)
    np.testing.assert_array_equal(fusion.add(scan[:1], (0.0, 0.0)), scan[:1])


def test_bad_config_and_input_are_refused() -> None:
    with pytest.raises(ValueError, match="scans"):
        FusionConfig(scans=0)
    with pytest.raises(ValueError, match="radius_m"):
        FusionConfig(radius_m=0.0)
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        ScanFusion().add(np.zeros((4, 2)), (0.0, 0.0))
    with pytest.raises(ValueError, match="unknown"):
        SMPPIAgent("compact_car", predictor=HeightPredictor(), fusion={"scan": 2})


class _CountingPredictor(HeightPredictor):
    """Records the size of every cloud it encodes."""

    def __init__(self) -> None:
        super().__init__()
        self.sizes: list[int] = []

    def encode(self, points_world: np.ndarray):
        self.sizes.append(len(points_world))
        return super().encode(points_world)


@pytest.mark.parametrize("scans", [1, 3])
def test_the_agent_encodes_the_fused_cloud_and_forgets_it_on_reset(scans: int) -> None:
    terrain = make_terrain(size_m=(40.0, 16.0))
    env = gym.make("ScaTE-OffRoad-v0", vehicle="compact_car", scene=terrain, lidar=LIDAR)
    try:
        pred = _CountingPredictor()
        agent = SMPPIAgent(
            "compact_car",
            predictor=pred,
            costmap=MAP,
            fusion={"scans": scans, "radius_m": 30.0},
            perception_every=1,
            **FAST,
        )
        _drive(env, agent, 4)
        first = pred.sizes[0]
        if scans == 1:
            assert max(pred.sizes) <= 1.2 * first  # one scan each time
        else:
            assert len(agent.fusion) == 3
            assert pred.sizes[3] > 2 * first  # three scans' points
        _drive(env, agent, 1)  # reset, then one step
        assert pred.sizes[-1] <= 1.2 * first
    finally:
        env.close()
