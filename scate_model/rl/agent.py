"""A saved stable-baselines3 policy as an agent of the benchmark (``reset()``, ``act(obs, info)``).

A policy folder is what :func:`scate_model.rl.train.train` writes: ``manifest.json`` (config,
vehicle, observation layout, versions) and ``policy.zip`` (or, for an unfinished run,
``checkpoints/last.zip``). :class:`RLAgent` reads the manifest first and refuses a policy trained
for another vehicle or observation layout with a :class:`PolicyMismatchError` naming what
differs, before torch sees a tensor.

Loading runs no code from the policy file. The zip is stable-baselines3's, but only its
``policy.pth`` member is read, a plain ``state_dict`` of tensors, with
``torch.load(..., weights_only=True)`` (:func:`read_policy_weights`); the network is built from
the manifest's config (:func:`build_policy`: algo, ``net_arch``, feature-extractor sizes) and the
observation space of the :class:`~scate_gym.observations.BevEncoder` the manifest describes. The
zip's ``data`` member (cloudpickled SB3 objects) and its other ``.pth`` members are never read,
and ``PPO.load`` / ``SAC.load`` are never called. A ``policy.pth`` that would need arbitrary
objects unpickled is refused with an :class:`UnsafePolicyError` naming the file. Resuming
*training* (:func:`scate_model.rl.train.train` on its own run folder) is the one place that
still uses SB3's ``load`` on ``checkpoints/last.zip``: it restores the optimiser and the
schedules, and reads only a folder the user's own run wrote.

By import string: ``load_agent("scate_model.rl.agent:RLAgent", vehicle)`` calls
:meth:`RLAgent.for_vehicle`, which loads ``<policy_root>/<method>/<vehicle name>/``
(:data:`DEFAULT_POLICY_ROOT` = ``scate_model/policies``, package data: the shipped policies
resolve the same in a source checkout and in an installed wheel).
"""

from __future__ import annotations

import dataclasses
import io
import json
import pickle
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from scate_gym.episode import import_string
from scate_gym.observations import BevEncoder, ExtraChannels, layout_diff, make_bev_config
from scate_gym.vehicle import VehicleSpec

__all__ = [
    "ACTION_SPACE",
    "DEFAULT_POLICY_ROOT",
    "MANIFEST",
    "POLICY_FILE",
    "POLICY_WEIGHTS",
    "PolicyMismatchError",
    "PolicyNotFoundError",
    "RLAgent",
    "UnsafePolicyError",
    "build_policy",
    "load_policy",
    "policy_file",
    "policy_kwargs",
    "read_manifest",
    "read_policy_weights",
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
POLICY_WEIGHTS = "policy.pth"
"""The one member of a policy zip that loading reads: the network's ``state_dict``."""
MAX_WEIGHTS_BYTES = 256 * 2**20
"""Largest ``policy.pth`` read (uncompressed); the shipped ones are under 1 MB."""
ACTION_SPACE = spaces.Box(-1.0, 1.0, (2,), np.float32)
"""The action space of ``ScaTE-OffRoad-v0`` (throttle, steer), which every policy acts in."""
ALGOS = ("ppo", "sac")
"""The algorithms a policy manifest may name."""
TRUSTED_EXTRA_CHANNELS = ("scate_model.rl.scate_channels:scate_channels",)
"""Extra-channel factories :class:`RLAgent` imports and calls when a manifest names them; any
other factory a manifest names runs only with ``trust_factory=True`` (it is code the policy
folder chooses)."""


class PolicyMismatchError(ValueError):
    """A saved policy does not fit the vehicle or observation layout it is asked to drive."""


class UnsafePolicyError(ValueError):
    """A policy file whose weights are not plain tensors: building them would mean unpickling
    arbitrary objects, that is running code the file carries. Nothing of it was loaded."""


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


_SIZES = ("cnn_dim", "vector_dim", "net_arch")


def policy_kwargs(config: Mapping[str, Any]) -> dict[str, Any]:
    """The SB3 ``policy_kwargs`` of a training config (``TrainConfig.as_dict()``, or a
    manifest's ``config``): the :class:`~scate_model.rl.features.BevExtractor` with its
    ``cnn_dim`` / ``vector_dim`` and the heads' ``net_arch``. Training and loading both build
    the network from it, so a saved ``state_dict`` fits the network loading builds.

    Raises:
        ValueError: a field is missing or is not a positive integer (list).
    """
    from scate_model.rl.features import BevExtractor

    try:
        dims = {k: int(config[k]) for k in _SIZES[:2]}
        net_arch = [int(n) for n in config["net_arch"]]
    except (KeyError, TypeError, ValueError) as exc:
        got = {k: config.get(k) for k in _SIZES}
        raise ValueError(
            "a policy config needs cnn_dim, vector_dim (positive integers) and net_arch (a list "
            f"of positive integers); got {got}"
        ) from exc
    if min([*dims.values(), *net_arch], default=1) < 1:
        raise ValueError(f"policy network sizes must be >= 1, got {dims} and net_arch {net_arch}")
    return {
        "features_extractor_class": BevExtractor,
        "features_extractor_kwargs": dims,
        "net_arch": net_arch,
    }


def _check_algo(name: str) -> str:
    if name not in ALGOS:
        raise ValueError(f"unknown algo {name!r} in the manifest; valid algos are {list(ALGOS)}")
    return name


def read_policy_weights(path: str | Path) -> dict[str, torch.Tensor]:
    """The network weights of a policy zip: its ``policy.pth`` member, read with
    ``torch.load(..., weights_only=True)`` on the CPU. No other member is read.

    Args:
        path: a ``policy.zip`` (or ``checkpoints/last.zip``) that SB3's ``save`` wrote.

    Returns:
        The ``state_dict``: parameter name -> tensor.

    Raises:
        UnsafePolicyError: ``policy.pth`` stores objects other than tensors and plain
            containers (loading it would run code); nothing was built.
        ValueError: not a zip, no ``policy.pth``, too large, or not a ``state_dict``.
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            try:
                info = archive.getinfo(POLICY_WEIGHTS)
            except KeyError:
                raise ValueError(
                    f"{path} holds no {POLICY_WEIGHTS} (members: {archive.namelist()[:8]}): not "
                    "a policy file as 'scate-rl train' writes it"
                ) from None
            if info.file_size > MAX_WEIGHTS_BYTES:
                raise ValueError(
                    f"{path}: {POLICY_WEIGHTS} is {info.file_size} bytes, more than the "
                    f"{MAX_WEIGHTS_BYTES} a policy may have"
                )
            raw = archive.read(info)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError) as exc:
        raise ValueError(
            f"{path} is not a policy file: not a readable zip archive ({exc})"
        ) from exc
    try:
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"Unsupported global: GLOBAL (\S+)|Unsupported operand \S+", str(exc))
        what = (
            f"it names the global {found.group(1)}"
            if found and found.group(1)
            else (found.group(0) if found else "it is not a weights-only pickle")
        )
        raise UnsafePolicyError(
            f"{path}: {POLICY_WEIGHTS} is not plain tensors; it stores objects that only "
            f"unpickling, which runs code, would build ({what}). "
            "It was not loaded: a policy must be a state_dict of tensors, as 'scate-rl train' "
            "writes it"
        ) from None
    except (RuntimeError, EOFError, ValueError, OSError) as exc:
        raise ValueError(f"{path}: {POLICY_WEIGHTS} is not a torch state_dict ({exc})") from exc
    if not isinstance(state, Mapping) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise ValueError(
            f"{path}: {POLICY_WEIGHTS} is not a state_dict (a mapping of names to tensors), got "
            f"{type(state).__name__}"
        )
    return dict(state)


def build_policy(
    algo: str, config: Mapping[str, Any], observation_space: spaces.Dict
) -> torch.nn.Module:
    """A freshly initialised SB3 policy network (on the CPU, eval mode) for ``algo``.

    It is the network SB3 builds for ``"MultiInputPolicy"``: PPO's
    ``MultiInputActorCriticPolicy``, SAC's ``MultiInputPolicy``, with :func:`policy_kwargs`
    of ``config`` on ``observation_space`` (the encoder's ``Dict``: ``bev`` ``(C, H, W)``
    uint8, ``vector`` ``(D,)`` float32) and :data:`ACTION_SPACE`. The random initial weights
    are drawn from a forked torch RNG (the global one is left as it was) and are meant to be
    replaced (:func:`load_policy`).

    Raises:
        ValueError: an unknown ``algo`` or a malformed ``config``.
    """
    kwargs = policy_kwargs(config)
    if _check_algo(algo) == "ppo":
        from stable_baselines3.common.policies import MultiInputActorCriticPolicy as cls

        kwargs["ortho_init"] = False  # weights come from the file
    else:
        from stable_baselines3.sac.policies import MultiInputPolicy as cls
    with torch.random.fork_rng(devices=[]):
        policy = cls(
            observation_space, ACTION_SPACE, lambda _progress: 0.0, use_sde=False, **kwargs
        )
    policy.set_training_mode(False)
    return policy


def load_policy(
    path: str | Path,
    *,
    algo: str,
    config: Mapping[str, Any],
    observation_space: spaces.Dict,
    device: str = "cpu",
) -> torch.nn.Module:
    """The policy network of ``path`` (:func:`build_policy` + :func:`read_policy_weights`),
    without unpickling anything; ``.predict(obs, deterministic=True)`` acts as SB3's model.

    Raises:
        UnsafePolicyError: the weights are not plain tensors.
        PolicyMismatchError: the weights do not fit the network the manifest describes.
        ValueError: not a policy file, unknown algo, malformed config.
    """
    return _policy_from_state(
        read_policy_weights(path), path, algo, config, observation_space, device
    )


def _policy_from_state(
    state: Mapping[str, torch.Tensor],
    path: str | Path,
    algo: str,
    config: Mapping[str, Any],
    observation_space: spaces.Dict,
    device: str,
) -> torch.nn.Module:
    policy = build_policy(algo, config, observation_space)
    try:
        policy.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise PolicyMismatchError(
            f"{path}: its weights do not fit the {algo} network its manifest describes "
            f"(observation { ({k: s.shape for k, s in observation_space.spaces.items()}) }, "
            f"net_arch {list(config.get('net_arch', []))}); a corrupt or hand-edited policy "
            f"folder: {str(exc)[:400]}"
        ) from exc
    return policy.to(device)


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
        trust_factory: import and call the manifest's extra-channel factory even if it is not
            one of :data:`TRUSTED_EXTRA_CHANNELS` (a policy folder you made or trust).
        threads: torch threads for one action (set around each ``act`` call and restored); one
            is fastest for a single observation, and more wait on cores busy with physics.

    Raises:
        PolicyMismatchError: another vehicle, observation layout or extra channels, or
            weights that do not fit the network the manifest describes.
        UnsafePolicyError: weights that are not plain tensors, or a manifest naming an
            extra-channel factory outside :data:`TRUSTED_EXTRA_CHANNELS` without
            ``trust_factory``.
        PolicyNotFoundError, ValueError: not a policy folder / corrupt manifest or file.

    Attributes:
        model: what acts, ``model.predict(obs, deterministic=True)``: the policy network
            :func:`load_policy` builds (an SB3 policy module, CPU by default), or the SB3
            model of :meth:`from_model`.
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
        trust_factory: bool = False,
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
        self.algo = _check_algo(str(manifest["algo"]))
        # the weights first: a file that is not plain tensors is refused before anything runs
        weights_path = policy_file(self.policy_dir)
        state = read_policy_weights(weights_path)
        saved_layout = manifest["obs_layout"]
        saved_extra = tuple(saved_layout.get("bev", {}).get("extra_channels", []))
        names = tuple(extra_channel_names)
        factory = str(manifest["config"].get("extra_channels") or "")
        if extra_channels is None and not names and factory:
            if factory not in TRUSTED_EXTRA_CHANNELS and not trust_factory:
                raise UnsafePolicyError(
                    f"policy {self.policy_dir}: its manifest names the extra-channel factory "
                    f"{factory!r}, not one of {list(TRUSTED_EXTRA_CHANNELS)}; importing and "
                    "calling it would run code the policy folder chose. Pass extra_channels "
                    "and extra_channel_names, or trust_factory=True for a folder you trust"
                )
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
        self.model = _policy_from_state(
            state,
            weights_path,
            self.algo,
            manifest["config"],
            self.encoder.observation_space,
            device,
        )
        self.vehicle_name = str(saved_vehicle.get("name"))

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
