"""Small scene files for collection tests (imported by tests of both packages)."""

from __future__ import annotations

from pathlib import Path

SMALL_RANDOM_SCENE = """
# 30 m x 30 m procedural scene: every seed another layout. train [0, 100) (val: [90, 100)),
# test [100, 110).
size_m = [30.0, 30.0]
cell_size_m = 0.1
train_seeds = [0, 100]
test_seeds = [100, 110]
clearance_m = 3.0
[endpoints]
distance_m = [14.0, 18.0]
margin_m = 4.0
[base]
amplitude_m = 0.05
wavelengths_m = [10.0]
[[bump_groups]]
count = 4
[[pothole_groups]]
count = 2
[[bush_groups]]
count = 3
[[tree_groups]]
count = 3
[[rock_groups]]
count = 2
"""


def write_small_random_scene(folder: Path) -> Path:
    """Write :data:`SMALL_RANDOM_SCENE` as ``folder/small_random.toml``; returns its path."""
    path = Path(folder) / "small_random.toml"
    path.write_text(SMALL_RANDOM_SCENE)
    return path
