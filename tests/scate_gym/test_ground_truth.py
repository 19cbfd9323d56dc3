"""The vehicle-aware ground truth on hand-made terrains, its limits and their cache."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from scate_gym import limits
from scate_gym.ground_truth import (
    GroundTruth,
    Reason,
    VehicleLimits,
    ground_truth,
    point_labels,
    pose_reasons,
    vehicle_limits,
)
from scate_gym.semantics import SemanticClass
from scate_gym.terrain import generate
from scate_gym.terrain_spec import BaseSpec, BumpSpec, PotholeSpec, SceneSpec, SlopeSpec
from scate_gym.terrain_types import Obstacle, Terrain
from scate_gym.vehicle import load_vehicle

VEHICLES = ("compact_car", "suv", "offroad_6x6")


def _scene(**features) -> Terrain:
    spec = SceneSpec(
        name="hand",
        size_m=(24.0, 16.0),
        start=(-10.0, 0.0, 0.0),
        goal=(10.0, 0.0),
        layout_seed=0,
        clearance_m=1.0,
        base=BaseSpec(wavelengths_m=()),
        **features,
    )
    return generate(spec, 0)


@pytest.fixture(scope="module")
def specs():
    return {v: load_vehicle(v) for v in VEHICLES}


@pytest.mark.parametrize("name", VEHICLES)
def test_flat_ground_is_traversable_everywhere_with_the_terrain_grid(specs, name):
    terrain = Terrain.flat((16.0, 10.0))
    truth = ground_truth(terrain, specs[name])
    assert truth.traversable.shape == terrain.heights_m.shape
    assert truth.traversable.dtype == np.bool_ and truth.reason.dtype == np.int8
    assert truth.traversable.all() and (truth.reason == Reason.OK).all()
    assert (truth.cell_size_m, truth.x_min_m, truth.y_min_m) == (
        terrain.cell_size_m,
        terrain.x_min_m,
        terrain.y_min_m,
    )
    assert truth.vehicle == name


def test_an_obstacle_footprint_is_never_traversable(specs):
    rock = Obstacle("sphere", int(SemanticClass.ROCK), (2.0, 1.0, 0.2), (0.6, 0.6, 0.6))
    terrain = Terrain.flat((16.0, 10.0), obstacles=[rock])
    for spec in specs.values():
        truth = ground_truth(terrain, spec)
        assert not truth.at(2.0, 1.0)
        assert not truth.at(2.0 + 0.55, 1.0)
        assert truth.reason[truth.reason != 0].min() == Reason.OBSTACLE
        assert truth.at(-5.0, -3.0)


def test_a_tree_crown_above_a_low_car_is_passed_under_but_not_by_the_tall_6x6(specs):
    # a crown whose bottom is 1.6 m up: the car's roof is at 1.45 m, the 6x6's at 2.6 m
    crown = Obstacle("sphere", int(SemanticClass.TREE), (0.0, 0.0, 2.6), (1.0, 1.0, 1.0))
    terrain = Terrain.flat((16.0, 10.0), obstacles=[crown])
    assert ground_truth(terrain, specs["compact_car"]).at(0.6, 0.0)
    assert not ground_truth(terrain, specs["offroad_6x6"]).at(0.6, 0.0)


def test_a_bump_taller_than_the_cars_clearance_stops_the_car_not_the_6x6(specs):
    terrain = _scene(bumps=(BumpSpec((0.0, 0.0), 0.3, 1.2, "cosine"),))
    car = ground_truth(terrain, specs["compact_car"])
    truck = ground_truth(terrain, specs["offroad_6x6"])
    assert not car.at(0.0, 0.0)
    assert car.reason[80, 120] == Reason.CHASSIS  # the bump's top vertex (y = 0, x = 0)
    assert truck.at(0.0, 0.0)
    bump = terrain.classes == SemanticClass.BUMP
    assert truck.share(terrain.classes, SemanticClass.BUMP) > car.share(
        terrain.classes, SemanticClass.BUMP
    )
    assert bump.any()


def test_a_slope_steeper_than_the_climb_limit_is_not_traversable(specs):
    car = specs["compact_car"]
    lim = vehicle_limits(car)
    steep = _scene(slopes=(SlopeSpec((0.0, 0.0), 2.0, lim.max_climb_deg + 6.0, (3.0, 3.0)),))
    gentle = _scene(slopes=(SlopeSpec((0.0, 0.0), 1.0, lim.max_climb_deg - 8.0, (3.0, 3.0)),))
    ramp_x = 1.5 + 0.5 * 2.0 / math.tan(math.radians(lim.max_climb_deg + 6.0))
    truth = ground_truth(steep, car)
    assert not truth.at(ramp_x, 0.0)
    assert truth.reason[80, 120 + round(ramp_x / 0.1)] in (Reason.SLOPE, Reason.CHASSIS)
    assert (truth.reason == Reason.SLOPE).any()
    ramp_x = 1.5 + 0.5 * 1.0 / math.tan(math.radians(lim.max_climb_deg - 8.0))
    assert ground_truth(gentle, car).at(ramp_x, 0.0)


def test_a_deep_pothole_traps_the_car_and_a_shallow_one_does_not(specs):
    deep = _scene(potholes=(PotholeSpec((0.0, 0.0), 0.4, 0.8),))
    shallow = _scene(potholes=(PotholeSpec((0.0, 0.0), 0.05, 1.0),))
    car = specs["compact_car"]
    assert not ground_truth(deep, car).at(0.0, 0.0)
    assert ground_truth(shallow, car).at(0.0, 0.0)


def test_at_is_false_outside_the_map_and_for_nan():
    terrain = Terrain.flat((10.0, 6.0))
    truth = ground_truth(terrain, load_vehicle("suv"))
    x0, x1, y0, y1 = terrain.extent()
    got = truth.at(np.array([x0, x1, x1 + 1.0, 0.0, np.nan]), np.array([y0, y1, 0.0, y0 - 1, 0]))
    assert got.tolist() == [True, True, False, False, False]
    assert truth.at(0.0, 0.0).shape == ()


def test_point_labels_are_false_on_obstacle_points_and_check_shapes():
    terrain = Terrain.flat((10.0, 6.0))
    spec = load_vehicle("suv")
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.5], [40.0, 0.0, 0.0]])
    sem = np.array([SemanticClass.GROUND, SemanticClass.TREE, SemanticClass.GROUND])
    assert point_labels(terrain, spec, pts, sem).tolist() == [True, False, False]
    with pytest.raises(ValueError, match=r"points_xyz must have shape \(N, 3\)"):
        point_labels(terrain, spec, pts[:, :2], sem)
    with pytest.raises(ValueError, match="semantic must be"):
        point_labels(terrain, spec, pts, sem[:2])
    truth = ground_truth(terrain, load_vehicle("compact_car"))
    with pytest.raises(ValueError, match="truth is for vehicle 'compact_car'"):
        point_labels(terrain, spec, pts, sem, truth=truth)


def test_bad_input_is_named():
    terrain = Terrain.flat((10.0, 6.0))
    spec = load_vehicle("suv")
    with pytest.raises(TypeError, match="terrain must be"):
        ground_truth(np.zeros((5, 5)), spec)
    with pytest.raises(TypeError, match="spec must be a VehicleSpec"):
        ground_truth(terrain, "suv")
    with pytest.raises(ValueError, match="pose_step_m"):
        ground_truth(terrain, spec, pose_step_m=0.0)
    with pytest.raises(ValueError, match="unknown vehicle 'tank'"):
        load_vehicle("tank")
    with pytest.raises(ValueError, match=r"poses must be \(N, 3\)"):
        pose_reasons(terrain, spec, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="traversable must be"):
        GroundTruth(np.zeros(3, bool), np.zeros(3, np.int8), 0.1, 0.0, 0.0, "x")
    good = vehicle_limits(spec)
    with pytest.raises(ValueError, match="max_climb_deg"):
        dataclasses.replace(good, max_climb_deg=95.0)


def test_pose_checks_stop_the_car_not_the_6x6_on_a_mound_between_the_tracks(specs):
    # 25 cm: above the car's 0.15 m clearance, below the 6x6's 0.40 m less its 0.1 m margin
    terrain = _scene(bumps=(BumpSpec((0.0, 0.0), 0.25, 1.3, "mound"),))
    x = np.arange(-6.0, 6.0, 0.1)
    poses = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    car = pose_reasons(terrain, specs["compact_car"], poses)
    truck = pose_reasons(terrain, specs["offroad_6x6"], poses)
    assert (car == Reason.CHASSIS).any() and car[0] == Reason.OK
    assert (truck == Reason.OK).all()


def test_a_user_toml_gets_limits_and_a_label_with_no_code_change(tmp_path, monkeypatch):
    monkeypatch.setenv("SCATE_GYM_CACHE_DIR", str(tmp_path / "cache"))
    measured = []

    def fake_measure(spec, **kwargs):
        measured.append(spec.name)
        return 12.5, []

    monkeypatch.setattr(limits, "max_climb_angle_deg", fake_measure)
    text = (load_vehicle.__globals__["data_dir"]("vehicles") / "suv.toml").read_text()
    text = text.replace('name = "suv"', 'name = "lifted_suv"').replace(
        "ground_clearance_m = 0.22", "ground_clearance_m = 0.35"
    )
    path = tmp_path / "lifted_suv.toml"
    path.write_text(text)
    spec = load_vehicle(path)
    lim = vehicle_limits(spec)
    assert isinstance(lim, VehicleLimits) and lim.max_climb_deg == 12.5
    assert measured == ["lifted_suv"]
    # 22 cm: under the lifted suv's 0.35 m clearance less margin, over the suv's 0.22 m
    terrain = _scene(bumps=(BumpSpec((0.0, 0.0), 0.22, 1.2, "cosine"),))
    truth = ground_truth(terrain, spec)
    assert truth.vehicle == "lifted_suv" and truth.at(0.0, 0.0)
    assert not ground_truth(terrain, load_vehicle("suv")).at(0.0, 0.0)
    # the second call reads the cache: no new measurement
    assert vehicle_limits(load_vehicle(path)).max_climb_deg == 12.5
    assert measured == ["lifted_suv"]
    assert (tmp_path / "cache" / "limits" / f"{limits.spec_digest(spec)}.json").is_file()


def test_shipped_vehicles_use_their_committed_climb_limits(monkeypatch, tmp_path):
    monkeypatch.setenv("SCATE_GYM_CACHE_DIR", str(tmp_path))  # an empty cache

    def refuse(*args, **kwargs):
        raise AssertionError("a shipped vehicle was measured again")

    monkeypatch.setattr(limits, "max_climb_angle_deg", refuse)
    got = {v: vehicle_limits(load_vehicle(v)).max_climb_deg for v in VEHICLES}
    assert got == pytest.approx(
        {"compact_car": 16.45, "suv": 21.82, "offroad_6x6": 16.45}, abs=0.01
    )
    with pytest.raises(LookupError, match="no measured climb limit"):
        limits.climb_limit_deg(
            dataclasses.replace(load_vehicle("suv"), mass_kg=2100.0), measure=False
        )


def test_digest_ignores_name_and_colour_but_not_physics():
    suv = load_vehicle("suv")
    same = dataclasses.replace(suv, name="other", color_rgba=(1.0, 0.0, 0.0, 1.0))
    heavier = dataclasses.replace(suv, mass_kg=2100.0)
    assert limits.spec_digest(same) == limits.spec_digest(suv)
    assert limits.spec_digest(heavier) != limits.spec_digest(suv)
