"""Shipped-checkpoint paths and ``scate-drive --policy`` with a learned model."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

import scate_model
from scate_gym.cli import drive
from scate_model.learn import shipped
from scate_model.learn.checkpoint import save_checkpoint
from scate_model.learn.config import METHODS
from scate_model.learn.data import TrainingData
from scate_model.learn.train import train
from scate_model.nav.costs import POLICIES
from tests.scate_gym.test_cli import FAST_SMPPI, SMALL_SCENE
from tests.scate_model.conftest import tiny_config

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def suv_checkpoint(synthetic_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-step ``scate`` model of the SUV (the synthetic dataset's vehicle)."""
    ckpt = train(
        tiny_config(steps=2),
        TrainingData(synthetic_dataset),
        generator=torch.Generator().manual_seed(0),
        progress=False,
    )
    path = tmp_path_factory.mktemp("ckpt") / "suv_scate.pt"
    save_checkpoint(path, ckpt)
    return path


@pytest.fixture
def small_scene(tmp_path: Path) -> Path:
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    return scene


def test_shipped_paths_are_package_data() -> None:
    root = Path(scate_model.__file__).resolve().parent
    assert shipped.checkpoints_dir() == root / "checkpoints"
    assert shipped.default_checkpoint("suv") == root / "checkpoints" / "suv" / "scate.pt"
    assert shipped.default_checkpoint("offroad_6x6", "nnpu").name == "nnpu.pt"
    assert shipped.METHODS == METHODS
    assert set(drive.LEARNED_POLICIES) == set(POLICIES) | {"scate_nav"}
    with pytest.raises(ValueError, match="unknown method 'svm'"):
        shipped.default_checkpoint("suv", "svm")
    with pytest.raises(ValueError, match="vehicle name"):
        shipped.default_checkpoint("vehicles/suv.toml")


def test_require_checkpoint_names_the_path_and_the_command(tmp_path: Path) -> None:
    missing = tmp_path / "none.pt"
    with pytest.raises(FileNotFoundError) as exc:
        shipped.require_checkpoint("suv", "svdd", missing)
    message = str(exc.value)
    assert str(missing) in message
    assert f"scate-train --data data/train/suv --method svdd --out {missing}" in message
    missing.write_bytes(b"")
    assert shipped.require_checkpoint("suv", "svdd", missing) == missing


def test_drive_missing_checkpoint_exits_2_before_the_episode(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    monkeypatch.setattr(shipped, "checkpoints_dir", lambda: tmp_path / "shipped")
    made: list[object] = []
    monkeypatch.setattr(drive.gym, "make", lambda *a, **k: made.append(a))
    assert drive.main(["--vehicle", "compact_car", "--policy", "scate"]) == 2
    err = capsys.readouterr().err
    default = tmp_path / "shipped" / "compact_car" / "scate.pt"
    assert f"no checkpoint at {default}" in err and "scate-train" in err
    other = tmp_path / "other.pt"
    assert drive.main(["--policy", "no_regression", "--checkpoint", str(other)]) == 2
    assert f"no checkpoint at {other}" in capsys.readouterr().err
    assert made == []  # no env was built


def test_drive_checkpoint_of_another_vehicle_is_refused(suv_checkpoint: Path, capsys) -> None:
    argv = ["--vehicle", "compact_car", "--policy", "scate", "--checkpoint", str(suv_checkpoint)]
    assert drive.main(argv) == 2
    err = capsys.readouterr().err
    assert "trained for vehicle 'suv', not 'compact_car'" in err


def test_drive_scate_policy_with_the_default_checkpoint(
    suv_checkpoint: Path,
    small_scene: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys,
) -> None:
    shipped_dir = tmp_path / "shipped"
    (shipped_dir / "suv").mkdir(parents=True)
    (shipped_dir / "suv" / "scate.pt").write_bytes(suv_checkpoint.read_bytes())
    monkeypatch.setattr(shipped, "checkpoints_dir", lambda: shipped_dir)
    png, out = tmp_path / "scate.png", tmp_path / "m.json"
    argv = ["--vehicle", "suv", "--scene", str(small_scene), "--lidar", "vlp16"]
    argv += ["--policy", "scate", *FAST_SMPPI, "--png", str(png), "--json", str(out)]
    assert drive.main(argv) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    metrics = json.loads(out.read_text())
    assert metrics["steps"] == 3 and 0.0 <= metrics["bump_fraction"] <= 1.0
    printed = capsys.readouterr().out
    assert f"policy=scate checkpoint={shipped_dir / 'suv' / 'scate.pt'}" in printed
    from scate_model.learn.predictor import Predictor

    quantile = Predictor.from_checkpoint(suv_checkpoint).positive_score_quantile(0.01)
    assert f"threshold={quantile:.3f}" in printed  # the default: the own 1 % contact score
    assert drive.main([*argv, "--contact-share", "none"]) == 0
    assert "threshold=0.500" in capsys.readouterr().out  # the paper's


def test_wheel_force_gives_the_same_rows_in_any_wheel_order() -> None:
    """The controller's wheel-major batch takes a sliced fast path; any other order the
    masked one: the same row gets the same numbers either way (to float rounding: vectorised
    kernels treat a batch's tail elements apart)."""
    import torch

    from scate_model.learn.predictor import Predictor
    from scate_model.learn.shipped import default_checkpoint

    predictor = Predictor.from_checkpoint(default_checkpoint("suv"))
    gen = torch.Generator().manual_seed(0)
    n = 300
    feats = torch.randn(4 * n, predictor.feature_dim, generator=gen)
    speed = 5.0 * torch.rand(4 * n, generator=gen)
    heading = 6.0 * torch.rand(4 * n, generator=gen)
    wheel = torch.arange(4).repeat_interleave(n)
    perm = torch.randperm(4 * n, generator=gen)
    mean, std = predictor.wheel_force(feats, speed, heading, wheel)
    mean_p, std_p = predictor.wheel_force(feats[perm], speed[perm], heading[perm], wheel[perm])
    torch.testing.assert_close((mean[perm], std[perm]), (mean_p, std_p), rtol=1e-6, atol=1e-3)
    assert mean.std() > 0  # the rows differ: the head sees features, speed and wheel
    one = predictor.wheel_force(feats[:1], speed[:1], heading[:1], wheel[:1])
    torch.testing.assert_close(one[0], mean[:1], rtol=1e-6, atol=1e-3)


def test_wheel_force_cells_equals_wheel_force_on_gathered_features() -> None:
    """The factored head (feature half once per cell) gives ``wheel_force(cells[rows])`` for
    every wheel, in wheel-major blocks and in any other order."""
    import torch

    from scate_model.learn.predictor import Predictor
    from scate_model.learn.shipped import default_checkpoint

    predictor = Predictor.from_checkpoint(default_checkpoint("offroad_6x6"))
    gen = torch.Generator().manual_seed(1)
    cells = torch.randn(50, predictor.feature_dim, generator=gen)
    n = 6 * 200
    rows = torch.randint(0, 50, (n,), generator=gen)
    speed = 5.0 * torch.rand(n, generator=gen)
    heading = 6.0 * torch.rand(n, generator=gen)
    wheel = torch.arange(6).repeat_interleave(200)
    perm = torch.randperm(n, generator=gen)
    for order in (torch.arange(n), perm):
        args = (speed[order], heading[order], wheel[order])
        ref = predictor.wheel_force(cells[rows[order]], *args)
        got = predictor.wheel_force_cells(cells, rows[order], *args)
        torch.testing.assert_close(got, ref, atol=1e-3 * predictor.static_wheel_load_n, rtol=1e-5)
    assert ref[0].std() > 0
    predictor.net.train()
    with pytest.raises(RuntimeError, match="eval"):
        predictor.net.regress_cells(cells, rows[:4], torch.zeros(4, 3), 0)
