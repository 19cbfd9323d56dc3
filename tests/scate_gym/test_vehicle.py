"""Vehicle specs and the URDF generator."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from scate_gym.urdf import vehicle_urdf
from scate_gym.vehicle import load_vehicle, vehicle_names

VEHICLES = ["compact_car", "offroad_6x6", "suv"]


def test_shipped_vehicles() -> None:
    assert vehicle_names() == VEHICLES


@pytest.mark.parametrize(
    ("name", "wheels", "mass", "radius", "clearance"),
    [
        ("compact_car", 4, 1200, 0.30, 0.15),
        ("suv", 4, 2000, 0.38, 0.22),
        ("offroad_6x6", 6, 6000, 0.55, 0.40),
    ],
)
def test_spec_matches_its_class(
    name: str, wheels: int, mass: float, radius: float, clearance: float
) -> None:
    spec = load_vehicle(name)
    assert spec.num_wheels == wheels
    assert spec.mass_kg == pytest.approx(mass, rel=0.1)
    assert spec.wheel_radius_m == pytest.approx(radius, rel=0.1)
    assert spec.ground_clearance_m == pytest.approx(clearance, rel=0.1)


def test_capabilities_are_ordered() -> None:
    car, suv, truck = (load_vehicle(n) for n in ("compact_car", "suv", "offroad_6x6"))
    assert car.suspension_travel_m[0] < suv.suspension_travel_m[0] < truck.suspension_travel_m[0]
    assert car.driven_axles == (0,)
    assert suv.driven_axles == (0, 1)
    assert truck.driven_axles == (0, 1, 2)


@pytest.mark.parametrize("name", VEHICLES)
def test_urdf_has_one_suspension_per_wheel_and_the_spec_mass(name: str) -> None:
    spec = load_vehicle(name)
    root = ET.fromstring(vehicle_urdf(spec))
    joints = root.findall("joint")
    kinds = [j.get("type") for j in joints]
    assert kinds.count("prismatic") == spec.num_wheels
    assert kinds.count("continuous") == spec.num_wheels
    steered = 2 * len(spec.steered_axles)
    assert kinds.count("revolute") == steered
    total = sum(float(m.get("value")) for m in root.iter("mass"))
    assert total == pytest.approx(spec.mass_kg)
    for j in joints:
        if j.get("type") == "prismatic":
            limit = j.find("limit")
            assert float(limit.get("lower")) == -spec.suspension_travel_m[0]
            assert float(limit.get("upper")) == spec.suspension_travel_m[1]


def test_unknown_vehicle_lists_valid_names() -> None:
    with pytest.raises(ValueError, match=r"unknown vehicle 'tank'.*compact_car"):
        load_vehicle("tank")


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "v.toml"
    path.write_text(text)
    return path


def test_unknown_key_is_named(tmp_path: Path) -> None:
    text = Path(load_vehicle.__globals__["data_dir"]("vehicles") / "suv.toml").read_text()
    path = _write(tmp_path, text + "\nturbo = true\n")
    with pytest.raises(ValueError, match=r"v\.toml.*unknown key.*turbo.*valid keys"):
        load_vehicle(path)


def test_malformed_file_is_named(tmp_path: Path) -> None:
    path = _write(tmp_path, "name = \n")
    with pytest.raises(ValueError, match=r"malformed TOML file .*v\.toml"):
        load_vehicle(path)


def test_bad_value_is_named(tmp_path: Path) -> None:
    text = Path(load_vehicle.__globals__["data_dir"]("vehicles") / "suv.toml").read_text()
    path = _write(tmp_path, text.replace("mass_kg = 2000.0", "mass_kg = -5.0"))
    with pytest.raises(ValueError, match=r"mass_kg must be a positive"):
        load_vehicle(path)
    path = _write(tmp_path, text.replace("mass_kg = 2000.0", 'mass_kg = "heavy"'))
    with pytest.raises(ValueError, match=r"mass_kg: expected a number"):
        load_vehicle(path)
