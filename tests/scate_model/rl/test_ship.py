"""``scate-rl ship``: a finished run becomes a shipped policy folder; anything else is refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from scate_gym.vehicle import load_vehicle
from scate_model.rl.agent import DEFAULT_POLICY_ROOT, RLAgent
from scate_model.rl.cli import SHIPPED_FILES, main

SHIPPED = DEFAULT_POLICY_ROOT / "rl_ppo" / "compact_car"


@pytest.fixture
def run(tmp_path: Path) -> Path:
    """A finished run folder: a shipped policy's files plus a resumable checkpoint."""
    if not (SHIPPED / "policy.zip").is_file():
        pytest.skip(f"{SHIPPED} is not shipped")
    run = tmp_path / "run"
    shutil.copytree(SHIPPED, run)
    (run / "checkpoints").mkdir()
    (run / "checkpoints" / "last.zip").write_bytes(b"resumable state")
    return run


def test_ship_copies_a_finished_run_and_it_loads(run: Path, tmp_path: Path, capsys) -> None:
    root = tmp_path / "policies"
    (root / "mine" / "compact_car").mkdir(parents=True)
    (root / "mine" / "compact_car" / "stale.txt").write_text("from an older ship")
    assert main(["ship", str(run), "--method", "mine", "--root", str(root)]) == 0
    dest = root / "mine" / "compact_car"
    assert f"shipped {dest}" in capsys.readouterr().out
    present = {p.name for p in dest.iterdir()}
    assert present == {n for n in SHIPPED_FILES if (run / n).is_file()}  # no checkpoints/, stale
    assert json.loads((dest / "manifest.json").read_text()) == json.loads(
        (run / "manifest.json").read_text()
    )
    assert not any(p.name.startswith(".") for p in (root / "mine").iterdir())  # no staging left
    agent = RLAgent.for_vehicle(load_vehicle("compact_car"), method="mine", policy_root=root)
    assert agent.manifest["vehicle"]["name"] == "compact_car"


def test_ship_refuses_an_unfinished_run_and_a_bad_name(
    run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "policies"
    assert main(["ship", str(run), "--method", "a/b", "--root", str(root)]) == 2
    assert "plain policy name" in capsys.readouterr().err
    manifest = json.loads((run / "manifest.json").read_text())
    (run / "manifest.json").write_text(json.dumps({**manifest, "status": "running"}))
    assert main(["ship", str(run), "--method", "mine", "--root", str(root)]) == 2
    assert "not a finished run" in capsys.readouterr().err
    assert main(["ship", str(tmp_path / "nowhere"), "--method", "mine", "--root", str(root)]) == 2
    assert not (root / "mine" / "compact_car").exists()


def test_train_config_takes_a_shipped_name(monkeypatch, tmp_path: Path, capsys) -> None:
    import scate_model.rl.train as rl_train

    seen = {}

    def fake_train(config, **kwargs):
        seen["config"] = config
        return tmp_path / "policy.zip"

    monkeypatch.setattr(rl_train, "train", fake_train)
    argv = ["train", "--vehicle", "suv", "--out", str(tmp_path / "x")]
    assert main([*argv, "--config", "rl_ppo_scate"]) == 0
    assert seen["config"].steps == 15000 and seen["config"].extra_channels.endswith("channels")
    assert main([*argv, "--config", "rl_ppo_typo"]) == 2
    assert "['rl_ppo', 'rl_ppo_1m', 'rl_ppo_scate', 'rl_ppo_scate_1m']" in capsys.readouterr().err
    assert main([*argv, "--config", "rl_ppo_1m"]) == 0
    fast = seen["config"]
    assert (fast.steps, fast.terrain_pool, fast.bev.scan_every) == (1_000_000, 3, 5)
