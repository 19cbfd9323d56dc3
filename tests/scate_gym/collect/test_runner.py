"""One collection run: the stranding reset (``RunConfig.strand_reset_s``)."""

from __future__ import annotations

import numpy as np
import pytest

from scate_gym.collect.pipeline import CollectConfig
from scate_gym.collect.runner import STALL_SPEED_MPS, RunConfig, collect_run
from scate_gym.lidar import LIDAR_PRESETS
from scate_gym.terrain import generate
from scate_gym.terrain_spec import load_scene
from scate_gym.vehicle import load_vehicle


@pytest.mark.parametrize("bad", [0.0, -1.0, True, "5"])
def test_strand_reset_must_be_positive_seconds_or_none(bad: object) -> None:
    with pytest.raises(ValueError, match="strand_reset_s must be a number > 0"):
        RunConfig(strand_reset_s=bad)  # type: ignore[arg-type]


def test_strand_reset_is_in_the_manifest_config_only_when_on() -> None:
    on = CollectConfig(vehicle="compact_car", scene="train").as_json()
    assert on["run"]["strand_reset_s"] == 5.0
    off = CollectConfig(
        vehicle="compact_car", scene="train", run=RunConfig(strand_reset_s=None)
    ).as_json()
    # a dataset from before the rule has no such key and so reads as "off"
    assert "strand_reset_s" not in off["run"]


def _longest_stranded_s(strike: np.ndarray, speed: np.ndarray, dt: float) -> float:
    longest = run = 0
    for stuck in strike & (np.abs(speed) < STALL_SPEED_MPS):
        run = run + 1 if stuck else 0
        longest = max(longest, run)
    return longest * dt


@pytest.mark.slow
def test_a_high_centred_vehicle_is_put_down_elsewhere() -> None:
    # Run 3 of a compact-car collection of the `train` scene (seed 0) high-centres the car on a
    # bump within its first 10 s; without the reset it sits there for the rest of the run.
    terrain = generate(load_scene("train"), 0)
    car = load_vehicle("compact_car")
    records = {
        limit: collect_run(
            terrain,
            car,
            LIDAR_PRESETS["tiny"],
            RunConfig(duration_s=16.0, strand_reset_s=limit),
            np.random.SeedSequence([0, 3]),
            start_at_scene_start=False,
        )
        for limit in (None, 2.0)
    }
    off, on = records[None], records[2.0]
    dt = 0.1
    assert _longest_stranded_s(off.chassis_strike, off.speed_mps, dt) >= 4.0, (
        "precondition: this run no longer strands the car; pick another run seed"
    )
    assert "stranded" not in off.events
    assert "stranded" in on.events
    assert int(on.segment.max()) >= 1
    # never stranded for longer than the limit, within each segment
    for seg in np.unique(on.segment):
        sel = on.segment == seg
        assert _longest_stranded_s(on.chassis_strike[sel], on.speed_mps[sel], dt) <= 2.0 + 1e-9
    # the steps up to the first reset are those of the run without it
    first = int(np.argmax(on.segment >= 1))
    np.testing.assert_array_equal(on.chassis_strike[:first], off.chassis_strike[:first])
