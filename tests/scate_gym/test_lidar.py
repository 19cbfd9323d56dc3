"""The spinning LiDAR over PyBullet's ray casts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from scate_gym.lidar import LIDAR_PRESETS, Lidar, LidarConfig, make_lidar_config
from scate_gym.semantics import NO_HIT, SemanticClass
from scate_gym.terrain import Obstacle, Pose2D
from scate_gym.vehicle import load_vehicle
from scate_gym.world import World
from tests.conftest import make_terrain

EXACT = LidarConfig(16, 128, (-30.0, 10.0), 40.0, 0.3, 0.0)


@pytest.fixture
def flat_world():
    world = World(make_terrain(size_m=(60.0, 60.0)), load_vehicle("suv"))
    world.reset_vehicle(Pose2D(0.0, 0.0, 0.4))
    yield world
    world.close()


def test_flat_plane_is_hit_at_zero_height(flat_world: World) -> None:
    scan = Lidar(EXACT).scan(flat_world)
    ground = scan.hit & (scan.semantic == SemanticClass.GROUND)
    assert ground.sum() > 0.4 * len(scan.hit)
    assert np.abs(scan.points_world[ground, 2]).max() < 0.01
    # Rays above the horizon see nothing on an empty plane.
    up = np.repeat(np.linspace(-30.0, 10.0, 16) > 0.5, 128)
    assert not scan.hit[up].any()
    assert (scan.semantic[~scan.hit] == NO_HIT).all()
    # Sensor-frame points are the world points seen from the sensor.
    back = scan.points_sensor[ground] @ scan.rotation.T + scan.origin_m
    np.testing.assert_allclose(back, scan.points_world[ground], atol=1e-3)


def test_never_hits_its_own_vehicle(flat_world: World) -> None:
    scan = Lidar(dataclasses.replace(EXACT, min_range_m=0.0)).scan(flat_world)
    pos, rot = flat_world.body_pose()
    local = (scan.points_world[scan.hit] - pos) @ rot
    half = np.array(flat_world.spec.chassis_size_m) / 2 + 0.05
    inside = (np.abs(local) < half).all(axis=1)
    assert not inside.any()


def test_points_on_obstacles_carry_their_class() -> None:
    obstacles = (
        Obstacle("cylinder", int(SemanticClass.TREE), (8.0, 0.0, 3.0), (0.3, 0.3, 6.0)),
        Obstacle("ellipsoid", int(SemanticClass.BUSH), (0.0, 8.0, 0.6), (1.0, 0.8, 0.7)),
        Obstacle("box", int(SemanticClass.PILLAR), (-8.0, 0.0, 0.75), (0.15, 0.15, 0.75)),
        Obstacle("sphere", int(SemanticClass.ROCK), (0.0, -8.0, 0.2), (0.6, 0.6, 0.6)),
    )
    world = World(make_terrain(size_m=(40.0, 40.0), obstacles=obstacles), load_vehicle("suv"))
    try:
        world.reset_vehicle(Pose2D(0.0, 0.0, 0.0))
        scan = Lidar(EXACT).scan(world)
    finally:
        world.close()
    for ob in obstacles:
        mine = scan.semantic == ob.semantic_class
        assert mine.sum() >= 3, SemanticClass(ob.semantic_class).name
        d = np.linalg.norm(scan.points_world[mine, :2] - np.array(ob.position_m[:2]), axis=1)
        assert d.max() < ob.footprint_radius_m + 0.05
    # Every return near the tree trunk's column is the tree's, not ground.
    near = scan.hit & (np.linalg.norm(scan.points_world[:, :2] - [8.0, 0.0], axis=1) < 0.35)
    near &= scan.points_world[:, 2] > 0.2
    assert near.any()
    assert (scan.semantic[near] == SemanticClass.TREE).all()


def test_more_rays_than_one_batch(flat_world: World) -> None:
    cfg = LidarConfig(32, 600, (-30.0, 10.0), 40.0, 0.3, 0.0)  # 19,200 rays: two batches
    scan = Lidar(cfg).scan(flat_world)
    assert scan.hit.shape == (19200,)
    per_channel = scan.hit.reshape(32, 600).mean(axis=1)
    # Every downward channel hits the plane all around, in both batches.
    assert (per_channel[:20] == 1.0).all()


def test_range_noise_is_seeded_and_has_its_std(flat_world: World) -> None:
    noisy = Lidar(dataclasses.replace(EXACT, range_noise_std_m=0.05))
    a = noisy.scan(flat_world, np.random.default_rng(3))
    b = noisy.scan(flat_world, np.random.default_rng(3))
    exact = Lidar(EXACT).scan(flat_world)
    np.testing.assert_array_equal(a.range_m, b.range_m)
    err = (a.range_m - exact.range_m)[exact.hit]
    assert 0.04 < err.std() < 0.06


def test_presets_and_bad_configs() -> None:
    assert LIDAR_PRESETS["os128"].channels == 128
    assert LIDAR_PRESETS["os128"].num_rays == 128 * 1024
    assert make_lidar_config({"channels": 4, "horizontal_resolution": 8}).num_rays == 32
    with pytest.raises(ValueError, match=r"unknown lidar preset 'velodyne'.*os128"):
        make_lidar_config("velodyne")
    with pytest.raises(ValueError, match=r"unknown key.*beams"):
        make_lidar_config({"beams": 4})
    with pytest.raises(ValueError, match=r"min_range_m < max_range_m"):
        LidarConfig(max_range_m=0.1, min_range_m=0.5)
    with pytest.raises(ValueError, match=r"vertical_fov_deg"):
        LidarConfig(vertical_fov_deg=(10.0, -10.0))
