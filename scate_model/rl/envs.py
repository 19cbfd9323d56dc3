"""The environments of an RL run: one training env (``ScaTE-OffRoad-v0`` + BEV observation +
slim ``info``), the BEV encoder of a config, and the SB3 vector env of the training loop."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from typing import Any

import gymnasium as gym

from scate_gym.observations import BevEncoder, BevObservation
from scate_gym.vehicle import load_vehicle
from scate_model.rl.agent import resolve_extra_channels
from scate_model.rl.config import ENV_ID, TrainConfig

__all__ = ["INFO_KEYS", "env_kwargs", "make_encoder", "make_env", "make_vec_env"]

INFO_KEYS = ("outcome", "distance_to_goal_m", "speed_mps", "TimeLimit.truncated")
"""``info`` entries a training env sends back to the learner (the rest, e.g. world-frame LiDAR
points, would be pickled through the pipe every step for nothing)."""


class _SlimInfo(gym.Wrapper):
    """Keeps only the ``info`` entries the learner reads (:data:`INFO_KEYS`)."""

    def _slim(self, info: dict[str, Any]) -> dict[str, Any]:
        return {k: info[k] for k in INFO_KEYS if k in info}

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return obs, self._slim(info)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._slim(info)


def env_kwargs(config: TrainConfig, scene: str, split: str, jitter: bool) -> dict[str, Any]:
    """The ``ScaTE-OffRoad-v0`` keywords of ``config`` on ``scene`` and ``split``; with
    ``jitter``, the start jitter too."""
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
    env = gym.make(ENV_ID, **env_kwargs(config, scene, split, jitter=True))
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
