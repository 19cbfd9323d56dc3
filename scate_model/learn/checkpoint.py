"""Checkpoints: weights plus the metadata that says what they are, loaded without unpickling code.

A checkpoint file is ``torch.save`` of a plain dict of tensors and strings, read back with
``torch.load(..., weights_only=True)``: a checkpoint from elsewhere cannot run code. Metadata
(config, method, vehicle spec, dataset manifest hash, normalisation constants, schema version)
is a JSON string inside it. Files are written atomically (temporary file, then rename).
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from scate_gym.io import atomic_write_bytes
from scate_model.learn.config import METHODS, TrainConfig, train_config_from_dict

__all__ = [
    "CHECKPOINT_SCHEMA",
    "Checkpoint",
    "CheckpointError",
    "load_checkpoint",
    "manifest_hash",
    "save_checkpoint",
]

CHECKPOINT_SCHEMA = 1
_FORMAT = "scate-checkpoint"


class CheckpointError(ValueError):
    """A checkpoint is unreadable, of another schema, or not for the method/vehicle asked."""


def manifest_hash(manifest: dict[str, Any]) -> str:
    """sha256 of a dataset manifest's canonical JSON (names the training data exactly)."""
    return hashlib.sha256(json.dumps(manifest, sort_keys=True).encode()).hexdigest()


@dataclass
class Checkpoint:
    """What a training run produced.

    Attributes:
        config: the training config.
        meta: vehicle (its spec as a dict), dataset (folder, manifest hash), num_wheels,
            static_wheel_load_n, top_speed_mps, voxel_m, step, and the run header of
            :func:`scate_gym.provenance.run_header` (command, package versions, git commit,
            machine).
        model: the network's ``state_dict``.
        train_state: optimiser and scheduler state, RNG states and loss history (resumable
            checkpoints only; ``None`` in a shipped one).
    """

    config: TrainConfig
    meta: dict[str, Any]
    model: dict[str, torch.Tensor]
    train_state: dict[str, Any] | None = field(default=None)

    @property
    def method(self) -> str:
        return self.config.method

    @property
    def vehicle(self) -> str:
        return str(self.meta["vehicle"]["name"])


def save_checkpoint(path: str | Path, ckpt: Checkpoint) -> None:
    """Write ``ckpt`` atomically to ``path``."""
    payload: dict[str, Any] = {
        "format": _FORMAT,
        "schema_version": CHECKPOINT_SCHEMA,
        "config_json": json.dumps(ckpt.config.to_dict(), sort_keys=True),
        "meta_json": json.dumps(ckpt.meta, sort_keys=True),
        "model": ckpt.model,
    }
    if ckpt.train_state is not None:
        payload["train_state"] = ckpt.train_state
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(Path(path), buf.getvalue())


def load_checkpoint(
    path: str | Path, *, method: str | None = None, vehicle: str | None = None
) -> Checkpoint:
    """Read a checkpoint safely (``weights_only=True``) and check what it is.

    Raises:
        CheckpointError: unreadable file, another format or schema version, or a method or
            vehicle other than the one asked (the message names both).
    """
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as exc:
        raise CheckpointError(f"no checkpoint at {path}") from exc
    except Exception as exc:  # unpickling errors, truncated files
        raise CheckpointError(
            f"{path} is not a readable scate checkpoint (loaded with weights_only=True): {exc}"
        ) from exc
    if not isinstance(payload, dict) or payload.get("format") != _FORMAT:
        raise CheckpointError(f"{path} is not a scate checkpoint")
    version = payload.get("schema_version")
    if version != CHECKPOINT_SCHEMA:
        raise CheckpointError(
            f"{path} has checkpoint schema {version!r}; this scate-model reads schema "
            f"{CHECKPOINT_SCHEMA}: retrain it with this version"
        )
    config = train_config_from_dict(json.loads(payload["config_json"]), where=str(path))
    meta = json.loads(payload["meta_json"])
    ckpt = Checkpoint(config, meta, payload["model"], payload.get("train_state"))
    if method is not None:
        if method not in METHODS:
            raise CheckpointError(f"unknown method {method!r}; known: {list(METHODS)}")
        if ckpt.method != method:
            raise CheckpointError(f"{path} was trained with method {ckpt.method!r}, not {method!r}")
    if vehicle is not None and ckpt.vehicle != vehicle:
        raise CheckpointError(
            f"{path} was trained for vehicle {ckpt.vehicle!r}, not {vehicle!r}: traversability "
            "is vehicle-specific; use that vehicle's checkpoint"
        )
    return ckpt
