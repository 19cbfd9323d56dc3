"""Safe positives: contacts around a chassis strike or a stall do not become positives."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scate_gym.collect.dataset import SCHEMA_VERSION, DatasetError, save_run, write_manifest
from scate_gym.collect.labelling import unsafe_steps, wheel_tracks
from scate_gym.collect.mapping import VoxelMap
from scate_gym.collect.pipeline import CollectConfig, _check_folder, build_tiles, labelling_rule
from scate_gym.collect.runner import RunRecord
from scate_gym.vehicle import load_vehicle

HZ = 10


def straight_run(steps: int = 60, strike: tuple[int, ...] = (), segment_at: int | None = None):
    """One wheel driving along +x at 1 m/s (0.1 m per step), on the ground at y = z = 0."""
    x = 0.1 * np.arange(steps)
    xyz = np.column_stack([x, np.zeros(steps), np.zeros(steps)])[:, None, :]
    hit = np.zeros(steps, bool)
    hit[list(strike)] = True
    seg = np.zeros(steps, np.int32)
    if segment_at is not None:
        seg[segment_at:] = 1
    pts = np.column_stack([np.arange(-1.0, 8.0, 0.1), np.zeros(90), np.zeros(90)])
    return RunRecord(
        voxels=VoxelMap.from_points(pts, np.zeros(90, np.int8), 0.1),
        contact_xyz=xyz,
        in_contact=np.ones((steps, 1), bool),
        force_mean_n=np.full((steps, 1), 3000.0),
        force_peak_n=np.full((steps, 1), 4000.0),
        imu_peak_z_mps2=np.full(steps, 1.0),
        speed_mps=np.full(steps, 1.0),
        heading_rad=np.zeros(steps),
        chassis_strike=hit,
        segment=seg,
        events=[],
        sim_time_s=steps / HZ,
    )


def test_contacts_within_the_window_of_a_strike_are_dropped_others_kept() -> None:
    run = straight_run(strike=(30,))
    mask = unsafe_steps(run, HZ, window_s=1.0)
    np.testing.assert_array_equal(np.flatnonzero(mask), np.arange(20, 41))
    (track,) = wheel_tracks([run], spacing_m=0.05, unsafe=[mask])
    x = track.xyz[:, 0]
    assert not ((x > 1.95) & (x < 4.05)).any(), "no sample inside the unsafe interval"
    kept_steps = np.round(x[np.isclose(x * 10, np.round(x * 10))] * 10).astype(int)
    assert set(range(0, 20)) | set(range(41, 60)) <= set(kept_steps.tolist())
    # Switched off (no mask): every contact stays.
    (full,) = wheel_tracks([run], spacing_m=0.05)
    assert full.xyz[:, 0].min() == 0.0 and ((full.xyz[:, 0] > 2.0) & (full.xyz[:, 0] < 4.0)).any()


def test_window_zero_drops_only_the_strike_steps_and_no_track_bridges_them() -> None:
    run = straight_run(strike=(10, 11, 40))
    mask = unsafe_steps(run, HZ, window_s=0.0)
    np.testing.assert_array_equal(mask, run.chassis_strike)
    (track,) = wheel_tracks([run], spacing_m=0.05, unsafe=[mask])
    x = track.xyz[:, 0]
    assert not ((x > 0.95) & (x < 1.15)).any() and not ((x > 3.95) & (x < 4.05)).any()
    assert np.isclose(x, 0.9).any() and np.isclose(x, 1.2).any()


def test_the_window_stops_at_an_episode_restart() -> None:
    run = straight_run(strike=(28,), segment_at=30)
    mask = unsafe_steps(run, HZ, window_s=1.0)
    np.testing.assert_array_equal(np.flatnonzero(mask), np.arange(18, 30))


def test_a_long_stall_is_unsafe_a_short_one_or_coasting_is_not() -> None:
    run = straight_run(steps=100)
    run.speed_mps[10:40] = 0.1  # 3 s slow under throttle: a stall
    run.speed_mps[60:75] = 0.1  # 1.5 s slow: too short
    run.speed_mps[80:100] = 0.0  # slow, but no throttle
    throttle = np.full(100, 0.8)
    throttle[80:] = 0.0
    mask = unsafe_steps(run, HZ, window_s=0.5, throttle=throttle)
    np.testing.assert_array_equal(np.flatnonzero(mask), np.arange(5, 45))
    assert not unsafe_steps(run, HZ, window_s=0.5).any(), "without throttle: strikes only"


def test_bad_arguments_are_named() -> None:
    run = straight_run()
    with pytest.raises(ValueError, match="unsafe window"):
        unsafe_steps(run, HZ, window_s=-0.1)
    with pytest.raises(ValueError, match="control_hz"):
        unsafe_steps(run, 0, window_s=1.0)
    with pytest.raises(ValueError, match="throttle"):
        unsafe_steps(run, HZ, window_s=1.0, throttle=np.full(5, 0.5))
    with pytest.raises(ValueError, match="one mask per run"):
        wheel_tracks([run], 0.05, unsafe=[])
    with pytest.raises(ValueError, match="unsafe mask 0"):
        wheel_tracks([run], 0.05, unsafe=[np.zeros(3, bool)])
    with pytest.raises(ValueError, match="unsafe_window_s"):
        CollectConfig(vehicle="suv", scene="train", unsafe_window_s=11.0)
    with pytest.raises(ValueError, match="safe_positives"):
        CollectConfig(vehicle="suv", scene="train", safe_positives=1)  # type: ignore[arg-type]


def _old_dataset(folder: Path) -> None:
    """A manifest as written before the rule existed: no labelling fields in its config."""
    config = CollectConfig(vehicle="suv", scene="train").as_json()
    del config["safe_positives"], config["unsafe_window_s"]
    folder.mkdir()
    write_manifest(folder, {"schema_version": SCHEMA_VERSION, "config": config, "runs": {}})


def test_an_old_dataset_reads_as_rule_off_and_resumes_only_with_it_off(tmp_path: Path) -> None:
    folder = tmp_path / "old"
    _old_dataset(folder)
    on = CollectConfig(vehicle="suv", scene="train")
    off = CollectConfig(vehicle="suv", scene="train", safe_positives=False)
    manifest = _check_folder(folder, off)
    assert manifest is not None
    assert labelling_rule(manifest) == {"safe_positives": False, "unsafe_window_s": None}
    with pytest.raises(DatasetError, match="never mixes labelling rules"):
        _check_folder(folder, on)
    assert labelling_rule({"config": on.as_json()}) == {
        "safe_positives": True,
        "unsafe_window_s": 1.0,
    }
    with pytest.raises(DatasetError, match="unsafe_window_s"):
        _check_folder(folder, CollectConfig(vehicle="suv", scene="train", unsafe_window_s=2.0))


def test_build_tiles_leaves_struck_ground_unlabeled(tmp_path: Path) -> None:
    run = straight_run(strike=(30,))
    (tmp_path / "runs").mkdir()
    sha = save_run(tmp_path / "runs" / "run_00000.npz", run)
    manifest = {"runs": {"run_00000.npz": {"sha256": sha}}}
    vehicle = load_vehicle("suv")
    counts = {}
    for safe in (True, False):
        config = CollectConfig(vehicle="suv", scene="train", safe_positives=safe)
        counts[safe] = build_tiles(tmp_path, config, vehicle, manifest)["counts"]["positives"]
    # Map points every 0.1 m from -1 to 8 m; the track covers 0 to 5.9 m, the unsafe part 2-4 m.
    assert counts[False] > counts[True] > 0
    assert counts[False] - counts[True] >= 19


def test_the_cli_passes_the_labelling_rule(monkeypatch, tmp_path) -> None:
    from scate_gym.cli import collect as cli

    seen = {}

    def fake_collect(config, out, **kwargs):
        seen["config"] = config
        counts = {"points": 1, "positives": 0, "sim_time_s": 0.0, "events": []}
        return {"counts": counts, "scene": {}, "tiles": []}

    monkeypatch.setattr(cli, "collect", fake_collect)
    base = ["--vehicle", "suv", "--scene", "train", "--quiet"]
    cli.main([*base, "--out", str(tmp_path / "a"), "--no-safe-positives"])
    assert seen["config"].safe_positives is False
    cli.main([*base, "--out", str(tmp_path / "b"), "--unsafe-window-s", "0.5"])
    assert seen["config"].safe_positives is True and seen["config"].unsafe_window_s == 0.5
    assert cli.main([*base, "--out", str(tmp_path / "c"), "--unsafe-window-s", "-1"]) == 2
