"""Loading a policy runs no code from its folder: weights are plain tensors read with
``weights_only=True`` into a network built from the manifest; SB3's pickled ``data`` is never
read. A hostile file is refused (or ignored) and the code it carries never runs; a good policy
acts exactly as SB3's own loader made it act."""

from __future__ import annotations

import base64
import contextlib
import io
import json
import pickle
import shutil
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import scate_gym  # noqa: F401 - registers the environments
from scate_gym.observations import BevEncoder
from scate_gym.vehicle import load_vehicle
from scate_model.rl.agent import (
    ACTION_SPACE,
    DEFAULT_POLICY_ROOT,
    POLICY_WEIGHTS,
    PolicyMismatchError,
    RLAgent,
    UnsafePolicyError,
    load_policy,
    read_manifest,
    read_policy_weights,
)
from scate_model.rl.artifacts import slim_policy
from scate_model.rl.cli import main as cli_main

SHIPPED = DEFAULT_POLICY_ROOT / "rl_ppo" / "compact_car"
SHIPPED_ZIPS = sorted(DEFAULT_POLICY_ROOT.glob("*/*/policy.zip"))
FACTORY_MARKER: list[Path] = []
"""Where :func:`marker_factory` writes (set by the test that names it in a manifest)."""


class RunsCode:
    """Unpickling this object runs ``exec``: it writes ``ran`` into ``marker``."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def marker_factory(bev, vehicle):
    """An extra-channel factory with a side effect: calling it writes a marker file."""
    FACTORY_MARKER[0].write_text("ran")
    return (lambda obs, info: None), ("x",)


def _with_member(src: Path, dst: Path, name: str, raw: bytes) -> None:
    """Copy the zip ``src`` to ``dst`` with member ``name``'s bytes replaced by ``raw``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            zout.writestr(info, raw if info.filename == name else zin.read(info))


def _serialized(obj: object) -> dict[str, str]:
    """An entry of SB3's ``data`` JSON as ``BaseAlgorithm.save`` writes it."""
    return {
        ":type:": "<class 'object'>",
        ":serialized:": base64.b64encode(pickle.dumps(obj)).decode(),
    }


@pytest.fixture
def good(tmp_path: Path) -> Path:
    """A copy of a shipped policy folder."""
    if not (SHIPPED / "policy.zip").is_file():
        pytest.skip(f"{SHIPPED} is not shipped")
    folder = tmp_path / "good"
    shutil.copytree(SHIPPED, folder)
    return folder


def _observations(space: gym.spaces.Dict, n: int = 6) -> list[dict[str, np.ndarray]]:
    space.seed(7)
    obs = [space.sample() for _ in range(n)]
    obs.append({k: np.zeros(s.shape, s.dtype) for k, s in space.spaces.items()})
    return obs


@pytest.mark.parametrize(
    "path", SHIPPED_ZIPS, ids=lambda p: f"{p.parent.parent.name}/{p.parent.name}"
)
def test_shipped_policy_acts_as_sb3_loaded_it(path: Path) -> None:
    from stable_baselines3 import PPO

    manifest = read_manifest(path.parent)
    names = manifest["obs_layout"]["bev"]["extra_channels"]
    encoder = BevEncoder(
        manifest["config"]["bev"],
        extra_channels=(lambda obs, info: None) if names else None,
        extra_channel_names=names,
    )
    rng_before = torch.get_rng_state()
    ours = load_policy(
        path,
        algo=manifest["algo"],
        config=manifest["config"],
        observation_space=encoder.observation_space,
    )
    assert torch.equal(torch.get_rng_state(), rng_before)  # building it draws no global RNG
    reference = PPO.load(path, device="cpu")  # trusted: the package's own file
    actions = []
    for obs in _observations(encoder.observation_space):
        a, _ = ours.predict(obs, deterministic=True)
        b, _ = reference.predict(obs, deterministic=True)
        np.testing.assert_array_equal(a, b)
        actions.append(a)
    assert np.ptp(np.array(actions), axis=0).max() > 0  # the actions depend on the observation


def test_agent_acts_as_before_on_env_observations(good: Path) -> None:
    from stable_baselines3 import PPO

    agent = RLAgent(good, vehicle=load_vehicle("compact_car"))
    reference = RLAgent.from_model(PPO.load(good / "policy.zip", device="cpu"), agent.encoder)
    env = gym.make("ScaTE-OffRoad-v0", vehicle="compact_car", scene="scenario_1", lidar="tiny")
    try:
        obs, info = env.reset(seed=3)
        assert env.action_space == ACTION_SPACE
        for _ in range(6):
            a, b = agent.act(obs, info), reference.act(obs, info)
            np.testing.assert_array_equal(a, b)
            obs, _, terminated, truncated, info = env.step(a)
            if terminated or truncated:
                break
    finally:
        env.close()


def test_pickled_objects_in_data_are_never_read(good: Path, tmp_path: Path) -> None:
    marker = tmp_path / "ran.txt"
    with zipfile.ZipFile(good / "policy.zip") as archive:
        data = json.loads(archive.read("data"))
    for key in ("policy_class", "policy_kwargs", "observation_space", "action_space"):
        data[key] = _serialized(RunsCode(marker))
    hostile = tmp_path / "hostile"
    shutil.copytree(good, hostile)
    _with_member(good / "policy.zip", hostile / "policy.zip", "data", json.dumps(data).encode())

    from stable_baselines3 import PPO

    with pytest.raises(Exception):  # noqa: B017 - the control: SB3's loader runs the payload
        PPO.load(hostile / "policy.zip", device="cpu")
    assert marker.read_text() == "ran"
    marker.unlink()

    agent = RLAgent(hostile, vehicle=load_vehicle("compact_car"))
    reference = RLAgent(good, vehicle=load_vehicle("compact_car"))
    assert not marker.exists()
    for obs in _observations(agent.encoder.observation_space, 3):
        np.testing.assert_array_equal(
            agent.model.predict(obs, deterministic=True)[0],
            reference.model.predict(obs, deterministic=True)[0],
        )


def _hostile_weights(kind: str, marker: Path) -> bytes:
    buf = io.BytesIO()
    if kind == "torch.save of an object":
        torch.save(RunsCode(marker), buf)
    elif kind == "state_dict with an object":
        torch.save({"log_std": torch.zeros(2), "extra": RunsCode(marker)}, buf)
    else:  # a bare pickle, torch's legacy format
        buf.write(pickle.dumps(RunsCode(marker), protocol=2))
    return buf.getvalue()


@pytest.mark.parametrize(
    "kind", ["torch.save of an object", "state_dict with an object", "bare pickle"]
)
def test_weights_that_need_unpickling_are_refused_and_run_nothing(
    good: Path, tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]
) -> None:
    marker = tmp_path / "ran.txt"
    raw = _hostile_weights(kind, marker)
    with contextlib.suppress(RuntimeError):  # the control: unpickling runs it
        torch.load(io.BytesIO(raw), weights_only=False)
    assert marker.read_text() == "ran"
    marker.unlink()

    hostile = tmp_path / "hostile"
    shutil.copytree(good, hostile)
    _with_member(good / "policy.zip", hostile / "policy.zip", POLICY_WEIGHTS, raw)
    path = hostile / "policy.zip"
    with pytest.raises(UnsafePolicyError, match="not plain tensors") as err:
        RLAgent(hostile, vehicle=load_vehicle("compact_car"))
    assert str(path) in str(err.value) and POLICY_WEIGHTS in str(err.value)
    assert "global builtins.exec" in str(err.value) or "global exec" in str(err.value)
    with pytest.raises(UnsafePolicyError):
        read_policy_weights(path)
    argv = ["eval", "--policy", str(hostile), "--vehicle", "compact_car", "--no-progress"]
    assert cli_main(argv) == 2
    assert str(path) in capsys.readouterr().err
    with pytest.raises(UnsafePolicyError):  # shipping it does not unpickle it either
        slim_policy(hostile)
    assert not marker.exists()


def test_an_optimizer_member_that_needs_unpickling_is_not_slimmed(
    good: Path, tmp_path: Path
) -> None:
    marker = tmp_path / "ran.txt"
    buf = io.BytesIO()
    torch.save(RunsCode(marker), buf)
    path = good / "policy.zip"
    _with_member(SHIPPED / "policy.zip", path, "policy.optimizer.pth", buf.getvalue())
    before = path.read_bytes()
    with pytest.raises(UnsafePolicyError, match=r"policy\.optimizer\.pth"):
        slim_policy(good)
    assert path.read_bytes() == before and not marker.exists()


def test_slimming_a_slim_policy_keeps_its_weights(good: Path) -> None:
    path = good / "policy.zip"
    with zipfile.ZipFile(path) as archive:
        before = {i.filename: archive.read(i) for i in archive.infolist()}
    slim_policy(good)
    with zipfile.ZipFile(path) as archive:
        after = {i.filename: archive.read(i) for i in archive.infolist()}
        optimizer = torch.load(io.BytesIO(after["policy.optimizer.pth"]), weights_only=True)
    assert before.keys() == after.keys()
    assert after[POLICY_WEIGHTS] == before[POLICY_WEIGHTS] and after["data"] == before["data"]
    assert optimizer["state"] == {}


def test_a_manifest_naming_an_unshipped_factory_runs_nothing(good: Path, tmp_path: Path) -> None:
    marker = tmp_path / "factory.txt"
    FACTORY_MARKER[:] = [marker]
    manifest = json.loads((good / "manifest.json").read_text())
    manifest["config"]["extra_channels"] = f"{__name__}:marker_factory"
    (good / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(UnsafePolicyError, match="marker_factory"):
        RLAgent(good)
    assert not marker.exists()
    with pytest.raises(PolicyMismatchError, match=r"extra BEV channels \[\], got \['x'\]"):
        RLAgent(good, trust_factory=True)  # trusted: it runs, and its channels are checked
    assert marker.exists()


def test_weights_of_another_network_or_no_weights_are_refused(good: Path, tmp_path: Path) -> None:
    manifest = json.loads((good / "manifest.json").read_text())
    manifest["config"]["net_arch"] = [64, 64]
    (good / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(PolicyMismatchError, match=r"weights do not fit the ppo network"):
        RLAgent(good)
    (good / "policy.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"policy\.zip is not a policy file"):
        RLAgent(good)
    with zipfile.ZipFile(good / "policy.zip", "w") as archive:
        archive.writestr("data", "{}")
    with pytest.raises(ValueError, match=r"holds no policy\.pth"):
        RLAgent(good)
    buf = io.BytesIO()
    torch.save([torch.zeros(2)], buf)
    _with_member(SHIPPED / "policy.zip", good / "policy.zip", POLICY_WEIGHTS, buf.getvalue())
    with pytest.raises(ValueError, match=r"not a state_dict .*got list"):
        RLAgent(good)
    manifest["algo"] = "dqn"
    (good / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"unknown algo 'dqn'.*\['ppo', 'sac'\]"):
        RLAgent(good)
