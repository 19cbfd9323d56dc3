"""A saved stable-baselines3 policy as an agent of the benchmark (``reset()``, ``act(obs, info)``).

A policy folder is what :func:`scate_model.rl.train.train` writes: ``manifest.json`` (config,
vehicle, observation layout, versions) and ``policy.zip`` (or, for an unfinished run,
``checkpoints/last.zip``). :class:`RLAgent` reads the manifest first and refuses a policy trained
for another vehicle or observation layout with a :class:`PolicyMismatchError` naming what
differs, before torch sees a tensor.

By import string: ``load_agent("scate_model.rl.agent:RLAgent", vehicle)`` calls
:meth:`RLAgent.for_vehicle`, which loads ``<policy_root>/<method>/<vehicle name>/``
(:data:`DEFAULT_POLICY_ROOT` = ``scate_model/policies``, package data: the shipped policies
resolve the same in a source checkout and in an installed wheel).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scate_gym.episode import import_string
from scate_gym.observations import BevEncoder, ExtraChannels, layout_diff, make_bev_config
from scate_gym.vehicle import VehicleSpec

__all__ = [
    "DEFAULT_POLICY_ROOT",
    "MANIFEST",
    "POLICY_FILE",
    "PolicyMismatchError",
    "PolicyNotFoundError",
    "RLAgent",
    "policy_file",
    "read_manifest",
    "resolve_extra_channels",
    "vehicle_record",
]

MANIFEST = "manifest.json"
POLICY_FILE = "policy.zip"
LAST_CHECKPOINT = Path("checkpoints") / "last.zip"
_COSMETIC = ("color_rgba",)
"""Vehicle spec fields a policy does not depend on (not compared on load)."""
DEFAULT_POLICY_ROOT = Path(__file__).resolve().parents[1] / "policies"
"""Where :meth:`RLAgent.for_vehicle` looks for ``<method>/<vehicle>/`` policy folders."""


class PolicyMismatchError(ValueError):
    """A saved policy does not fit the vehicle or observation layout it is asked to drive."""


class PolicyNotFoundError(FileNotFoundError, ValueError):
    """No policy folder (manifest or model file) where one was asked for; also a ``ValueError``
    so that callers reporting bad input (``scate-drive --agent``) show its message."""


def vehicle_record(vehicle: VehicleSpec) -> dict[str, Any]:
    """JSON-able record of a vehicle spec (stored in a policy manifest, compared on load)."""
    return json.loads(json.dumps(dataclasses.asdict(vehicle), default=str))


def read_manifest(folder: str | Path) -> dict[str, Any]:
    """The parsed ``manifest.json`` of a policy folder.

    Raises:
        PolicyNotFoundError: the folder or its manifest is missing.
        ValueError: the manifest is not valid JSON or is not a policy manifest.
    """
    path = Path(folder) / MANIFEST
    if not path.is_file():
        raise PolicyNotFoundError(
            f"{folder} is not a policy folder: no {MANIFEST} (train one with 'scate-rl train')"
        )
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"corrupt policy manifest {path}: {exc}") from exc
    missing = [k for k in ("algo", "vehicle", "obs_layout", "config") if k not in manifest]
    if missing:
        raise ValueError(f"{path} is not a scate-rl policy manifest: missing {missing}")
    return manifest


def policy_file(folder: str | Path) -> Path:
    """The model file of a policy folder: the final ``policy.zip``, else the last checkpoint.

    Raises:
        PolicyNotFoundError: neither exists.
    """
    folder = Path(folder)
    for candidate in (folder / POLICY_FILE, folder / LAST_CHECKPOINT):
        if candidate.is_file():
            return candidate
    raise PolicyNotFoundError(f"{folder} holds no {POLICY_FILE} nor {LAST_CHECKPOINT}")


def resolve_extra_channels(
    spec: str, bev: Any, vehicle: VehicleSpec | None
) -> tuple[ExtraChannels | None, tuple[str, ...]]:
    """The extra-channel hook named by a ``TrainConfig.extra_channels`` import string.

    ``spec`` is ``"module:factory"``; ``factory(bev_config, vehicle)`` gets the
    :class:`~scate_gym.observations.BevConfig` (grid geometry; see
    :meth:`~scate_gym.observations.BevEncoder.cell_centers_m`) and the
    :class:`~scate_gym.vehicle.VehicleSpec` (or ``None``) and returns ``(hook, names)``: the
    ``(obs, info) -> (len(names), H, W)`` hook and one name per channel. An empty ``spec``
    means no extra channels. The factory runs in every process that builds an env (vector-env
    workers import it by name), e.g. to load a ScaTE checkpoint once per process.

    Raises:
        ValueError: a malformed string, a module or factory that does not import, or a
            factory that does not return ``(callable, names)``.
    """
    if not spec:
        return None, ()
    factory = import_string(spec, "extra_channels", "module:factory")
    made = factory(make_bev_config(bev), vehicle)
    if not (isinstance(made, tuple) and len(made) == 2 and callable(made[0])):
        raise ValueError(f"extra_channels factory {spec!r} must return (hook, names), got {made!r}")
    hook, names = made
    return hook, tuple(str(n) for n in names)


def _saved_vehicle(record: Mapping[str, Any]) -> VehicleSpec | None:
    """The shipped vehicle a manifest names (for an extra-channel factory that needs one when
    no vehicle was given), or ``None`` if it is not a shipped vehicle."""
    from scate_gym.vehicle import load_vehicle

    try:
        return load_vehicle(str(record.get("name")))
    except (ValueError, FileNotFoundError):
        return None


def _algo_class(name: str) -> Any:
    from stable_baselines3 import PPO, SAC

    classes = {"ppo": PPO, "sac": SAC}
    if name not in classes:
        raise ValueError(
            f"unknown algo {name!r} in the manifest; valid algos are {sorted(classes)}"
        )
    return classes[name]


class RLAgent:
    """Drives with a saved SB3 policy: raw env ``obs`` -> :class:`BevEncoder` -> deterministic
    action.

    Args:
        policy: a policy folder (see the module docstring).
        vehicle: the :class:`VehicleSpec` the agent will drive; refused if the policy was
            trained for another one (name or any spec field).
        extra_channels: the hook for the extra BEV channels the policy was trained with
            (e.g. ScaTE cost channels); ``extra_channel_names`` must equal the saved ones.
            Default: the factory the policy was trained with (``TrainConfig.extra_channels``,
            see :func:`resolve_extra_channels`), if any.
        extra_channel_names: one name per extra channel.
        bev: expected :class:`~scate_gym.observations.BevConfig` (or mapping); refused if the
            saved layout differs. ``None``: the saved config.
        device: torch device for inference.
        threads: torch threads for one action (set around each ``act`` call and restored); one
            is fastest for a single observation, and more wait on cores busy with physics.

    Raises:
        PolicyMismatchError: another vehicle, observation layout or extra channels.
        PolicyNotFoundError, ValueError: not a policy folder / corrupt manifest.
    """

    def __init__(
        self,
        policy: str | Path,
        *,
        vehicle: VehicleSpec | None = None,
        extra_channels: ExtraChannels | None = None,
        extra_channel_names: tuple[str, ...] | list[str] = (),
        bev: Any = None,
        device: str = "cpu",
        threads: int = 1,
    ) -> None:
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.threads = threads
        self.policy_dir = Path(policy)
        self.manifest = manifest = read_manifest(self.policy_dir)
        saved_vehicle = manifest["vehicle"]
        if vehicle is not None:
            ours = vehicle_record(vehicle)
            diff = layout_diff(
                {k: v for k, v in saved_vehicle.items() if k not in _COSMETIC},
                {k: v for k, v in ours.items() if k not in _COSMETIC},
            )
            if diff:
                raise PolicyMismatchError(
                    f"policy {self.policy_dir} was trained for vehicle "
                    f"{saved_vehicle.get('name')!r}, asked to drive {vehicle.name!r}; the specs "
                    f"differ in: {'; '.join(diff[:8])}"
                )
        saved_layout = manifest["obs_layout"]
        saved_extra = tuple(saved_layout.get("bev", {}).get("extra_channels", []))
        names = tuple(extra_channel_names)
        factory = str(manifest["config"].get("extra_channels") or "")
        if extra_channels is None and not names and factory:
            extra_channels, names = resolve_extra_channels(
                factory, manifest["config"].get("bev"), vehicle or _saved_vehicle(saved_vehicle)
            )
        if names != saved_extra:
            raise PolicyMismatchError(
                f"policy {self.policy_dir} was trained with extra BEV channels "
                f"{list(saved_extra)}, got {list(names)}"
                + (" (pass extra_channels and extra_channel_names)" if saved_extra else "")
            )
        config = manifest["config"].get("bev") if bev is None else bev
        try:
            self.encoder = BevEncoder(
                config, extra_channels=extra_channels, extra_channel_names=names
            )
        except ValueError as exc:
            raise PolicyMismatchError(
                f"policy {self.policy_dir}: its BEV config does not load here: {exc}"
            ) from exc
        diff = layout_diff(saved_layout, self.encoder.layout())
        if diff:
            raise PolicyMismatchError(
                f"policy {self.policy_dir} was trained for another observation layout; it "
                f"differs in: {'; '.join(diff)}"
            )
        self.model = self._load_model(device)
        self.algo = manifest["algo"]
        self.vehicle_name = str(saved_vehicle.get("name"))

    def _load_model(self, device: str) -> Any:
        path = policy_file(self.policy_dir)
        model = _algo_class(self.manifest["algo"]).load(path, device=device)
        space = self.encoder.observation_space
        saved = model.observation_space
        shapes = {k: (s.shape, s.dtype) for k, s in getattr(saved, "spaces", {}).items()}
        wanted = {k: (s.shape, s.dtype) for k, s in space.spaces.items()}
        if shapes != wanted:
            raise PolicyMismatchError(
                f"{path}: the model's observation space {shapes} does not match its manifest's "
                f"layout {wanted} (a corrupt or hand-edited policy folder)"
            )
        return model

    @classmethod
    def from_model(cls, model: Any, encoder: BevEncoder) -> RLAgent:
        """An agent around an in-memory model (periodic evaluation during training)."""
        agent = cls.__new__(cls)
        agent.threads = 1
        agent.policy_dir = None
        agent.manifest = {}
        agent.encoder = encoder
        agent.model = model
        agent.algo = type(model).__name__.lower()
        agent.vehicle_name = ""
        return agent

    @classmethod
    def for_vehicle(
        cls,
        vehicle: VehicleSpec,
        *,
        policy: str | Path | None = None,
        method: str = "rl_ppo",
        policy_root: str | Path | None = None,
        seed: int | None = None,
        **kwargs: Any,
    ) -> RLAgent:
        """The agent for ``vehicle``: ``policy`` if given, else
        ``<policy_root>/<method>/<vehicle.name>/`` (``policy_root`` defaults to
        :data:`DEFAULT_POLICY_ROOT`). ``seed`` is unused: the policy acts deterministically."""
        if policy is None:
            root = Path(policy_root) if policy_root is not None else DEFAULT_POLICY_ROOT
            policy = root / method / vehicle.name
        return cls(policy, vehicle=vehicle, **kwargs)

    def reset(self) -> None:
        """A new episode: the policies are feed-forward, but an extra-channel hook that keeps
        a map (the ScaTE cost channels) forgets it."""
        self.encoder.reset()

    def observe(
        self, obs: Mapping[str, np.ndarray], info: Mapping[str, Any] | None = None
    ) -> dict[str, np.ndarray]:
        """The policy's input for a raw env observation."""
        return self.encoder(obs, info)

    def act(
        self, obs: Mapping[str, np.ndarray], info: Mapping[str, Any] | None = None
    ) -> np.ndarray:
        """Deterministic action ``(2,)`` float32 (throttle, steer) in [-1, 1], never NaN.

        Raises:
            FloatingPointError: the network produced a non-finite action (a diverged policy).
        """
        x = self.observe(obs, info)
        before = torch.get_num_threads()
        if before != self.threads:
            torch.set_num_threads(self.threads)
        try:
            action, _ = self.model.predict(x, deterministic=True)
        finally:
            if before != self.threads:
                torch.set_num_threads(before)
        action = np.asarray(action, dtype=np.float32).reshape(2)
        if not np.isfinite(action).all():
            raise FloatingPointError(
                f"policy {self.policy_dir or '<in memory>'} produced a non-finite action "
                f"{action.tolist()}"
            )
        return np.clip(action, -1.0, 1.0)
