"""The files of an RL run folder (layout in :mod:`scate_model.rl.train`): the manifest, the
training and evaluation CSVs, the learning-curve PNG and the policy files.

Every file is written atomically (:func:`scate_gym.io.atomic_write`: temp file + rename).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import pickle
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from scate_gym.io import atomic_write, atomic_write_json, atomic_write_text
from scate_gym.lidar import make_lidar_config
from scate_gym.lock import folder_entries
from scate_gym.observations import BevEncoder, layout_diff
from scate_gym.provenance import package_versions
from scate_gym.vehicle import load_vehicle
from scate_model.rl.agent import (
    MANIFEST,
    POLICY_FILE,
    POLICY_WEIGHTS,
    UnsafePolicyError,
    read_manifest,
    read_policy_weights,
    vehicle_record,
)
from scate_model.rl.config import ENV_ID, RESUMABLE_KEYS, TrainConfig
from scate_model.rl.envs import env_kwargs, make_encoder

__all__ = [
    "EVAL_CSV",
    "MANIFEST_SCHEMA",
    "TRAIN_CSV",
    "RunCsv",
    "check_resume",
    "new_manifest",
    "plot_learning_curve",
    "save_inference_policy",
    "save_policy",
    "slim_policy",
]

MANIFEST_SCHEMA = 1
"""Version of the manifest's layout."""
VERSIONED_PACKAGES = ("stable-baselines3", "torch", "gymnasium", "numpy", "pybullet", "numba")
"""Distributions whose versions the manifest records (beside scate_gym and Python)."""


class RunCsv:
    """An append-only CSV with a fixed header, truncatable to rows up to a timestep."""

    def __init__(self, path: Path, header: Sequence[str]) -> None:
        self.path = path
        self.header = list(header)

    def rows(self) -> list[dict[str, str]]:
        """All rows (empty without a file)."""
        if not self.path.is_file():
            return []
        with open(self.path, newline="") as fh:
            return list(csv.DictReader(fh))

    def truncate(self, max_timesteps: int) -> None:
        """Keep only rows with ``timesteps <= max_timesteps`` (atomically rewritten)."""
        kept = [r for r in self.rows() if int(r["timesteps"]) <= max_timesteps]
        buf = io.StringIO()
        writer = csv.DictWriter(buf, self.header)
        writer.writeheader()
        writer.writerows(kept)
        atomic_write_text(self.path, buf.getvalue(), fsync=False)

    def append(self, rows: Sequence[dict[str, Any]]) -> None:
        """Append ``rows`` (the header first if there is no file yet)."""
        if not self.path.is_file():
            self.truncate(-1)
        with open(self.path, "a", newline="") as fh:
            csv.DictWriter(fh, self.header).writerows(rows)
            fh.flush()


TRAIN_CSV = ("timesteps", "env", "scene", "episode_return", "episode_steps", "outcome", "wall_s")
EVAL_CSV = (
    "timesteps",
    "scene",
    "episodes",
    "success_rate",
    "rollover_rate",
    "collision_rate",
    "mean_return",
    "mean_steps",
    "wall_s",
)


def plot_learning_curve(folder: Path, title: str = "") -> Path:
    """``learning_curve.png`` from ``train.csv`` and ``eval.csv`` (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train_rows = RunCsv(folder / "train.csv", TRAIN_CSV).rows()
    eval_rows = RunCsv(folder / "eval.csv", EVAL_CSV).rows()
    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    if train_rows:
        t = np.array([int(r["timesteps"]) for r in train_rows])
        ret = np.array([float(r["episode_return"]) for r in train_rows])
        window = max(1, min(50, len(ret) // 5))
        smooth = np.convolve(ret, np.ones(window) / window, mode="valid")
        ax0.plot(t, ret, ".", alpha=0.25, ms=3, label="episode")
        ax0.plot(t[window - 1 :], smooth, label=f"mean of {window}")
        ax0.legend(loc="best")
    ax0.set_ylabel("training episode return")
    if title:
        ax0.set_title(title, fontsize=10)
    by_scene: dict[str, list[dict[str, str]]] = {}
    for r in eval_rows:
        by_scene.setdefault(r["scene"], []).append(r)
    for scene, rows in by_scene.items():
        t = [int(r["timesteps"]) for r in rows]
        for key, style in (
            ("success_rate", "-o"),
            ("rollover_rate", "--x"),
            ("collision_rate", ":s"),
        ):
            ax1.plot(t, [float(r[key]) for r in rows], style, ms=4, label=f"{scene} {key[:-5]}")
    if by_scene:
        ax1.legend(loc="best", fontsize=7)
    ax1.set_ylim(-0.05, 1.05)
    ax1.set_ylabel("held-out rate")
    ax1.set_xlabel("env steps")
    fig.tight_layout()
    path = folder / "learning_curve.png"
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)
    return path


def new_manifest(config: TrainConfig, seed: int, encoder: BevEncoder) -> dict[str, Any]:
    """The manifest of a run that starts now: status ``"running"``, no checkpoint yet."""
    vehicle = load_vehicle(config.vehicle)
    n = config.num_envs
    return {
        "schema": MANIFEST_SCHEMA,
        "kind": "scate-rl policy",
        "algo": config.algo,
        "status": "running",
        "seed": seed,
        "config": config.as_dict(),
        "vehicle": vehicle_record(vehicle),
        "obs_layout": encoder.layout(),
        "lidar": dataclasses.asdict(make_lidar_config(config.lidar)),
        "env": {
            "id": ENV_ID,
            "train_kwargs": {
                scene: env_kwargs(config, scene, "train", jitter=True) for scene in config.scenes
            },
            "train_reset_seeds": {
                f"env{i}": {"scene": config.scenes[i % len(config.scenes)], "first_seed": seed + i}
                for i in range(n)
            },
            "eval_reset_seeds": [config.eval_seed + k for k in range(config.eval_episodes)],
            "eval_split": "test",
        },
        "versions": package_versions(VERSIONED_PACKAGES),
        "timesteps": 0,
        "checkpoint": None,
        "wall_s": 0.0,
    }


def _optimizers(model: Any) -> list[Any]:
    """The torch optimizers an SB3 model saves (PPO: ``policy.optimizer``; SAC: actor, critic
    and entropy-coefficient optimizers)."""
    import torch
    from stable_baselines3.common.save_util import recursive_getattr

    names = model._get_torch_save_params()[0]
    found = [recursive_getattr(model, name) for name in names]
    return [o for o in found if isinstance(o, torch.optim.Optimizer)]


def save_inference_policy(model: Any, path: str | Path) -> None:
    """``model.save(path)`` without the optimizers' moment estimates (Adam's ``exp_avg`` and
    ``exp_avg_sq``, two thirds of a PPO file): what acting needs, a third of the size. The
    model in memory keeps its state; resuming a run uses ``checkpoints/last.zip``, which has
    it all. A model loaded from such a file trains on with fresh moments."""
    optimizers = _optimizers(model)
    saved = [o.state_dict() for o in optimizers]
    try:
        for o in optimizers:
            o.state.clear()
        model.save(path)
    finally:
        for o, state in zip(optimizers, saved, strict=True):
            o.load_state_dict(state)


_KEPT_MEMBERS = (POLICY_WEIGHTS, "pytorch_variables.pth")
"""``.pth`` members of an SB3 zip that are not optimizer states (weights, SAC's entropy
coefficient); every other ``.pth`` member is one optimizer's ``state_dict``."""


def _without_moments(raw: bytes, path: Path, member: str) -> bytes:
    """An optimizer ``state_dict`` (torch-saved bytes) with its per-parameter state dropped,
    read with ``weights_only=True``."""
    import torch

    try:
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise UnsafePolicyError(
            f"{path}: {member} is not plain tensors (loading it would run code); not slimmed"
        ) from exc
    if not (isinstance(state, dict) and {"state", "param_groups"} <= state.keys()):
        raise ValueError(f"{path}: {member} is not an optimizer state_dict; not slimmed")
    buf = io.BytesIO()
    torch.save({**state, "state": {}}, buf)
    return buf.getvalue()


def slim_policy(folder: str | Path) -> Path:
    """Rewrite ``folder/policy.zip`` (a finished policy folder) without its optimizers'
    moment estimates, as :func:`save_inference_policy` writes it, atomically; returns the
    path. For a policy file that still holds them.

    Nothing is unpickled: the weights are checked with
    :func:`~scate_model.rl.agent.read_policy_weights`, each optimizer member is read with
    ``weights_only=True`` and rewritten with an empty ``state``, and every other member
    (SB3's ``data`` among them) is copied byte for byte. An already slim file keeps its
    weights and settings.

    Raises:
        UnsafePolicyError: a ``.pth`` member is not plain tensors.
        ValueError: not a policy zip.
    """
    path = Path(folder) / POLICY_FILE
    read_policy_weights(path)
    with zipfile.ZipFile(path) as src:
        members = [(info, src.read(info)) for info in src.infolist()]

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w") as dst:
            for info, raw in members:
                if info.filename.endswith(".pth") and info.filename not in _KEPT_MEMBERS:
                    raw = _without_moments(raw, path, info.filename)
                dst.writestr(info, raw)

    atomic_write(path, write)
    return path


def save_policy(
    model: Any,
    out: str | Path,
    *,
    config: TrainConfig,
    seed: int,
    manifest: dict[str, Any] | None = None,
) -> Path:
    """Write ``model`` as a finished policy folder (``policy.zip`` + ``manifest.json``, both
    atomically) that :class:`~scate_model.rl.agent.RLAgent` loads; returns ``out/policy.zip``.
    The policy file holds no optimizer moments (:func:`save_inference_policy`).

    Args:
        model: an SB3 PPO / SAC model on the :class:`BevEncoder` observation of ``config.bev``.
        manifest: the run's manifest to complete (default: a new one for ``config`` and
            ``seed``).
    """
    out = Path(out)
    manifest = dict(manifest or new_manifest(config, seed, make_encoder(config)))
    atomic_write(out / POLICY_FILE, lambda tmp: save_inference_policy(model, tmp))
    manifest.update(status="done", policy=POLICY_FILE, timesteps=int(model.num_timesteps))
    atomic_write_json(out / MANIFEST, manifest)
    return out / POLICY_FILE


def check_resume(out: Path, config: TrainConfig, seed: int) -> dict[str, Any] | None:
    """The manifest of an earlier run in ``out`` with the same config and seed, or ``None``.

    Raises:
        ValueError: ``out`` holds something else, or a run with another config or seed.
    """
    if not out.exists():
        return None
    if not (out / MANIFEST).is_file():
        if folder_entries(out):  # the lock file of a running command is not content
            raise ValueError(
                f"{out} exists, is not empty and is not a scate-rl run (no {MANIFEST}); "
                "choose another --out"
            )
        return None
    manifest = read_manifest(out)
    saved = {k: v for k, v in manifest["config"].items() if k not in RESUMABLE_KEYS}
    ours = {k: v for k, v in config.as_dict().items() if k not in RESUMABLE_KEYS}
    diff = layout_diff(saved, ours)
    if manifest.get("seed") != seed:
        diff.append(f"seed: saved {manifest.get('seed')!r}, wanted {seed!r}")
    if diff:
        raise ValueError(
            f"{out} holds a run with another configuration (only {list(RESUMABLE_KEYS)} may "
            f"change on resume); it differs in: {'; '.join(diff)}"
        )
    return manifest
