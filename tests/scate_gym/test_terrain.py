"""Terrain generation: determinism, shipped scenes, strict loading, seeds, interpolation."""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import numpy as np
import pytest

from scate_gym.config import from_dict
from scate_gym.semantics import OBSTACLE_CLASSES, SemanticClass
from scate_gym.terrain import (
    Obstacle,
    Pose2D,
    SceneSpec,
    Terrain,
    check_seed,
    generate,
    load_scene,
    scene_names,
    scene_path,
)

SHIPPED = [
    "eval",
    "random",
    "random_easy",
    "random_hard",
    "scenario_1",
    "scenario_2",
    "scenario_3",
    "scenario_4",
    "train",
    "val",
]


@functools.cache
def _shipped(name: str) -> Terrain:
    spec = load_scene(name)
    return generate(spec, spec.layout_seed if spec.layout_seed is not None else 12345)


def _small(**overrides: object) -> SceneSpec:
    """A 24 m x 12 m scene with a straight trail along y = 0, built from kwargs."""
    data: dict[str, object] = {
        "name": "small",
        "size_m": [24.0, 12.0],
        "start": [-10.0, 0.0, 0.0],
        "goal": [10.0, 0.0],
        "layout_seed": 0,
        "clearance_m": 2.0,
        "trails": [{"points": [[-12.0, 0.0], [12.0, 0.0]], "width_m": 4.0}],
    }
    data.update(overrides)
    return from_dict(SceneSpec, data)


def _write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _bottom_top(o: Obstacle) -> tuple[float, float]:
    half = o.size_m[2] / 2.0 if o.kind == "cylinder" else o.size_m[2]
    return o.position_m[2] - half, o.position_m[2] + half


# ---------------------------------------------------------------------------- determinism


def test_same_spec_and_seed_give_bitwise_equal_terrain() -> None:
    spec = load_scene("random")
    a, b = generate(spec, 42), generate(spec, 42)
    assert a.heights_m.tobytes() == b.heights_m.tobytes()
    assert a.classes.tobytes() == b.classes.tobytes()
    assert a.obstacles == b.obstacles and len(a.obstacles) > 0
    assert (a.start, a.goal) == (b.start, b.goal)


def test_different_seeds_give_different_random_terrain() -> None:
    spec = load_scene("random")
    a, b = generate(spec, 0), generate(spec, 1)
    assert not np.array_equal(a.heights_m, b.heights_m)
    assert a.obstacles != b.obstacles
    assert (a.start, a.goal) != (b.start, b.goal)
    assert 40.0 <= math.hypot(a.goal.x_m - a.start.x_m, a.goal.y_m - a.start.y_m) <= 50.0


def test_generation_leaves_global_numpy_rng_alone() -> None:
    before = np.random.get_state()[1].copy()  # noqa: NPY002 - reading the legacy global RNG
    generate(_small(bump_groups=[{"count": 3}], rough_groups=[{"count": 2}]), 3)
    assert np.array_equal(np.random.get_state()[1], before)  # noqa: NPY002


def test_generate_rejects_negative_seed() -> None:
    with pytest.raises(ValueError, match="non-negative"):
        generate(_small(), -1)


# -------------------------------------------------------------------------- shipped scenes


def test_scene_names_lists_the_shipped_scenes() -> None:
    assert scene_names() == SHIPPED
    assert scene_path("train").name == "train.toml"


def test_val_scene_is_eval_with_another_layout() -> None:
    """Model choices are made on val and reported on eval: the same generator, another draw."""
    val, ev = load_scene("val"), load_scene("eval")
    assert val.layout_seed != ev.layout_seed
    assert dataclasses.replace(val, name="eval", layout_seed=ev.layout_seed) == ev
    a, b = _shipped("val"), _shipped("eval")
    assert not np.array_equal(a.classes, b.classes)
    assert {o.position_m for o in a.obstacles}.isdisjoint({o.position_m for o in b.obstacles})


def _top_above_ground_m(terrain: Terrain, o: Obstacle) -> float:
    """Height of an obstacle's highest point above the ground at its centre [m]."""
    ground = float(terrain.height_at(o.position_m[0], o.position_m[1]))
    half = o.size_m[2] / 2 if o.kind == "cylinder" else o.size_m[2]
    return o.position_m[2] + half - ground


def test_eval_scene_obstacles_are_mostly_low() -> None:
    """The eval scene is made hard on purpose: most obstacles stand at most
    0.8 m above the ground (rocks, stumps, low bushes), as tall as its small domes, so that the
    height above the ground alone does not separate them."""
    terrain = _shipped("eval")
    tops = np.array([_top_above_ground_m(terrain, o) for o in terrain.obstacles])
    trees = np.array([o.semantic_class == SemanticClass.TREE for o in terrain.obstacles])
    low = tops <= 0.8
    assert low.sum() > trees.sum() > 0  # a tree is two primitives, trunk and crown
    # still clear obstacles, not ripples (a rock rests on the lowest ground under its
    # footprint, so one on a dome's flank can be nearly buried: a few)
    assert (tops[low] > 0.15).mean() > 0.95
    bumps = load_scene("eval").bump_groups
    assert any(g.height_m[0] <= 0.2 and g.height_m[1] >= 0.6 for g in bumps)


def test_train_scene_has_low_obstacles() -> None:
    """The train scene holds low obstacles too (rocks, stumps, low bushes at most 0.8 m above
    the ground), so that the unlabeled data the vehicle collects shows what the eval scene asks
    about."""
    terrain = _shipped("train")
    tops = np.array([_top_above_ground_m(terrain, o) for o in terrain.obstacles])
    low = tops <= 0.8
    assert low.sum() >= 300
    assert (tops[low] > 0.15).mean() > 0.95
    classes = {o.semantic_class for o, is_low in zip(terrain.obstacles, low, strict=True) if is_low}
    assert {SemanticClass.ROCK, SemanticClass.PILLAR, SemanticClass.BUSH} <= classes


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scene_is_valid(name: str) -> None:
    spec = load_scene(name)
    terrain = _shipped(name)
    assert spec.name == name and terrain.name == name
    assert terrain.heights_m.dtype == np.float64 and np.isfinite(terrain.heights_m).all()
    assert terrain.classes.dtype == np.int8
    assert 0 <= terrain.classes.min() and terrain.classes.max() <= SemanticClass.SLOPE
    x0, x1, y0, y1 = terrain.extent()
    assert x1 - x0 == pytest.approx(spec.size_m[0]) and y1 - y0 == pytest.approx(spec.size_m[1])
    assert x0 == pytest.approx(-x1)
    for p in (terrain.start, terrain.goal):
        assert terrain.in_bounds(p.x_m, p.y_m, margin_m=1.0)
        # the start and goal pads are level
        r = np.linspace(-1.5, 1.5, 31)
        dx, dy = np.meshgrid(r, r)
        disc = dx**2 + dy**2 <= 1.5**2
        assert np.ptp(terrain.height_at(p.x_m + dx[disc], p.y_m + dy[disc])) < 0.01
    assert terrain.obstacles
    for o in terrain.obstacles:
        assert o.semantic_class in OBSTACLE_CLASSES
        for p in (terrain.start, terrain.goal):
            gap = math.hypot(o.position_m[0] - p.x_m, o.position_m[1] - p.y_m)
            assert gap - o.footprint_radius_m >= 4.0 - 1e-9
        if o.kind == "sphere" and o.semantic_class == SemanticClass.TREE:
            continue  # a crown sits on its trunk, not on the ground
        ground = float(terrain.height_at(o.position_m[0], o.position_m[1]))
        bottom, top = _bottom_top(o)
        assert bottom <= ground < top, (name, o)


def test_every_class_appears_in_train() -> None:
    terrain = _shipped("train")
    assert set(np.unique(terrain.classes)) == {int(c) for c in SemanticClass if c <= 5}
    assert {o.semantic_class for o in terrain.obstacles} == set(OBSTACLE_CLASSES)


def test_scenario_1_has_tough_bumps_on_the_direct_line() -> None:
    terrain = _shipped("scenario_1")
    s, g = terrain.start, terrain.goal
    t = np.linspace(0.0, 1.0, 2001)
    x, y = s.x_m + t * (g.x_m - s.x_m), s.y_m + t * (g.y_m - s.y_m)
    bump = terrain.class_at(x, y) == SemanticClass.BUMP
    starts = np.flatnonzero(np.diff(bump.astype(int)) == 1)
    ends = np.flatnonzero(np.diff(bump.astype(int)) == -1)
    peaks = [
        terrain.height_at(x[a : b + 1], y[a : b + 1]).max()
        for a, b in zip(starts, ends, strict=True)
    ]
    assert len(peaks) >= 3 and min(peaks) >= 0.2


@pytest.mark.slow
def test_scenario_1_mounds_are_for_the_6x6_only() -> None:
    """The scene's claim, on each vehicle's own ground truth: the 6x6 drives the mound band,
    the compact car and the suv must go round it."""
    from scate_gym.ground_truth import ground_truth
    from scate_gym.vehicle import load_vehicle

    terrain = _shipped("scenario_1")
    mounds = terrain.classes == SemanticClass.BUMP
    share = {
        v: float(ground_truth(terrain, load_vehicle(v)).traversable[mounds].mean())
        for v in ("compact_car", "suv", "offroad_6x6")
    }
    assert share["offroad_6x6"] >= 0.95, share
    assert share["compact_car"] <= 0.25 and share["suv"] <= 0.25, share


@pytest.mark.slow
def test_scenario_1_field_spans_the_route_so_only_the_6x6_goes_straight() -> None:
    """On each vehicle's own ground truth (routes as :mod:`scate_gym.solvable` finds them):
    the 6x6 has a route inside the corridor |y| <= 3 m of the direct line, through the field;
    the compact car and the suv have none inside |y| <= 7.5 m (the field's width), so they
    must go round it, and a route round it exists."""
    from scate_gym.solvable import blocked_mask, route_exists
    from scate_gym.vehicle import load_vehicle

    terrain = _shipped("scenario_1")
    ys = terrain.y_min_m + terrain.cell_size_m * np.arange(terrain.heights_m.shape[0])

    def corridor(half_width_m: float) -> np.ndarray:
        outside = np.abs(ys) > half_width_m
        return np.broadcast_to(outside[:, None], terrain.heights_m.shape)

    six = load_vehicle("offroad_6x6")
    assert route_exists(terrain, six, blocked=blocked_mask(terrain, six) | corridor(3.0))
    for name in ("compact_car", "suv"):
        spec = load_vehicle(name)
        blocked = blocked_mask(terrain, spec)
        assert route_exists(terrain, spec, blocked=blocked), name
        assert not route_exists(terrain, spec, blocked=blocked | corridor(7.5)), name


def test_scenario_2_has_bushes_beside_the_bump() -> None:
    terrain = _shipped("scenario_2")
    assert terrain.class_at(0.0, 0.0) == SemanticClass.BUMP
    bushes = [o for o in terrain.obstacles if o.semantic_class == SemanticClass.BUSH]
    near = [o for o in bushes if math.hypot(*o.position_m[:2]) - o.footprint_radius_m < 3.0]
    assert len(near) >= 4


def test_random_obstacles_keep_off_trails() -> None:
    terrain = _shipped("random")
    for o in terrain.obstacles:
        r = np.linspace(-o.footprint_radius_m, o.footprint_radius_m, 9)
        xx, yy = np.meshgrid(o.position_m[0] + r, o.position_m[1] + r)
        assert not (terrain.class_at(xx, yy) == SemanticClass.TRAIL).any(), o


# ----------------------------------------------------------------------- feature behaviour


def test_trail_is_level_across() -> None:
    terrain = generate(_small(base={"amplitude_m": 0.3, "wavelengths_m": [6.0]}), 0)
    y = np.linspace(-1.9, 1.9, 39)
    for x in np.linspace(-6.0, 6.0, 7):
        assert np.ptp(terrain.height_at(np.full_like(y, x), y)) < 1e-3
        assert (terrain.class_at(np.full_like(y, x), y) == SemanticClass.TRAIL).all()


@pytest.mark.parametrize(("placement", "inside"), [("on_trail", True), ("off_trail", False)])
def test_group_placement_relative_to_trails(placement: str, inside: bool) -> None:
    group = {"count": 6, "placement": placement, "lateral_m": 0.0, "radius_m": [0.5, 1.0]}
    group |= {"height_m": [0.2, 0.3], "max_slope_deg": 60.0}
    terrain = generate(_small(base={"amplitude_m": 0.0}, bump_groups=[group]), 1)
    i, _ = np.nonzero(terrain.classes == SemanticClass.BUMP)
    y = np.abs(terrain.y_min_m + i * terrain.cell_size_m)
    assert len(y) > 0
    if inside:
        assert y.max() <= 1.0 + 1e-9
    else:
        assert y.min() >= 2.0 + 1.5 - 1e-9  # half width + shoulder


def test_slope_reaches_its_height_and_angle() -> None:
    slope = {"center": [0.0, 4.0], "height_m": 0.5, "angle_deg": 20.0, "top_m": [2.0, 2.0]}
    spec = _small(base={"amplitude_m": 0.0}, trails=[], slopes=[slope], size_m=[24.0, 16.0])
    terrain = generate(spec, 0)
    assert float(terrain.height_at(0.0, 4.0)) == pytest.approx(0.5, abs=1e-3)
    gy, gx = np.gradient(terrain.heights_m, terrain.cell_size_m)
    steepest = math.degrees(math.atan(np.hypot(gx, gy).max()))
    assert 18.0 <= steepest <= 21.0
    assert (terrain.classes == SemanticClass.SLOPE).any()
    assert terrain.class_at(0.0, 4.0) == SemanticClass.GROUND  # the plateau is level


# ------------------------------------------------------------------------- strict loading


def test_unknown_scene_name_lists_valid_names() -> None:
    with pytest.raises(ValueError, match="unknown scene 'nope'") as err:
        load_scene("nope")
    assert all(name in str(err.value) for name in SHIPPED)


def test_missing_scene_file_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        load_scene(tmp_path / "missing.toml")


def test_unknown_top_level_key_names_file_and_key(tmp_path: Path) -> None:
    text = "size_m = [10.0, 10.0]\nstart = [0.0, 0.0, 0.0]\ngoal = [4.0, 0.0]\nlayout_seed = 0\n"
    path = _write(tmp_path, text + "size = 3\n")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['size'\]") as err:
        load_scene(path)
    assert str(path) in str(err.value) and "size_m" in str(err.value)


def test_unknown_nested_key_names_its_table(tmp_path: Path) -> None:
    text = "size_m = [10.0, 10.0]\nstart = [0.0, 0.0, 0.0]\ngoal = [4.0, 0.0]\nlayout_seed = 0\n"
    path = _write(tmp_path, text + "[[bump_groups]]\ncount = 2\nheigth_m = [0.1, 0.2]\n")
    with pytest.raises(ValueError, match=r"bump_groups\[0\].*'heigth_m'.*height_m"):
        load_scene(path)


def test_malformed_toml_names_the_file(tmp_path: Path) -> None:
    path = _write(tmp_path, "size_m = [10.0, 10.0\n")
    with pytest.raises(ValueError, match="malformed TOML") as err:
        load_scene(path)
    assert str(path) in str(err.value)


def test_obstacle_too_close_to_start_is_rejected(tmp_path: Path) -> None:
    text = "size_m = [20.0, 10.0]\nstart = [-5.0, 0.0, 0.0]\ngoal = [5.0, 0.0]\nlayout_seed = 0\n"
    path = _write(tmp_path, text + "[[bushes]]\ncenter = [-3.0, 1.0]\n")
    with pytest.raises(ValueError, match="near the start"):
        load_scene(path)


def test_name_defaults_to_the_file_stem(tmp_path: Path) -> None:
    text = "size_m = [10.0, 10.0]\nstart = [0.0, 0.0, 0.0]\ngoal = [4.0, 0.0]\nlayout_seed = 3\n"
    assert load_scene(_write(tmp_path, text, "my_scene.toml")).name == "my_scene"


# ---------------------------------------------------------------------------------- seeds


def test_check_seed_enforces_the_splits() -> None:
    spec = load_scene("random")
    check_seed(spec, 0, "train")
    check_seed(spec, 999_999, "train")
    check_seed(spec, 1_000_099, "test")
    for seed, split in ((1_000_000, "train"), (5, "test"), (1_000_100, "test"), (-1, "train")):
        with pytest.raises(ValueError, match="outside the"):
            check_seed(spec, seed, split)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="fixed layout"):
        check_seed(load_scene("train"), 0, "train")


def test_overlapping_seed_splits_are_rejected() -> None:
    with pytest.raises(ValueError, match="overlap"):
        _small(layout_seed=None, train_seeds=[0, 100], test_seeds=[50, 150])


# ------------------------------------------------------------------------- interpolation


def _noise_terrain() -> tuple[Terrain, np.ndarray, np.ndarray]:
    base = Terrain.flat((3.0, 2.0), 0.1)
    x0, _, y0, _ = base.extent()
    ny, nx = base.heights_m.shape
    x = x0 + np.arange(nx) * 0.1
    y = y0 + np.arange(ny) * 0.1
    rng = np.random.default_rng(0)
    heights = rng.normal(size=(ny, nx))
    terrain = Terrain(
        "noise", 0, heights, base.classes, 0.1, x0, y0, (), base.start, base.goal, 1.0
    )
    return terrain, x, y


def test_height_at_is_exact_on_vertices() -> None:
    terrain, x, y = _noise_terrain()
    xx, yy = np.meshgrid(x, y)
    assert np.array_equal(terrain.height_at(xx, yy), terrain.heights_m)


def test_height_at_is_bilinear_between_vertices() -> None:
    terrain, x, y = _noise_terrain()
    rng = np.random.default_rng(1)
    px = rng.uniform(x[0], x[-1], 500)
    py = rng.uniform(y[0], y[-1], 500)
    j = np.minimum(np.searchsorted(x, px, side="right") - 1, len(x) - 2)
    i = np.minimum(np.searchsorted(y, py, side="right") - 1, len(y) - 2)
    tx, ty = (px - x[j]) / 0.1, (py - y[i]) / 0.1
    h = terrain.heights_m
    expected = (1 - ty) * ((1 - tx) * h[i, j] + tx * h[i, j + 1]) + ty * (
        (1 - tx) * h[i + 1, j] + tx * h[i + 1, j + 1]
    )
    np.testing.assert_allclose(terrain.height_at(px, py), expected, rtol=0, atol=1e-12)
    # outside the map the edge is held
    assert terrain.height_at(x[0] - 5.0, y[-1] + 5.0) == h[-1, 0]


def test_class_at_takes_the_nearest_vertex() -> None:
    terrain = _shipped("scenario_3")
    x0, _, y0, _ = terrain.extent()
    i, j = 123, 321
    c = terrain.cell_size_m
    near = terrain.class_at(x0 + (j + 0.4) * c, y0 + (i - 0.4) * c)
    assert near == terrain.classes[i, j]


def test_flat_is_zero_everywhere() -> None:
    terrain = Terrain.flat()
    assert terrain.heights_m.shape == (101, 201)
    assert not terrain.heights_m.any() and not terrain.classes.any()
    assert terrain.extent() == pytest.approx((-10.0, 10.0, -5.0, 5.0))
    rng = np.random.default_rng(0)
    assert not terrain.height_at(rng.uniform(-15, 15, 100), rng.uniform(-8, 8, 100)).any()
    assert terrain.in_bounds(9.0, 0.0) and not terrain.in_bounds(9.0, 0.0, margin_m=1.5)
    assert terrain.start == Pose2D(-6.0, 0.0, 0.0) and terrain.friction == 1.0


def test_data_types_are_re_exported_by_the_generator_module() -> None:
    import scate_gym.terrain as generator
    import scate_gym.terrain_types as types

    for name in ("Obstacle", "ObstacleKind", "Pose2D", "Terrain", "flat"):
        assert getattr(generator, name) is getattr(types, name), name
    assert generator.flat().heights_m.shape == (101, 201)
