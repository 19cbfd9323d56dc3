"""Rerun recording: valid ``.rrd`` files, the entity tree, one transform per step, the agent
debug dict, the wrapper, ``scate-drive --record``, ``scate-view`` and the missing extra."""

from __future__ import annotations

import importlib.util
import math
import re
import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import DependencyNotInstalled

import scate_gym  # noqa: F401 - registers the environments
from scate_gym.cli import drive, view
from scate_gym.recording import (
    INSTALL_HINT,
    EpisodeRecorder,
    RecorderConfig,
    agent_debug,
    require_rerun,
)
from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Obstacle
from scate_gym.vehicle import load_vehicle
from tests.conftest import make_terrain

HAS_RERUN = importlib.util.find_spec("rerun") is not None
needs_rerun = pytest.mark.skipif(not HAS_RERUN, reason='needs pip install "scate-gym[viz]"')

STEPS = 20
"""Control steps of the recorded episode (``time_limit_s`` = 2 s at 10 Hz)."""

FIXED_ENTITIES = (
    "/world",
    "/world/terrain/height",
    "/world/terrain/semantic",
    "/world/terrain/goal",
    "/world/obstacles/ellipsoids",
    "/world/obstacles/cylinders",
    "/world/vehicle",
    "/world/vehicle/chassis",
    "/world/vehicle/wheels",
    "/world/lidar/semantic",
    "/world/lidar/predicted",
    "/world/contacts",
    "/world/costmap",
    "/world/plan/rollouts",
    "/world/plan/chosen",
    "/plots/vehicle/speed_mps",
    "/plots/vehicle/roll_deg",
    "/plots/vehicle/pitch_deg",
    "/plots/wheel_force_n/mean",
    "/plots/wheel_force_n/peak",
    "/plots/reward/total",
    "/plots/reward/progress",
    "/plots/costs/uncertainty",
    "/plots/costs/stabilizing",
    "/plots/action/throttle",
    "/plots/action/steer",
    "/plots/goal/distance_m",
)


def rerun_cli() -> str:
    """The ``rerun`` executable of this environment (next to ``sys.executable``)."""
    beside = Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.is_file() else shutil.which("rerun")
    if found is None:
        pytest.skip("rerun CLI not found next to the interpreter nor on PATH")
    return found


def verify(path: Path) -> None:
    """``rerun rrd verify PATH`` succeeds."""
    res = subprocess.run(
        [rerun_cli(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stdout + res.stderr


_CHUNK_LINE = re.compile(r"with (\d+) rows .* - (/\S*) - data columns: \[(.*)\]")


def printed_chunks(path: Path) -> dict[str, dict[str, int]]:
    """``rerun rrd print PATH`` as ``{entity path: {column: rows}}``."""
    res = subprocess.run(
        [rerun_cli(), "rrd", "print", str(path)], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
    entities: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for line in (res.stdout + res.stderr).splitlines():
        m = _CHUNK_LINE.search(line)
        if m:
            for column in m.group(3).split():
                entities[m.group(2)][column] += int(m.group(1))
    return entities


def column_values(path: Path, entity: str, column: str) -> list[tuple[int | None, Any]]:
    """``(step, value)`` of every row of ``entity`` that has ``column``, read with the SDK."""
    from rerun.chunk import RrdReader

    rows = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if column not in batch.schema.names:
            continue
        steps = (
            batch.column("step").to_pylist()
            if "step" in batch.schema.names
            else [None] * batch.num_rows
        )
        rows += zip(steps, batch.column(column).to_pylist(), strict=True)
    return sorted(rows, key=lambda r: -1 if r[0] is None else r[0])


class DebugAgent:
    """Pure pursuit plus a made-up debug dict with every key the recorder reads."""

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)
        self._debug: dict[str, Any] | None = None

    def reset(self) -> None:
        self._debug = None

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        xy = np.asarray(info["position_m"])[:2]
        rollouts = xy + np.cumsum(self.rng.normal(0.0, 0.3, (40, 12, 2)), axis=1)
        self._debug = {
            "point_scores": self.rng.random(len(obs["points"])),
            "costmap": {
                "values": self.rng.random((16, 20)),
                "origin_m": xy - 4.0,
                "cell_size_m": 0.5,
            },
            "rollouts": rollouts,
            "rollout_costs": self.rng.random(40),
            "plan": rollouts[0],
            "costs": {"uncertainty": 0.2, "stabilizing": 0.1},
        }
        return np.array([0.6, 0.1], dtype=np.float32)

    def debug(self) -> dict[str, Any] | None:
        return self._debug


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 20-step episode (scenario_1, tiny LiDAR) recorded by :class:`RecordEpisode`."""
    if not HAS_RERUN:
        pytest.skip('needs pip install "scate-gym[viz]"')
    from scate_gym.wrappers import RecordEpisode

    out = tmp_path_factory.mktemp("rec")
    agent = DebugAgent()
    base = gym.make("ScaTE-OffRoad-v0", scene="scenario_1", lidar="tiny", time_limit_s=2.0)
    env = RecordEpisode(base, out / "ep{episode}_seed{seed}.rrd", debug_source=agent.debug)
    try:
        obs, info = env.reset(seed=3)
        agent.reset()
        steps = 0
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
            steps += 1
            done = terminated or truncated
        assert steps == STEPS and info["outcome"] == "timeout"
        assert env.paths == [out / "ep0_seed3.rrd"]  # closed on truncation, before close()
    finally:
        env.close()
    return env.paths[0]


@needs_rerun
def test_recorded_episode_passes_rrd_verify(recorded: Path) -> None:
    verify(recorded)
    assert not recorded.with_name(recorded.name + ".partial").exists()


@needs_rerun
def test_recorded_episode_has_the_fixed_entity_tree(recorded: Path) -> None:
    entities = printed_chunks(recorded)
    missing = [e for e in FIXED_ENTITIES if e not in entities]
    assert not missing, f"missing {missing}; got {sorted(entities)}"
    assert "ViewCoordinates:xyz" in entities["/world"]
    assert "Mesh3D:class_ids" in entities["/world/terrain/semantic"]
    assert "Mesh3D:vertex_colors" in entities["/world/terrain/height"]
    assert "Points3D:class_ids" in entities["/world/lidar/semantic"]


@needs_rerun
def test_one_vehicle_transform_per_step(recorded: Path) -> None:
    assert printed_chunks(recorded)["/world/vehicle"]["Transform3D:translation"] == STEPS + 1
    rows = column_values(recorded, "/world/vehicle", "Transform3D:translation")
    assert [step for step, _ in rows] == list(range(STEPS + 1))
    # the vehicle moves: the translations are the logged chassis positions
    first, last = np.asarray(rows[0][1][0]), np.asarray(rows[-1][1][0])
    assert np.linalg.norm(last[:2] - first[:2]) > 0.5


@needs_rerun
def test_agent_debug_is_logged_at_the_step_it_was_made_for(recorded: Path) -> None:
    throttle = column_values(recorded, "/plots/action/throttle", "Scalars:scalars")
    assert [step for step, _ in throttle] == list(range(STEPS))  # no action after the last
    assert throttle[0][1] == [pytest.approx(0.6)]
    rollouts = column_values(recorded, "/world/plan/rollouts", "LineStrips3D:strips")
    assert [step for step, _ in rollouts] == list(range(STEPS))
    assert len(rollouts[0][1]) == 40  # fewer than max_rollouts: all of them


@needs_rerun
def test_recorder_never_touches_the_global_recording(recorded: Path) -> None:
    import rerun as rr

    assert rr.get_global_data_recording() is None
    assert rr.get_thread_local_data_recording() is None


# ---------------------------------------------------------------------- synthetic, no physics
def fake_step(
    vehicle: Any, t: float, n_rays: int = 50, hits: int = 30
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """An ``(obs, info)`` pair shaped like the env's, vehicle at x = t [m]."""
    n = vehicle.num_wheels
    mask = np.zeros(n_rays, np.int8)
    mask[:hits] = 1
    points = np.zeros((n_rays, 3), np.float32)
    points[:hits, 0] = np.linspace(1.0, 10.0, hits)
    obs = {"points": points, "mask": mask, "state": np.zeros(12, np.float32)}
    info = {
        "time_s": t,
        "position_m": np.array([t, 0.0, 1.0]),
        "orientation_xyzw": np.array([0.0, 0.0, math.sin(0.1), math.cos(0.1)]),
        "rpy_rad": np.array([0.01, -0.02, 0.2]),
        "wheel_force_mean_n": np.full(n, vehicle.static_wheel_load_n),
        "wheel_force_peak_n": np.full(n, 1.5 * vehicle.static_wheel_load_n),
        "wheel_contact_point_m": np.zeros((n, 3)),
        "wheel_in_contact": np.array([True] * (n - 1) + [False]),
        "suspension_position_m": np.zeros(n),
        "steer_angle_rad": 0.1,
        "chassis_strike": True,
        "obstacle_collision": False,
        "collision_class": -1,
        "lidar_semantic": np.zeros(n_rays, np.int8),
        "outcome": "running",
        "reward_terms": {"progress": 0.1},
        "speed_mps": 1.0,
        "distance_to_goal_m": 10.0 - t,
    }
    return obs, info


def small_terrain() -> Any:
    obstacles = (
        Obstacle("box", int(SemanticClass.ROCK), (2.0, 2.0, 0.5), (0.5, 0.4, 0.5), 0.3),
        Obstacle("sphere", int(SemanticClass.BUSH), (4.0, -2.0, 0.5), (0.5, 0.5, 0.5)),
        Obstacle("cylinder", int(SemanticClass.TREE), (6.0, 3.0, 1.0), (0.2, 0.2, 2.0)),
    )
    return make_terrain(size_m=(20.0, 10.0), obstacles=obstacles)


@needs_rerun
def test_decimation_clearing_and_ego_frame_fallback(tmp_path: Path) -> None:
    vehicle = load_vehicle("suv")
    cfg = RecorderConfig(lidar_max_points=10, lidar_every_k=2, terrain_cell_m=1.0)
    path = tmp_path / "synthetic.rrd"
    with EpisodeRecorder(path, small_terrain(), vehicle, config=cfg) as rec:
        obs, info = fake_step(vehicle, 0.0)
        rec.log_reset(obs, info)
        for k in range(1, 5):
            costmap = {"values": np.full((3, 4), np.nan), "origin_m": (0, 0), "cell_size_m": 1}
            costmap["values"][:2, :2] = 1.0
            debug = {"costmap": costmap, "point_scores": np.ones(30)} if k == 1 else None
            rec.log_agent(action=np.array([0.5, 0.0]), agent_debug=debug)
            obs, info = fake_step(vehicle, 0.1 * k)
            del info["lidar_semantic"]
            rec.log_step(obs, info, reward=0.1)
    assert rec.steps_logged == 5
    verify(path)
    entities = printed_chunks(path)
    for kind in ("boxes", "ellipsoids", "cylinders"):  # a box, a sphere, a cylinder
        assert f"/world/obstacles/{kind}" in entities
    assert entities["/events"]["TextLog:text"] == 5  # a chassis strike at every step
    lidar = column_values(path, "/world/lidar/semantic", "Points3D:positions")
    assert [step for step, _ in lidar] == [0, 2, 4]  # every 2nd step
    assert all(len(points) == 10 for _, points in lidar)  # 30 hits, every 3rd
    # with no world-frame points in info, ego points are rotated and moved by the pose
    x0, y0, _ = lidar[1][1][0]
    yaw = 0.2
    assert (x0, y0) == pytest.approx((0.2 + math.cos(yaw), math.sin(yaw)), abs=1e-4)
    assert "Clear:is_recursive" in entities["/world/costmap"]  # cleared when the key went
    mesh = column_values(path, "/world/costmap", "Mesh3D:triangle_indices")
    assert len(mesh[0][1]) == 2  # only the one cell whose four vertices are known
    contacts = column_values(path, "/world/contacts", "Points3D:positions")
    assert len(contacts[0][1]) == vehicle.num_wheels - 1  # the wheel in the air is not drawn


@needs_rerun
def test_bad_input_is_rejected(tmp_path: Path) -> None:
    vehicle = load_vehicle("suv")
    with pytest.raises(ValueError, match=r"\.rrd"):
        EpisodeRecorder(tmp_path / "x.txt", small_terrain(), vehicle)
    with pytest.raises(ValueError, match="lidar_every_k"):
        RecorderConfig(lidar_every_k=0)
    with EpisodeRecorder(tmp_path / "bad.rrd", small_terrain(), vehicle) as rec:
        obs, info = fake_step(vehicle, 0.0)
        with pytest.raises(RuntimeError, match="log_reset"):
            rec.log_agent(action=np.zeros(2))
        rec.log_reset(obs, info)
        with pytest.raises(ValueError, match=r"unknown agent_debug key\(s\) \['cost_map'\]"):
            rec.log_agent(agent_debug={"cost_map": {}})
        with pytest.raises(ValueError, match="point_scores"):
            rec.log_agent(agent_debug={"point_scores": np.ones(7)})
        with pytest.raises(ValueError, match="missing keys"):
            rec.log_agent(agent_debug={"costmap": {"values": np.ones((3, 3))}})
        with pytest.raises(ValueError, match=r"\(K, T, 2\|3\)"):
            rec.log_agent(agent_debug={"rollouts": np.ones((3, 2))})
    verify(tmp_path / "bad.rrd")  # what was written before the errors is intact
    with pytest.raises(RuntimeError, match="closed"):
        rec.log_step(obs, info)


@needs_rerun
def test_wrapper_trigger_and_template(tmp_path: Path) -> None:
    from scate_gym.wrappers import RecordEpisode

    base = gym.make("ScaTE-OffRoad-v0", scene="scenario_1", lidar=None, time_limit_s=0.3)
    env = RecordEpisode(base, tmp_path / "run.rrd", episode_trigger=lambda ep: ep % 2 == 0)
    try:
        for seed in range(3):
            env.reset(seed=seed)
            env.step(np.zeros(2, np.float32))  # episodes left unfinished: closed at reset
    finally:
        env.close()
    assert env.paths == [tmp_path / "run_0000.rrd", tmp_path / "run_0002.rrd"]
    for path in env.paths:
        verify(path)
    assert "/world/lidar/semantic" not in printed_chunks(env.paths[0])  # no LiDAR, no points
    with pytest.raises(ValueError, match=r"\.rrd"):
        RecordEpisode(base, tmp_path / "run.mp4")


@needs_rerun
def test_scate_drive_record_writes_a_valid_file(tmp_path: Path, capsys) -> None:
    scene = tmp_path / "small.toml"
    scene.write_text(
        "size_m = [24.0, 10.0]\nstart = [-8.0, 0.0, 0.0]\ngoal = [2.0, 0.0]\n"
        "goal_radius_m = 2.0\nlayout_seed = 0\n[base]\namplitude_m = 0.02\n"
    )
    out = tmp_path / "drive.rrd"
    code = drive.main(["--scene", str(scene), "--lidar", "tiny", "--record", str(out)])
    assert code == 0
    assert f"scate-view {out}" in capsys.readouterr().out
    verify(out)
    entities = printed_chunks(out)
    assert {"/world/vehicle", "/world/lidar/semantic", "/plots/action/throttle"} <= set(entities)
    assert "/world/costmap" not in entities  # pure pursuit has no debug output
    assert drive.main(["--lidar", "none", "--record", str(tmp_path / "x.txt")]) == 2
    assert "needs a .rrd path" in capsys.readouterr().err


def test_scate_view_says_how_to_open_without_a_display(tmp_path: Path, monkeypatch, capsys):
    path = tmp_path / "ep.rrd"
    path.write_bytes(b"")
    monkeypatch.setattr(view, "can_show_window", lambda: False)
    monkeypatch.setattr(view, "find_rerun", lambda: "/nonexistent/rerun")
    monkeypatch.setattr(subprocess, "call", lambda *a, **k: pytest.fail("spawned a viewer"))
    assert view.main([str(path)]) == 1
    printed = capsys.readouterr().out
    assert "no display" in printed and "rerun ep.rrd" in printed and "app.rerun.io" in printed
    assert view.main([str(tmp_path / "missing.rrd")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_scate_view_spawns_the_viewer_where_it_can(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "ep.rrd"
    path.write_bytes(b"")
    calls: list[list[str]] = []
    monkeypatch.setattr(view, "can_show_window", lambda: True)
    monkeypatch.setattr(view, "find_rerun", lambda: "/opt/rerun")
    monkeypatch.setattr(subprocess, "call", lambda cmd: calls.append(cmd) or 0)
    assert view.main([str(path)]) == 0
    assert view.main(["--web", str(path)]) == 0
    assert calls[0] == ["/opt/rerun", str(path)]
    assert calls[1][:2] == ["/opt/rerun", "--web-viewer"]


# ---------------------------------------------------------------------- without rerun-sdk
@pytest.fixture
def no_rerun(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``import rerun`` fail as if rerun-sdk were not installed."""
    for name in list(sys.modules):
        if name == "rerun" or name.startswith("rerun."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "rerun", None)


def test_missing_rerun_fails_with_the_install_line(no_rerun, tmp_path: Path, capsys) -> None:
    with pytest.raises(DependencyNotInstalled, match=re.escape(INSTALL_HINT)):
        require_rerun()
    with pytest.raises(DependencyNotInstalled, match=re.escape(INSTALL_HINT)):
        EpisodeRecorder(tmp_path / "x.rrd", small_terrain(), load_vehicle("suv"))
    from scate_gym.wrappers import RecordEpisode

    with pytest.raises(DependencyNotInstalled, match=re.escape(INSTALL_HINT)):
        RecordEpisode(gym.make("ScaTE-OffRoad-v0", scene="scenario_1", lidar=None), "x.rrd")
    out = tmp_path / "never.rrd"
    assert drive.main(["--lidar", "none", "--record", str(out)]) == 2
    assert INSTALL_HINT in capsys.readouterr().err
    assert not out.exists()


def test_package_imports_without_rerun() -> None:
    code = (
        "import sys; sys.modules['rerun'] = None\n"
        "import scate_gym, scate_gym.recording, scate_gym.wrappers, scate_gym.cli.drive\n"
        "import scate_gym.cli.view\n"
        "assert 'rerun.blueprint' not in sys.modules\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_agent_debug_reads_the_debug_method() -> None:
    assert agent_debug(object()) is None
    assert agent_debug(DebugAgent()) is None
    agent = DebugAgent()
    agent.act({"points": np.zeros((4, 3))}, {"position_m": np.zeros(3)})  # fills the debug dict
    assert set(agent_debug(agent) or {}) == {
        "point_scores",
        "costmap",
        "rollouts",
        "rollout_costs",
        "plan",
        "costs",
    }
