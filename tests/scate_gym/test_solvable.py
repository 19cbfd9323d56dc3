"""Solvable seeds: a route exists through a gap wider than the vehicle, not through a narrower
one; the seed list is deterministic and cached."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import scate_gym.solvable as solvable
from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Obstacle, Pose2D, Terrain
from scate_gym.terrain_spec import load_scene
from scate_gym.vehicle import load_vehicle

CAR = load_vehicle("compact_car")


def _wall(gap_m: float) -> Terrain:
    """A flat 20 m x 10 m map with a wall of 0.2 m pillars along x = 0 from edge to edge, but
    for a gap of ``gap_m`` [m] (between the pillars' faces) centred on y = 0."""
    pillars = []
    for y in np.arange(-5.0, 5.01, 0.2):
        if abs(y) - 0.1 < gap_m / 2:
            continue
        pillars.append(
            Obstacle("box", int(SemanticClass.PILLAR), (0.0, float(y), 0.5), (0.1, 0.1, 0.5))
        )
    return Terrain.flat(
        (20.0, 10.0),
        obstacles=tuple(pillars),
        start=Pose2D(-7.0, 0.0),
        goal=Pose2D(7.0, 0.0),
        goal_radius_m=1.0,
    )


def test_clearance_is_half_the_track_plus_half_a_wheel() -> None:
    assert solvable.clearance_m(CAR) == pytest.approx(0.5 * CAR.track_m + 0.5 * CAR.wheel_width_m)


@pytest.mark.parametrize(("gap_m", "expected"), [(1.0, False), (1.6, False), (3.0, True)])
def test_a_wall_gap_passes_the_car_only_when_wider_than_it(gap_m: float, expected: bool) -> None:
    # the car's clearance is 0.85 m each side: a gap of ~2 m between the blocked cells
    assert solvable.route_exists(_wall(gap_m), CAR) is expected


def test_the_clearance_decides_on_a_hand_made_mask() -> None:
    terrain = Terrain.flat((20.0, 10.0), start=Pose2D(-7.0, 0.0), goal=Pose2D(7.0, 0.0))
    ny, nx = terrain.heights_m.shape
    ys = terrain.y_min_m + 0.1 * np.arange(ny)

    def wall(half_gap_m: float) -> np.ndarray:
        blocked = np.zeros((ny, nx), bool)
        blocked[np.abs(ys) > half_gap_m, nx // 2] = True
        return blocked

    c = solvable.clearance_m(CAR)  # 0.85 m: the centre needs a vertex farther than c from both
    assert solvable.route_exists(terrain, CAR, blocked=wall(c + 0.15))
    assert not solvable.route_exists(terrain, CAR, blocked=wall(c - 0.05))
    assert solvable.route_exists(terrain, CAR, blocked=np.zeros((ny, nx), bool))
    with pytest.raises(ValueError, match="shape"):
        solvable.route_exists(terrain, CAR, blocked=np.zeros((3, 3), bool))


def test_the_map_edge_and_a_blocked_start_leave_no_route() -> None:
    terrain = Terrain.flat((20.0, 10.0), start=Pose2D(-9.5, 0.0), goal=Pose2D(7.0, 0.0))
    # the start lies 0.5 m from the map's edge, inside the car's clearance
    assert not solvable.route_exists(terrain, CAR, blocked=np.zeros((101, 201), bool))


def test_drivable_mask_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="bool"):
        solvable.drivable_mask(np.zeros((4, 4)), 0.1, 0.5)
    with pytest.raises(ValueError, match="cell_size_m"):
        solvable.drivable_mask(np.zeros((4, 4), bool), 0.0, 0.5)
    with pytest.raises(ValueError, match="clearance"):
        solvable.drivable_mask(np.zeros((4, 4), bool), 0.1, float("nan"))


_TINY = """
size_m = [20.0, 20.0]
cell_size_m = 0.2
goal_radius_m = 1.5
train_seeds = [0, 100]
test_seeds = [100, 140]
clearance_m = 2.0

[endpoints]
distance_m = [10.0, 12.0]
margin_m = 3.0

[[trail_groups]]
count = 1
connect_endpoints = true
width_m = [3.0, 4.0]

[[bump_groups]]
count = 6

[[tree_groups]]
count = 30

[[rock_groups]]
count = 15
"""


@pytest.fixture
def tiny_scene(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(_TINY)
    return path


def test_solvable_seeds_keep_the_split_order_skip_unsolvable_and_cache(
    tiny_scene: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[int] = []

    def fake(terrain: SimpleNamespace, spec: object) -> bool:
        calls.append(terrain.seed)
        return terrain.seed % 3 != 0  # 102, 105, ... have no route

    monkeypatch.setattr(solvable, "route_exists", fake)
    monkeypatch.setattr(solvable, "generate", lambda spec, seed: SimpleNamespace(seed=seed))
    cache = tmp_path / "cache"
    assert solvable.solvable_seeds(tiny_scene, CAR, "test", 4, cache=cache) == [100, 101, 103, 104]
    assert calls == [100, 101, 102, 103, 104]
    assert len(list(cache.glob("*.json"))) == 1
    calls.clear()
    assert solvable.solvable_seeds(tiny_scene, CAR, "test", 4, cache=cache) == [100, 101, 103, 104]
    assert calls == []  # every answer read from the cache
    assert solvable.solvable_seeds(tiny_scene, CAR, "test", 5, cache=cache)[-1] == 106
    assert calls == [105, 106]
    # another vehicle or an edited scene file is another cache entry
    solvable.solvable_seeds(tiny_scene, load_vehicle("offroad_6x6"), "test", 1, cache=cache)
    # several vehicles: the seeds every one has a route on, each vehicle's answers cached apart
    six = load_vehicle("offroad_6x6")
    monkeypatch.setattr(
        solvable, "route_exists", lambda t, spec: t.seed % 3 != 0 and (spec is CAR or t.seed != 101)
    )
    assert solvable.solvable_seeds(tiny_scene, [CAR, six], "test", 3, cache=cache) == [
        100,
        103,
        104,
    ]
    tiny_scene.write_text(_TINY.replace("count = 30", "count = 31"))
    solvable.solvable_seeds(tiny_scene, CAR, "test", 1, cache=cache)
    assert len(list(cache.glob("*.json"))) == 3


def test_solvable_seeds_say_when_the_split_has_too_few(
    tiny_scene: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(solvable, "route_exists", lambda terrain, spec: terrain.seed == 120)
    monkeypatch.setattr(solvable, "generate", lambda spec, seed: SimpleNamespace(seed=seed))
    with pytest.raises(ValueError, match="only 1 of the 40 test seeds"):
        solvable.solvable_seeds(tiny_scene, CAR, "test", 2, cache=tmp_path / "c")


def test_solvable_seeds_reject_bad_arguments(tiny_scene: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        solvable.solvable_seeds(tiny_scene, CAR, "test", 0, cache=tmp_path)
    with pytest.raises(ValueError, match="unknown seed split"):
        solvable.solvable_seeds(tiny_scene, CAR, "val", 1, cache=tmp_path)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="fixed layout"):
        solvable.solvable_seeds("scenario_1", CAR, "test", 1, cache=tmp_path)


def test_solvable_seeds_are_deterministic_with_real_labels(
    tiny_scene: Path, tmp_path: Path
) -> None:
    first = solvable.solvable_seeds(tiny_scene, CAR, "test", 3, cache=tmp_path / "a")
    second = solvable.solvable_seeds(tiny_scene, CAR, "test", 3, cache=tmp_path / "b")
    assert first == second
    assert all(100 <= s < 140 for s in first) and first == sorted(first)
    spec = load_scene(tiny_scene)
    from scate_gym.terrain import generate

    assert all(solvable.route_exists(generate(spec, s), CAR) for s in first)


@pytest.mark.parametrize("name", ["random_easy", "random_hard"])
def test_the_difficulty_tiers_load_and_generate(name: str) -> None:
    from scate_gym.terrain import generate

    tier, base = load_scene(name), load_scene("random")
    assert tier.layout_seed is None
    (a0, a1), (b0, b1) = tier.train_seeds, tier.test_seeds
    assert a1 <= b0 or b1 <= a0
    # disjoint from every other procedural scene's seeds too: generation draws from the seed
    # alone, so a shared seed would share the base noise and endpoint bearing
    for other in {"random", "random_easy", "random_hard"} - {name}:
        spec = load_scene(other)
        for lo, hi in (spec.train_seeds, spec.test_seeds):
            for x0, x1 in ((a0, a1), (b0, b1)):
                assert x1 <= lo or hi <= x0, f"{name} seeds [{x0}, {x1}) overlap {other}'s"
    terrain = generate(tier, b0)
    assert np.isfinite(terrain.heights_m).all()
    d = np.hypot(terrain.goal.x_m - terrain.start.x_m, terrain.goal.y_m - terrain.start.y_m)
    lo, hi = tier.endpoints.distance_m
    assert lo - 1e-6 <= d <= hi + 1e-6
    easy = name == "random_easy"
    # the tiers differ from `random` the way their names say: routes and obstacle counts
    assert (hi < base.endpoints.distance_m[0]) if easy else (lo >= base.endpoints.distance_m[1])
    count = sum(g.count for g in tier.tree_groups + tier.bush_groups + tier.rock_groups)
    base_count = sum(g.count for g in base.tree_groups + base.bush_groups + base.rock_groups)
    assert count < base_count if easy else count > base_count


def test_scate_bench_solvable_prints_the_seeds(
    tiny_scene: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    from scate_gym.cli.bench import main

    monkeypatch.setattr(solvable, "route_exists", lambda terrain, spec: terrain.seed % 2 == 1)
    monkeypatch.setattr(solvable, "generate", lambda spec, seed: SimpleNamespace(seed=seed))
    argv = ["solvable", str(tiny_scene), "--vehicle", "suv", "-n", "3", "--cache", str(tmp_path)]
    assert main(argv) == 0
    out = capsys.readouterr()
    assert out.out.strip() == "101 103 105" and "seed 100: no route" in out.err
    assert main([*argv[:-2], "--cache", str(tmp_path), "--split", "train", "-n", "0"]) == 2
    assert "n must be an integer >= 1" in capsys.readouterr().err
