"""Voxel fusion, pose drift and contact labelling on synthetic data."""

from __future__ import annotations

import numpy as np

from scate_gym.collect.labelling import WheelTrack, label_points
from scate_gym.collect.mapping import PoseDrift, VoxelMap, merge_voxel_maps


def test_merge_equals_fusing_everything_at_once() -> None:
    rng = np.random.default_rng(0)
    pts = rng.uniform(-5, 5, (5000, 3))
    cls = rng.integers(0, 6, 5000).astype(np.int8)
    whole = VoxelMap.from_points(pts, cls, 0.5)
    parts = merge_voxel_maps(
        [VoxelMap.from_points(pts[a:b], cls[a:b], 0.5) for a, b in ((0, 1200), (1200, 5000))]
    )
    np.testing.assert_array_equal(whole.keys, parts.keys)
    np.testing.assert_array_equal(whole.counts, parts.counts)
    np.testing.assert_allclose(whole.sums, parts.sums)
    np.testing.assert_array_equal(whole.classes, parts.classes)
    assert whole.counts.sum() == 5000
    # A voxel's point is the centroid of its points and lies inside the voxel.
    lo = np.floor(whole.points / 0.5)
    np.testing.assert_array_equal(lo, np.floor(whole.sums / whole.counts[:, None] / 0.5))


def test_drift_is_rigid_and_grows_with_distance() -> None:
    pts = np.random.default_rng(1).uniform(-3, 3, (50, 3))
    none = PoseDrift(0.0, 0.0, np.random.default_rng(0))
    none.advance(10.0)
    np.testing.assert_array_equal(none.apply(pts, np.zeros(2)), pts)
    drift = PoseDrift(0.05, 0.5, np.random.default_rng(0))
    for _ in range(100):
        drift.advance(1.0)
    moved = drift.apply(pts, np.array([1.0, 2.0]))
    assert np.abs(moved - pts).max() > 0.05
    d0 = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    d1 = np.linalg.norm(moved[:, None] - moved[None], axis=-1)
    np.testing.assert_allclose(d0, d1, atol=1e-9)


def test_points_near_a_wheel_track_get_its_labels() -> None:
    xs = np.linspace(0.0, 10.0, 201)
    track = WheelTrack(
        xyz=np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)]),
        values={
            "force_mean_n": np.full_like(xs, 3000.0),
            "force_peak_n": np.where(xs > 5.0, 9000.0, 4000.0),
            "imu_peak_z_mps2": np.full_like(xs, 2.0),
            "speed_mps": xs,
            "heading_rad": np.zeros_like(xs),
        },
    )
    empty = WheelTrack(np.zeros((0, 3)), {k: np.zeros(0) for k in track.values})
    points = np.array([[2.0, 0.05, 0.0], [7.0, -0.08, 0.0], [4.0, 0.3, 0.0], [12.0, 0.0, 0.0]])
    labels = label_points(points, [track, empty], radius_m=0.1)
    peak = labels["force_peak_n"]
    assert peak.shape == (4, 2)
    assert peak[0, 0] == 4000.0 and peak[1, 0] == 9000.0
    assert np.isnan(peak[2:, 0]).all(), "beyond half a wheel width: unlabeled"
    assert np.isnan(peak[:, 1]).all(), "a wheel that never touched leaves NaN"
    assert labels["speed_mps"][0, 0] == 2.0
    assert labels["force_mean_n"][1, 0] == 3000.0
