"""The numba ray caster against PyBullet's rayTestBatch, and its answers to bad input."""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import pickle

import numpy as np
import pytest

from scate_gym.lidar import Lidar, LidarConfig, make_lidar_config
from scate_gym.raycast import HULL_MARGIN_M, HeightfieldScene, ellipsoid_hull_planes
from scate_gym.raycast.cast import KERNEL_SOURCES_SHA256, kernel_sources_sha256
from scate_gym.rotation import rpy_matrix
from scate_gym.semantics import NO_HIT, SemanticClass
from scate_gym.terrain import Obstacle, Pose2D, Terrain, generate, load_scene
from scate_gym.vehicle import load_vehicle
from scate_gym.world import ENV_GROUP, World, _ellipsoid_vertices
from tests.conftest import make_terrain

# A smaller sibling of the os128 preset: same field of view and range, 1/16 of the rays.
SMALL = LidarConfig(32, 256, (-22.5, 22.5), 100.0, 0.3, 0.0)
NUM_POSES = 8
AGREEMENT = 0.995
RANGE_TOL_M = 0.01
LIDAR_TINY = LidarConfig(8, 64, (-30.0, 10.0), 30.0, 0.3, 0.0)


@pytest.fixture(scope="module")
def train_world():
    spec = load_scene("train")
    world = World(generate(spec, spec.layout_seed), load_vehicle("suv"))
    yield world
    world.close()


def sensor_poses(terrain: Terrain, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Seeded sensor origins (3,) 1.8 m above the ground, clear of obstacles, with a random
    heading and a small tilt, as (origin, sensor-to-world rotation)."""
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = terrain.extent()
    xy = np.array([ob.position_m[:2] for ob in terrain.obstacles]).reshape(-1, 2)
    reach = np.array([ob.footprint_radius_m for ob in terrain.obstacles]) + 1.0
    poses = []
    while len(poses) < count:
        x, y = rng.uniform(x0 + 5, x1 - 5), rng.uniform(y0 + 5, y1 - 5)
        if (np.hypot(xy[:, 0] - x, xy[:, 1] - y) < reach).any():
            continue
        origin = np.array([x, y, float(terrain.height_at(x, y)) + 1.8])
        tilt = rng.normal(0.0, 0.05, 2)
        poses.append((origin, rpy_matrix(tilt[0], tilt[1], rng.uniform(-math.pi, math.pi))))
    return poses


def triangle_height(terrain: Terrain, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Height [m] of Bullet's triangulated height field at world (x, y) [m] inside the map."""
    h, cell = terrain.heights_m, terrain.cell_size_m
    fx, fy = (x - terrain.x_min_m) / cell, (y - terrain.y_min_m) / cell
    j = np.minimum(np.floor(fx).astype(int), h.shape[1] - 2)
    i = np.minimum(np.floor(fy).astype(int), h.shape[0] - 2)
    a, b = fx - j, fy - i
    h00, h10, h01, h11 = h[i, j], h[i, j + 1], h[i + 1, j], h[i + 1, j + 1]
    lower = h00 + (h10 - h00) * a + (h01 - h00) * b
    upper = h11 + (h01 - h11) * (1 - a) + (h10 - h11) * (1 - b)
    return np.where(a + b <= 1.0, lower, upper)


def agreement(a, b) -> dict[str, float]:
    """Fractions of rays on which two LidarScans agree."""
    both = a.hit & b.hit
    close = np.abs(a.range_m - b.range_m) <= RANGE_TOL_M
    same = a.semantic == b.semantic
    return {
        "hit_miss": float((a.hit == b.hit).mean()),
        "range_on_hits": float(close[both].mean()),
        "class_on_hits": float(same[both].mean()),
        "all": float(((a.hit == b.hit) & (~both | (close & same))).mean()),
    }


def test_agrees_with_ray_test_batch_on_the_train_scene(train_world: World) -> None:
    numba_lidar = Lidar(SMALL)
    reference = Lidar(dataclasses.replace(SMALL, engine="pybullet"))
    stats = []
    for origin, rot in sensor_poses(train_world.terrain, NUM_POSES, seed=7):
        a = numba_lidar.cast(train_world, origin, rot)
        b = reference.cast(train_world, origin, rot)
        stats.append(agreement(a, b))
        assert a.hit.mean() > 0.3  # the scan sees the ground
    for key in ("hit_miss", "range_on_hits", "class_on_hits", "all"):
        assert np.mean([s[key] for s in stats]) >= AGREEMENT, (key, stats)
    # Ranges that agree agree far better than the tolerance.
    assert max(s["all"] for s in stats) > 0.999


def test_every_obstacle_kind_is_hit_with_its_class() -> None:
    obstacles = (
        Obstacle("cylinder", int(SemanticClass.TREE), (8.0, 0.0, 3.0), (0.3, 0.3, 6.0)),
        Obstacle("ellipsoid", int(SemanticClass.BUSH), (0.0, 8.0, 0.6), (1.0, 0.8, 0.7), 0.5),
        Obstacle("box", int(SemanticClass.PILLAR), (-8.0, 0.0, 0.75), (0.15, 0.25, 0.75), 0.3),
        Obstacle("sphere", int(SemanticClass.ROCK), (0.0, -8.0, 0.2), (0.6, 0.6, 0.6)),
    )
    world = World(make_terrain(size_m=(40.0, 40.0), obstacles=obstacles), load_vehicle("suv"))
    try:
        origin, rot = np.array([0.0, 0.0, 1.5]), np.eye(3)
        cfg = LidarConfig(24, 720, (-30.0, 10.0), 30.0, 0.3, 0.0)
        a = Lidar(cfg).cast(world, origin, rot)
        b = Lidar(dataclasses.replace(cfg, engine="pybullet")).cast(world, origin, rot)
    finally:
        world.close()
    assert agreement(a, b)["all"] >= AGREEMENT
    for ob in obstacles:
        mine = a.semantic == ob.semantic_class
        assert mine.sum() >= 10, SemanticClass(ob.semantic_class).name
        d = np.linalg.norm(a.points_world[mine, :2] - np.array(ob.position_m[:2]), axis=1)
        assert d.max() < ob.footprint_radius_m + 0.01


def test_primitives_are_exact() -> None:
    obstacles = (
        Obstacle("cylinder", 6, (5.0, 0.0, 2.0), (0.3, 0.3, 4.0)),
        Obstacle("sphere", 9, (0.0, 5.0, 1.0), (0.5, 0.5, 0.5)),
        Obstacle("box", 8, (-5.0, 0.0, 1.0), (0.2, 0.4, 1.0), math.pi / 2),
        Obstacle("ellipsoid", 7, (0.0, -5.0, 1.0), (1.0, 0.8, 0.7)),
    )
    scene = HeightfieldScene.from_terrain(make_terrain(size_m=(20.0, 20.0), obstacles=obstacles))
    start = np.tile([0.0, 0.0, 1.0], (4, 1))
    ends = np.array([[10.0, 0.0, 1.0], [0.0, 10.0, 1.0], [-10.0, 0.0, 1.0], [0.0, -10.0, 1.0]])
    hits = scene.cast(start, ends)
    np.testing.assert_array_equal(hits.obstacle, [0, 1, 2, 3])
    # Entry distances: cylinder radius, sphere radius, the box's y half extent along x after a
    # quarter turn, the ellipsoid's b semi-axis plus the hull margin.
    np.testing.assert_allclose(hits.fraction[:3] * 10.0, [4.7, 4.5, 4.6], atol=1e-9)
    # (Growing the hull's faces by the margin grows it a little more at its vertices.)
    np.testing.assert_allclose(hits.fraction[3] * 10.0, 5.0 - 0.8 - HULL_MARGIN_M, atol=1e-4)
    np.testing.assert_allclose(hits.point_m, start + hits.fraction[:, None] * (ends - start))


def test_quads_split_like_bullet() -> None:
    """Vertical rays over a random height field land on Bullet's triangles (diagonal from
    vertex (i, j + 1) to (i + 1, j)), not on a bilinear surface."""
    rng = np.random.default_rng(3)
    heights = rng.uniform(-1.0, 1.0, (41, 51))
    terrain = make_terrain(heights)
    world = World(terrain, load_vehicle("suv"))
    try:
        x0, x1, y0, y1 = terrain.extent()
        xy = np.column_stack([rng.uniform(x0, x1, 4000), rng.uniform(y0, y1, 4000)])
        starts = np.column_stack([xy, np.full(4000, 5.0)])
        ends = np.column_stack([xy, np.full(4000, -5.0)])
        ref = world.client.rayTestBatch(
            starts.tolist(), ends.tolist(), collisionFilterMask=ENV_GROUP
        )
    finally:
        world.close()
    hits = HeightfieldScene.from_terrain(terrain).cast(starts, ends)
    assert hits.terrain.all()
    # Bullet keeps heights in float32.
    np.testing.assert_allclose(hits.point_m[:, 2], [r[3][2] for r in ref], atol=1e-5)


def test_bullet_chunks_reproduce_its_height_field_test() -> None:
    """Segments that start below the ground and rise: Bullet's chunk test lets some through;
    ``bullet_chunks=True`` agrees with it, the default hits the first surface."""
    rng = np.random.default_rng(1)
    terrain = make_terrain(rng.normal(0.0, 0.3, (61, 81)))
    world = World(terrain, load_vehicle("suv"))
    n = 16000
    x0, x1, y0, y1 = terrain.extent()
    starts = np.column_stack(
        [rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), rng.uniform(-1.5, -0.8, n)]
    )
    ends = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), np.full(n, 3.0)])
    try:
        ref = world.client.rayTestBatch(
            starts.tolist(), ends.tolist(), numThreads=0, collisionFilterMask=ENV_GROUP
        )
    finally:
        world.close()
    ref_hit = np.array([r[0] >= 0 for r in ref])
    compat = HeightfieldScene.from_terrain(terrain, bullet_chunks=True).cast(starts, ends)
    exact = HeightfieldScene.from_terrain(terrain).cast(starts, ends)
    # Where a segment leaves a chunk, Bullet's walk may or may not test the cell past the exit,
    # depending on its rounding: about 1 % of these (adversarial) segments differ there.
    assert (compat.hit == ref_hit).mean() >= 0.98
    assert (exact.hit == ref_hit).mean() < 0.95  # the reference misses real crossings
    assert exact.hit.all()  # every one of these segments crosses the surface
    z = triangle_height(terrain, exact.point_m[:, 0], exact.point_m[:, 1])
    np.testing.assert_allclose(exact.point_m[:, 2], z, atol=1e-9)  # on the surface


def test_bad_segments_hit_nothing_and_stay_finite() -> None:
    scene = HeightfieldScene.from_terrain(
        make_terrain(obstacles=(Obstacle("sphere", 9, (0.0, 0.0, 0.5), (0.5, 0.5, 0.5)),))
    )
    nan, inf = float("nan"), float("inf")
    starts = np.array(
        [
            [0.0, 0.0, 5.0],  # zero length
            [nan, 0.0, 5.0],
            [0.0, 0.0, 5.0],  # NaN end (NaN direction)
            [inf, 0.0, 5.0],
            [0.0, 0.0, 5.0],  # end at infinity
            [100.0, 0.0, -3.0],  # entirely outside the map, below the ground's level
            [0.0, 0.0, 0.5],  # inside the sphere: it is not hit from inside
        ]
    )
    ends = np.array(
        [
            [0.0, 0.0, 5.0],
            [0.0, 0.0, -5.0],
            [nan, nan, nan],
            [0.0, 0.0, -5.0],
            [0.0, 0.0, -inf],
            [120.0, 0.0, -3.0],
            [0.0, 0.0, 0.9],
        ]
    )
    hits = scene.cast(starts, ends)
    assert not hits.hit.any()
    np.testing.assert_array_equal(hits.fraction, 1.0)
    np.testing.assert_array_equal(hits.point_m, 0.0)
    np.testing.assert_array_equal(hits.obstacle, -1)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        scene.cast(np.zeros((3, 2)), np.zeros((3, 2)))
    empty = scene.cast(np.zeros((0, 3)), np.zeros((0, 3)))
    assert empty.hit.shape == (0,)


def test_origins_outside_the_map_or_below_the_ground() -> None:
    scene = HeightfieldScene.from_terrain(
        make_terrain(size_m=(20.0, 20.0))
    )  # flat z = 0, |x| <= 10
    starts = np.array(
        [
            [-15.0, 0.0, 2.0],  # outside the map, descending into it: hits inside
            [-15.0, 0.0, -1.0],  # outside and below the ground's level, rising: hits from below
            [-30.0, 0.0, -1.0],  # crosses the ground's level outside the map only
            [0.0, 0.0, -1.0],  # below the ground, rising: hits the ground from below
            [0.0, 0.0, -1.0],  # below the ground, sinking: nothing below
            [-5.0, 0.0, -1.0],  # below the ground, level with it: nothing to cross
            [0.0, 0.0, 1.0],  # descending, but reaches the ground's level past the map's edge
        ]
    )
    ends = np.array(
        [
            [5.0, 0.0, -2.0],
            [5.0, 0.0, 1.0],
            [-10.5, 0.0, 1.0],
            [2.0, 0.0, 1.0],
            [0.0, 0.0, -5.0],
            [5.0, 0.0, -1.0],
            [30.0, 0.0, -1.0],
        ]
    )
    hits = scene.cast(starts, ends)
    np.testing.assert_array_equal(hits.hit, [True, True, False, True, False, False, False])
    np.testing.assert_allclose(hits.point_m[0], [-5.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(hits.point_m[1], [-5.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(hits.point_m[3], [1.0, 0.0, 0.0], atol=1e-9)


def test_nan_pose_gives_an_empty_scan() -> None:
    world = World(make_terrain(size_m=(20.0, 20.0)), load_vehicle("suv"))
    try:
        scan = Lidar(LIDAR_TINY).cast(world, np.full(3, np.nan), np.eye(3))
    finally:
        world.close()
    assert not scan.hit.any()
    assert np.isfinite(scan.points_world).all() and np.isfinite(scan.range_m).all()
    assert (scan.semantic == NO_HIT).all()
    assert (scan.range_m == LIDAR_TINY.max_range_m).all()


def test_never_hits_the_moving_vehicle() -> None:
    """The vehicle is not part of the caster's scene: its own LiDAR, and a LiDAR looking at it
    from outside, see through it while it drives."""
    world = World(make_terrain(size_m=(60.0, 60.0)), load_vehicle("suv"))
    lidar = Lidar(dataclasses.replace(LIDAR_TINY, min_range_m=0.0, channels=32))
    try:
        world.reset_vehicle(Pose2D(0.0, 0.0, 0.3))
        for _ in range(5):
            world.step(np.array([1.0, 0.3]))
            pos, rot = world.body_pose()
            half = np.array(world.spec.chassis_size_m) / 2 + 0.05
            for origin in (lidar.sensor_pose(world)[0], pos + np.array([4.0, 0.0, 0.5])):
                scan = lidar.cast(world, origin, np.eye(3))
                assert scan.hit.mean() > 0.5
                points = scan.points_world[scan.hit]
                inside = (np.abs((points - pos) @ rot) < half).all(axis=1)
                assert not (inside & (points[:, 2] > 0.01)).any()  # only the ground under it
    finally:
        world.close()


def test_scene_is_cached_per_terrain() -> None:
    lidar = Lidar(LIDAR_TINY)
    a, b = make_terrain(), make_terrain()
    assert lidar.scene(a) is lidar.scene(a)
    assert lidar.scene(b) is not lidar.scene(a)


def test_engine_is_selectable_and_checked() -> None:
    assert LidarConfig().engine == "numba"
    assert make_lidar_config({"engine": "pybullet"}).engine == "pybullet"
    with pytest.raises(ValueError, match=r"engine.*'optix'.*numba"):
        make_lidar_config({"engine": "optix"})
    with pytest.raises(ValueError, match=r"unknown engine 'optix'"):
        LidarConfig(engine="optix")  # type: ignore[arg-type]


def test_hull_is_the_worlds_ellipsoid_mesh() -> None:
    verts = np.array(_ellipsoid_vertices(1.0, 0.8, 0.7))
    planes = ellipsoid_hull_planes(1.0, 0.8, 0.7)
    assert planes.shape == (200, 4)
    # Every mesh vertex is on the hull, and on at least three of its faces.
    slack = verts @ planes[:, :3].T - planes[:, 3]
    assert slack.max() < 1e-12
    assert ((np.abs(slack) < 1e-9).sum(axis=1) >= 3).all()


def test_lidar_pickles_without_its_scene() -> None:
    lidar = Lidar(LIDAR_TINY)
    lidar.scene(make_terrain())
    clone = pickle.loads(pickle.dumps(lidar))
    assert clone.config == lidar.config
    assert clone._scene is None


def _cast_in_child(scene: HeightfieldScene, starts: np.ndarray, ends: np.ndarray, queue) -> None:
    queue.put(scene.cast(starts, ends).fraction)


def test_casts_in_a_child_forked_after_a_parallel_cast() -> None:
    """GNU OpenMP threads do not survive a fork: a forked child casts on one thread."""
    scene = HeightfieldScene.from_terrain(make_terrain())
    starts = np.tile([0.0, 0.0, 1.0], (1000, 1))
    ends = starts + np.column_stack([np.linspace(-5, 5, 1000), np.ones(1000), np.full(1000, -3)])
    expected = scene.cast(starts, ends).fraction  # the parent runs the parallel kernel
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_cast_in_child, args=(scene, starts, ends, queue))
    child.start()
    try:
        got = queue.get(timeout=120)
    finally:
        child.join(10)
    assert child.exitcode == 0
    np.testing.assert_array_equal(got, expected)


def test_kernel_digest_names_the_compiled_sources() -> None:
    """Numba's disk cache of the parallel kernel is checked against ``cast.py`` alone, and the
    kernel inlines its sibling modules: their digest in ``cast.py`` must be current, so that an
    edit to a sibling kernel also recompiles the cached one."""
    current = kernel_sources_sha256()
    assert KERNEL_SOURCES_SHA256 == current, (
        f"set KERNEL_SOURCES_SHA256 in scate_gym/raycast/cast.py to {current!r}"
    )


def test_scene_record_is_read_only_and_bucket_size_checked() -> None:
    obstacles = (Obstacle("sphere", int(SemanticClass.ROCK), (2.0, 0.0, 0.3), (0.5, 0.5, 0.5)),)
    scene = HeightfieldScene.from_terrain(make_terrain(obstacles=obstacles))
    arrays = [v for v in scene.arrays if isinstance(v, np.ndarray)]
    assert len(arrays) >= 20 and not any(a.flags.writeable for a in arrays)
    with pytest.raises(ValueError, match="bucket_size_m"):
        HeightfieldScene.from_terrain(make_terrain(), bucket_size_m=0.0)
