"""A small scene with every ingredient, for collection tests."""

from __future__ import annotations

from pathlib import Path

import pytest

SMALL_SCENE = """
# 36 m x 24 m: bumps, a rough patch and a pothole in the open, bushes and a tree aside.
size_m = [36.0, 24.0]
start = [-12.0, 0.0, 0.0]
goal = [12.0, 0.0]
layout_seed = 0
clearance_m = 3.0
[base]
amplitude_m = 0.05
wavelengths_m = [15.0]
[[bumps]]
center = [-4.0, 0.0]
height_m = 0.25
radius_m = 0.9
[[bumps]]
center = [3.0, 2.0]
height_m = 0.3
radius_m = 1.0
[[bumps]]
center = [5.0, -4.0]
height_m = 0.25
radius_m = 1.2
[[rough]]
center = [-3.0, -5.0]
radius_m = [3.0, 2.0]
amplitude_m = 0.06
[[potholes]]
center = [4.0, 5.0]
depth_m = 0.12
radius_m = 1.2
[[bushes]]
center = [0.0, 7.0]
size_m = [0.9, 0.8, 0.8]
[[bushes]]
center = [-8.0, -6.0]
size_m = [1.0, 0.8, 0.7]
[[trees]]
center = [9.0, 6.0]
[[pillars]]
center = [0.0, -8.0]
[[rocks]]
center = [-9.0, 6.0]
radius_m = 0.6
"""


@pytest.fixture(scope="session")
def small_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("scenes") / "small.toml"
    path.write_text(SMALL_SCENE)
    return path
