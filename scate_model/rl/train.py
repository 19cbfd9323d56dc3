"""Train an RL baseline (PPO or SAC, stable-baselines3) on ``ScaTE-OffRoad-v0`` with the BEV
observation of :mod:`scate_gym.observations`, and evaluate saved policies.

Output folder of :func:`train`::

    manifest.json          config, seed, versions, vehicle spec, observation layout, eval seeds,
                           status ("running" / "done"), timesteps of the last checkpoint
    policy.zip             the final model (when done)
    checkpoints/last.zip   the last checkpoint (and last_replay.pkl for SAC)
    train.csv              one row per finished training episode
    eval.csv               one row per periodic evaluation and scene
    learning_curve.png     episode return and evaluation rates against env steps

Every file is written atomically (temp file + rename). Rerunning :func:`train` on the same folder
with the same config and seed resumes from the last checkpoint (``steps`` may grow); CSV rows
after that checkpoint are dropped, so nothing is counted twice. A resumed run is not bitwise the
uninterrupted one (the env and sampling RNG states are not checkpointed; the policy, optimiser and
step count are).

Seeds: training env ``i`` resets first with ``seed + i`` (``split="train"``: terrain seeds of a
``random``-layout scene from its train range), SB3 is seeded with ``seed`` (SB3 itself also seeds
the global ``random``/numpy/torch RNGs there). Periodic and CLI evaluations use reset seeds
``eval_seed + k`` on ``split="test"``: a ``random``-layout scene draws its terrains from the
held-out test range; a fixed-layout scene (``train``, ``scenario_*``) only varies the start
jitter.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import importlib.metadata
import io
import json
import math
import os
import platform
import tempfile
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np

import scate_gym
from scate_gym.cli.drive import run_episode
from scate_gym.config import from_dict
from scate_gym.env import OUTCOMES
from scate_gym.lidar import make_lidar_config
from scate_gym.metrics import EpisodeMetrics
from scate_gym.observations import BevConfig, BevEncoder, BevObservation, layout_diff
from scate_gym.terrain import load_scene
from scate_gym.vehicle import load_vehicle
from scate_model.rl.agent import (
    LAST_CHECKPOINT,
    MANIFEST,
    POLICY_FILE,
    RLAgent,
    read_manifest,
    resolve_extra_channels,
    vehicle_record,
)

__all__ = [
    "ENV_ID",
    "EvalResult",
    "TrainConfig",
    "evaluate",
    "make_encoder",
    "make_env",
    "make_train_config",
    "save_policy",
    "train",
    "write_json_atomic",
]

ENV_ID = "ScaTE-OffRoad-v0"
MANIFEST_SCHEMA = 1
RESUMABLE_KEYS = (
    "steps",
    "vec_env",
    "start_method",
    "eval_every_steps",
    "eval_episodes",
    "checkpoint_every_steps",
    "torch_threads",
    "update_threads",
)
"""Config keys that may change between an interrupted run and its resumption (none of them
changes what the envs or the learner compute)."""
_INFO_KEYS = ("outcome", "distance_to_goal_m", "speed_mps", "TimeLimit.truncated")
"""``info`` entries a training env sends back to the learner (the rest, e.g. world-frame LiDAR
points, would be pickled through the pipe every step for nothing)."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything :func:`train` needs besides the seed and the output folder."""

    algo: Literal["ppo", "sac"] = "ppo"
    vehicle: str = "compact_car"
    """Shipped vehicle name or TOML path."""
    scenes: tuple[str, ...] = ("random",)
    """Training scenes; env ``i`` drives ``scenes[i % len(scenes)]``."""
    steps: int = 200_000
    """Total env steps (all envs together); PPO rounds up to whole rollouts."""
    n_envs: int = 0
    """Parallel envs; 0 = one per CPU core."""
    vec_env: Literal["subproc", "dummy"] = "subproc"
    """``SubprocVecEnv`` (one process per env) or ``DummyVecEnv`` (all in this process)."""
    start_method: Literal["forkserver", "spawn"] = "forkserver"
    """How ``SubprocVecEnv`` starts its workers; never ``fork`` (numba's OpenMP ray caster)."""
    lidar: str = "hdl32"
    """LiDAR preset of the env."""
    bev: BevConfig = field(default_factory=BevConfig)
    extra_channels: str = ""
    """Extra BEV channels (e.g. ScaTE cost channels): ``"module:factory"`` import string, see
    :func:`~scate_model.rl.agent.resolve_extra_channels`; empty = none. Stored in the manifest,
    so :class:`~scate_model.rl.agent.RLAgent` rebuilds the same hook on load."""
    start_jitter_m: float = 1.0
    """Start jitter of the training and periodic-evaluation envs, each axis [m]."""
    start_jitter_yaw_deg: float = 10.0
    time_limit_s: float | None = None
    """Episode time limit [s]; ``None``: the env's default."""
    eval_every_steps: int = 20_000
    """Env steps between periodic evaluations; 0 = only at the end."""
    eval_episodes: int = 5
    """Episodes per scene and evaluation."""
    eval_seed: int = 0
    """First reset seed of the evaluation episodes (``split="test"``)."""
    checkpoint_every_steps: int = 10_000
    # PPO
    n_steps: int = 256
    """PPO rollout length per env."""
    batch_size: int = 256
    n_epochs: int = 5
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    # SAC
    buffer_size: int = 50_000
    """SAC replay buffer [transitions]: about 33 KB each with the default BEV (observation and
    next observation), allocated up front and pickled with every checkpoint."""
    learning_starts: int = 2_000
    sac_batch_size: int = 256
    train_freq: int = 1
    gradient_steps: int = 1
    # networks
    cnn_dim: int = 128
    vector_dim: int = 64
    net_arch: tuple[int, ...] = (128, 128)
    torch_threads: int = 1
    """Torch threads of the learner while the envs step (PPO rollouts, all of SAC); more
    threads than free cores make every small forward pass wait for busy ones (measured: a
    two-sample conv 0.1 ms on one thread, 22 ms on two with the other core busy)."""
    update_threads: int = 0
    """Torch threads during PPO updates, when the env workers idle; 0 = one per core."""

    def __post_init__(self) -> None:
        if not self.scenes:
            raise ValueError("scenes must name at least one scene")
        for name in ("steps", "eval_episodes", "checkpoint_every_steps", "n_steps", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.torch_threads < 1:
            raise ValueError(f"torch_threads must be >= 1, got {self.torch_threads}")
        for name in ("n_envs", "eval_every_steps", "update_threads"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @property
    def num_envs(self) -> int:
        """``n_envs``, or the CPU count when 0."""
        return self.n_envs or os.cpu_count() or 1

    def as_dict(self) -> dict[str, Any]:
        """JSON-able fields (tuples as lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))


def make_train_config(
    data: dict[str, Any] | TrainConfig | None = None, **overrides: Any
) -> TrainConfig:
    """A :class:`TrainConfig` from a mapping (strict: unknown keys are rejected, naming the valid
    ones), a config, or ``None``, with ``overrides`` applied on top."""
    base = dataclasses.asdict(data) if isinstance(data, TrainConfig) else dict(data or {})
    base.update(overrides)
    return from_dict(TrainConfig, base, where="train config")


# --------------------------------------------------------------------------- environments
class _SlimInfo(gym.Wrapper):
    """Keeps only the ``info`` entries the learner reads (:data:`_INFO_KEYS`)."""

    def _slim(self, info: dict[str, Any]) -> dict[str, Any]:
        return {k: info[k] for k in _INFO_KEYS if k in info}

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return obs, self._slim(info)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._slim(info)


def _env_kwargs(config: TrainConfig, scene: str, split: str, jitter: bool) -> dict[str, Any]:
    kwargs: dict[str, Any] = {
        "vehicle": config.vehicle,
        "scene": scene,
        "lidar": config.lidar,
        "split": split,
        "time_limit_s": config.time_limit_s,
    }
    if jitter:
        kwargs["start_jitter_m"] = config.start_jitter_m
        kwargs["start_jitter_yaw_deg"] = config.start_jitter_yaw_deg
    return kwargs


def make_env(
    config: TrainConfig, scene: str, *, split: str = "train", numba_threads: int = 0
) -> gym.Env:
    """One training env: ``ScaTE-OffRoad-v0`` + :class:`BevObservation` + slim ``info``.

    Args:
        numba_threads: threads of the LiDAR ray caster in this process (0 = numba's default);
            a vector env's worker gets ``cores // n_envs`` so the workers do not oversubscribe.
    """
    if numba_threads > 0:
        import numba

        numba.set_num_threads(min(numba_threads, numba.config.NUMBA_NUM_THREADS))
    hook, names = resolve_extra_channels(
        config.extra_channels, config.bev, load_vehicle(config.vehicle)
    )
    env = gym.make(ENV_ID, **_env_kwargs(config, scene, split, jitter=True))
    return _SlimInfo(
        BevObservation(env, config.bev, extra_channels=hook, extra_channel_names=names)
    )


def make_encoder(config: TrainConfig) -> BevEncoder:
    """The :class:`BevEncoder` of ``config`` (with its extra-channel hook, if any)."""
    hook, names = resolve_extra_channels(
        config.extra_channels, config.bev, load_vehicle(config.vehicle)
    )
    return BevEncoder(config.bev, extra_channels=hook, extra_channel_names=names)


def _worker_env(config: TrainConfig, scene: str, numba_threads: int) -> gym.Env:
    """Picklable factory run inside a ``SubprocVecEnv`` worker."""
    try:
        import torch

        torch.set_num_threads(1)  # workers never run the network
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    return make_env(config, scene, numba_threads=numba_threads)


def make_vec_env(config: TrainConfig) -> Any:
    """``config.num_envs`` training envs in a ``VecMonitor``'d SB3 vector env."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    n = config.num_envs
    threads = max(1, (os.cpu_count() or 1) // n)
    fns: list[Callable[[], gym.Env]] = [
        functools.partial(_worker_env, config, config.scenes[i % len(config.scenes)], threads)
        for i in range(n)
    ]
    if config.vec_env == "subproc":
        venv = SubprocVecEnv(fns, start_method=config.start_method)
    else:
        venv = DummyVecEnv(fns)
    return VecMonitor(venv)


# --------------------------------------------------------------------------- evaluation
@dataclass(frozen=True)
class EvalResult:
    """Rates over the episodes of one scene."""

    scene: str
    episodes: int
    outcomes: dict[str, int]
    success_rate: float
    rollover_rate: float
    collision_rate: float
    mean_return: float
    mean_steps: float
    mean_time_to_goal_s: float | None
    """Mean over successful episodes [s]; ``None`` without any."""
    mean_barn_score: float
    seeds: tuple[int, ...]

    def as_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self)))


def _rates(scene: str, metrics: Sequence[EpisodeMetrics], seeds: Sequence[int]) -> EvalResult:
    n = len(metrics)
    counts = Counter(m.outcome for m in metrics)
    times = [m.time_to_goal_s for m in metrics if m.time_to_goal_s is not None]
    return EvalResult(
        scene=scene,
        episodes=n,
        outcomes={k: counts.get(k, 0) for k in OUTCOMES},
        success_rate=counts.get("success", 0) / n,
        rollover_rate=counts.get("rollover", 0) / n,
        collision_rate=counts.get("collision", 0) / n,
        mean_return=float(np.mean([m.total_reward for m in metrics])),
        mean_steps=float(np.mean([m.steps for m in metrics])),
        mean_time_to_goal_s=float(np.mean(times)) if times else None,
        mean_barn_score=float(np.mean([m.barn_score for m in metrics])),
        seeds=tuple(seeds),
    )


def evaluate(
    agent: Any,
    *,
    vehicle: str,
    scenes: Sequence[str],
    episodes: int,
    lidar: str,
    seed: int = 0,
    split: str = "test",
    env_kwargs: dict[str, Any] | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[EvalResult]:
    """Success / rollover / collision rates of ``agent`` per scene (:mod:`scate_gym.metrics`).

    Episode ``k`` of every scene starts from ``reset(seed=seed + k)`` on ``split``.

    Args:
        agent: anything with ``reset()`` and ``act(obs, info)`` (e.g. :class:`RLAgent`).
        env_kwargs: more ``ScaTE-OffRoad-v0`` keywords (start jitter, time limit).
        progress: called with 1 after each episode.
    """
    results = []
    for scene in scenes:
        env = gym.make(
            ENV_ID, vehicle=vehicle, scene=scene, lidar=lidar, split=split, **(env_kwargs or {})
        )
        try:
            seeds = [seed + k for k in range(episodes)]
            metrics = []
            for s in seeds:
                metrics.append(run_episode(env, agent, s))
                if progress is not None:
                    progress(1)
        finally:
            env.close()
        results.append(_rates(scene, metrics, seeds))
    return results


# --------------------------------------------------------------------------- files
def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temp path in ``path``'s folder, then rename it to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(Path(tmp))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; keep the usual permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON to ``path`` atomically (temp file + rename)."""
    _atomic_write(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2) + "\n"))


class _Csv:
    """An append-only CSV with a fixed header, truncatable to rows up to a timestep."""

    def __init__(self, path: Path, header: Sequence[str]) -> None:
        self.path = path
        self.header = list(header)

    def rows(self) -> list[dict[str, str]]:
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
        _atomic_write(self.path, lambda tmp: tmp.write_text(buf.getvalue()))

    def append(self, rows: Sequence[dict[str, Any]]) -> None:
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

    train_rows = _Csv(folder / "train.csv", TRAIN_CSV).rows()
    eval_rows = _Csv(folder / "eval.csv", EVAL_CSV).rows()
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
    _atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)
    return path


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {
        "scate_gym": scate_gym.__version__,
        "python": platform.python_version(),
    }
    for name in ("stable-baselines3", "torch", "gymnasium", "numpy", "pybullet", "numba"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


# --------------------------------------------------------------------------- training
def _build_model(config: TrainConfig, venv: Any, seed: int) -> Any:
    from stable_baselines3 import PPO, SAC

    from scate_model.rl.features import BevExtractor

    policy_kwargs = {
        "features_extractor_class": BevExtractor,
        "features_extractor_kwargs": {"cnn_dim": config.cnn_dim, "vector_dim": config.vector_dim},
        "net_arch": list(config.net_arch),
    }
    if config.algo == "ppo":
        return PPO(
            "MultiInputPolicy",
            venv,
            n_steps=config.n_steps,
            batch_size=config.batch_size,
            n_epochs=config.n_epochs,
            learning_rate=config.learning_rate,
            gamma=config.gamma,
            gae_lambda=config.gae_lambda,
            clip_range=config.clip_range,
            ent_coef=config.ent_coef,
            policy_kwargs=policy_kwargs,
            seed=seed,
            device="cpu",
            verbose=0,
        )
    return SAC(
        "MultiInputPolicy",
        venv,
        buffer_size=config.buffer_size,
        learning_starts=config.learning_starts,
        batch_size=config.sac_batch_size,
        train_freq=config.train_freq,
        gradient_steps=config.gradient_steps,
        learning_rate=config.learning_rate,
        gamma=config.gamma,
        policy_kwargs=policy_kwargs,
        seed=seed,
        device="cpu",
        verbose=0,
    )


def _new_manifest(config: TrainConfig, seed: int, encoder: BevEncoder) -> dict[str, Any]:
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
                scene: _env_kwargs(config, scene, "train", jitter=True) for scene in config.scenes
            },
            "train_reset_seeds": {
                f"env{i}": {"scene": config.scenes[i % len(config.scenes)], "first_seed": seed + i}
                for i in range(n)
            },
            "eval_reset_seeds": [config.eval_seed + k for k in range(config.eval_episodes)],
            "eval_split": "test",
        },
        "versions": _versions(),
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


def slim_policy(folder: str | Path) -> Path:
    """Rewrite ``folder/policy.zip`` (a finished policy folder) as :func:`save_inference_policy`
    writes it, atomically; returns the path. For policies saved before that was the default."""
    from scate_model.rl.agent import _algo_class, read_manifest

    path = Path(folder) / POLICY_FILE
    model = _algo_class(read_manifest(folder)["algo"]).load(path, device="cpu")
    _atomic_write(path, lambda tmp: save_inference_policy(model, tmp))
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
    manifest = dict(manifest or _new_manifest(config, seed, make_encoder(config)))
    _atomic_write(out / POLICY_FILE, lambda tmp: save_inference_policy(model, tmp))
    manifest.update(status="done", policy=POLICY_FILE, timesteps=int(model.num_timesteps))
    write_json_atomic(out / MANIFEST, manifest)
    return out / POLICY_FILE


def _check_resume(out: Path, config: TrainConfig, seed: int) -> dict[str, Any] | None:
    """The manifest of an earlier run in ``out`` with the same config and seed, or ``None``.

    Raises:
        ValueError: ``out`` holds something else, or a run with another config or seed.
    """
    if not out.exists():
        return None
    if not (out / MANIFEST).is_file():
        if any(out.iterdir()):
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


class _Progress:
    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(
                total=total, initial=initial, unit="step", desc="train", dynamic_ncols=True
            )

    def update(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def set_postfix(self, **kwargs: Any) -> None:
        if self.bar is not None:
            self.bar.set_postfix(**kwargs, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def train(
    config: TrainConfig,
    *,
    seed: int,
    out: str | Path,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> Path:
    """Train (or resume) a policy into ``out``; returns ``out/policy.zip``.

    Args:
        config: the :class:`TrainConfig`.
        seed: seed of SB3 and of the training envs' first resets (see the module docstring).
        out: the run folder (created; an earlier run of the same config and seed is resumed).
        progress: show a progress bar on stderr.
        log: called with one line per evaluation and checkpoint (default: nothing).

    Raises:
        ValueError: a bad config (unknown vehicle, scene or LiDAR preset) or ``out`` holding
            something else (see :func:`_check_resume`); nothing in ``out`` is changed then.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    say = log or (lambda _line: None)
    out = Path(out)
    load_vehicle(config.vehicle)
    for scene in config.scenes:
        load_scene(scene)
    make_lidar_config(config.lidar)
    encoder = make_encoder(config)
    manifest = _check_resume(out, config, seed)
    if manifest is not None and manifest.get("status") == "done":
        if manifest["timesteps"] >= config.steps and (out / POLICY_FILE).is_file():
            say(f"{out}: already trained to {manifest['timesteps']} steps")
            return out / POLICY_FILE
    out.mkdir(parents=True, exist_ok=True)
    import torch

    update_threads = config.update_threads or os.cpu_count() or 1
    train_csv, eval_csv = _Csv(out / "train.csv", TRAIN_CSV), _Csv(out / "eval.csv", EVAL_CSV)
    resume_from = None
    if manifest is not None and manifest.get("checkpoint"):
        resume_from = manifest["checkpoint"]
    elif manifest is not None:
        manifest = None  # interrupted before the first checkpoint: start over
    if manifest is None:
        manifest = _new_manifest(config, seed, encoder)
    manifest["config"] = config.as_dict()
    manifest["status"] = "running"
    write_json_atomic(out / MANIFEST, manifest)

    threads_before = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    wall0 = time.perf_counter() - float(manifest.get("wall_s", 0.0))
    venv = None
    bar = _Progress(config.steps, int(resume_from["timesteps"]) if resume_from else 0, progress)
    try:
        venv = make_vec_env(config)
        if resume_from:
            from stable_baselines3 import PPO, SAC

            cls = {"ppo": PPO, "sac": SAC}[config.algo]
            model = cls.load(out / LAST_CHECKPOINT, env=venv, device="cpu")
            model.set_random_seed(seed + model.num_timesteps)
            replay = out / "checkpoints" / "last_replay.pkl"
            if config.algo == "sac" and replay.is_file():
                model.load_replay_buffer(replay)
            say(f"resuming {out} from {model.num_timesteps} steps")
        else:
            model = _build_model(config, venv, seed)
        # Rows logged after the checkpoint the model comes from would be counted twice.
        train_csv.truncate(model.num_timesteps)
        eval_csv.truncate(model.num_timesteps)
        title = f"{config.algo.upper()} {config.vehicle} on {', '.join(config.scenes)}, seed {seed}"
        scenes_of_env = [config.scenes[i % len(config.scenes)] for i in range(venv.num_envs)]

        def checkpoint(timesteps: int) -> None:
            _atomic_write(out / LAST_CHECKPOINT, lambda tmp: model.save(tmp))
            if config.algo == "sac":
                replay = out / "checkpoints" / "last_replay.pkl"
                _atomic_write(replay, lambda tmp: model.save_replay_buffer(tmp))
            manifest["checkpoint"] = {"timesteps": timesteps, "path": str(LAST_CHECKPOINT)}
            manifest["timesteps"] = timesteps
            manifest["wall_s"] = time.perf_counter() - wall0
            write_json_atomic(out / MANIFEST, manifest)
            say(f"checkpoint at {timesteps} steps")

        def run_eval(timesteps: int) -> list[EvalResult]:
            agent = RLAgent.from_model(model, encoder)
            results = evaluate(
                agent,
                vehicle=config.vehicle,
                scenes=config.scenes,
                episodes=config.eval_episodes,
                lidar=config.lidar,
                seed=config.eval_seed,
                env_kwargs={
                    "start_jitter_m": config.start_jitter_m,
                    "start_jitter_yaw_deg": config.start_jitter_yaw_deg,
                    "time_limit_s": config.time_limit_s,
                },
            )
            wall = time.perf_counter() - wall0
            eval_csv.append(
                [
                    {
                        "timesteps": timesteps,
                        "scene": r.scene,
                        "episodes": r.episodes,
                        "success_rate": r.success_rate,
                        "rollover_rate": r.rollover_rate,
                        "collision_rate": r.collision_rate,
                        "mean_return": f"{r.mean_return:.4f}",
                        "mean_steps": r.mean_steps,
                        "wall_s": f"{wall:.1f}",
                    }
                    for r in results
                ]
            )
            plot_learning_curve(out, title)
            for r in results:
                say(
                    f"eval at {timesteps} steps, {r.scene}: success {r.success_rate:.2f} "
                    f"rollover {r.rollover_rate:.2f} collision {r.collision_rate:.2f} "
                    f"return {r.mean_return:.1f}"
                )
            return results

        every_eval, every_ckpt = config.eval_every_steps, config.checkpoint_every_steps
        recent: deque[float] = deque(maxlen=20)

        class Monitor(BaseCallback):
            def _init_callback(self) -> None:
                n = self.model.num_timesteps
                self.next_eval = (n // every_eval + 1) * every_eval if every_eval else math.inf
                self.next_ckpt = (n // every_ckpt + 1) * every_ckpt
                self.last = n

            def _on_rollout_start(self) -> None:
                torch.set_num_threads(config.torch_threads)

            def _on_rollout_end(self) -> None:
                if config.algo == "ppo":
                    torch.set_num_threads(update_threads)

            def _on_step(self) -> bool:
                n = self.num_timesteps
                rows = []
                for i, (done, info) in enumerate(
                    zip(self.locals["dones"], self.locals["infos"], strict=True)
                ):
                    if done and "episode" in info:
                        rows.append(
                            {
                                "timesteps": n,
                                "env": i,
                                "scene": scenes_of_env[i],
                                "episode_return": f"{info['episode']['r']:.4f}",
                                "episode_steps": info["episode"]["l"],
                                "outcome": info.get("outcome", ""),
                                "wall_s": f"{time.perf_counter() - wall0:.1f}",
                            }
                        )
                if rows:
                    train_csv.append(rows)
                    recent.extend(float(r["episode_return"]) for r in rows)
                    bar.set_postfix(ret=f"{np.mean(recent):.1f}")
                bar.update(n - self.last)
                self.last = n
                if n >= self.next_ckpt:
                    self.next_ckpt = (n // every_ckpt + 1) * every_ckpt
                    checkpoint(n)
                if n >= self.next_eval:
                    self.next_eval = (n // every_eval + 1) * every_eval
                    run_eval(n)
                return True

        remaining = config.steps - model.num_timesteps
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=Monitor(),
                reset_num_timesteps=not resume_from,
                progress_bar=False,
            )
        torch.set_num_threads(config.torch_threads)
        final = model.num_timesteps
        if (manifest.get("checkpoint") or {}).get("timesteps") != final:
            checkpoint(final)
        if not eval_csv.rows() or int(eval_csv.rows()[-1]["timesteps"]) != final:
            run_eval(final)
        plot_learning_curve(out, title)
        manifest["wall_s"] = time.perf_counter() - wall0
        save_policy(model, out, config=config, seed=seed, manifest=manifest)
    finally:
        bar.close()
        if venv is not None:
            venv.close()
        torch.set_num_threads(threads_before)
    return out / POLICY_FILE
