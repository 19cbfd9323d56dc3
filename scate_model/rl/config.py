"""The configuration of an RL training run: :class:`TrainConfig` and its strict loader."""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from typing import Any, Literal

from scate_gym.config import from_dict
from scate_gym.observations import BevConfig

__all__ = ["ENV_ID", "RESUMABLE_KEYS", "TrainConfig", "make_train_config"]

ENV_ID = "ScaTE-OffRoad-v0"
"""The environment every RL run trains and evaluates on."""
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


@dataclass(frozen=True)
class TrainConfig:
    """Everything :func:`~scate_model.rl.train.train` needs besides the seed and the output
    folder."""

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
    terrain_pool: int = 3
    """Terrains each training env keeps built (about 0.4 GB each) and draws its episodes from
    (:class:`~scate_model.rl.envs.TerrainPool`; random-layout scenes, train split); 0 = a new
    terrain generated and built at every reset."""
    terrain_refresh_episodes: int = 20
    """Every this many episodes of an env, its oldest pooled terrain is replaced by a new one."""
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
    threads than free cores make every small forward pass wait for busy ones."""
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
        if self.terrain_refresh_episodes < 1:
            raise ValueError(
                f"terrain_refresh_episodes must be >= 1, got {self.terrain_refresh_episodes}"
            )
        for name in ("n_envs", "eval_every_steps", "update_threads", "terrain_pool"):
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
