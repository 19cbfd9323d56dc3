"""The environments of an RL run: one training env (``ScaTE-OffRoad-v0`` + terrain pool + BEV
observation + slim ``info`` + replayable state), the BEV encoder of a config, and the SB3 vector
env of the training loop.

What makes a training step cheap (``TrainConfig``; measured in ``benchmarks/perf/rl.py``):

- :class:`TerrainPool` (``terrain_pool``, ``terrain_refresh_episodes``): each env keeps a few
  train-split terrains built (``EnvConfig.world_cache``) and draws its episodes from them, instead
  of generating and building a terrain (1.5-3 s) at every reset;
- ``bev.scan_every``: the env casts a LiDAR scan only every ``scan_every`` steps
  (``EnvConfig.lidar_every``); the encoder grids the held scan between, exactly as it does at
  test time on an env that scans every step (:class:`~scate_gym.observations.BevConfig`).

:class:`Replayable` makes the env state of a checkpoint re-derivable: the RNG states before the
current episode's reset and the actions since, which :meth:`Replayable.restore` replays (the
physics is deterministic given the world, the start and the actions, also on a reused world).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from scate_gym.observations import BevEncoder, BevObservation
from scate_gym.vehicle import load_vehicle
from scate_model.rl.agent import resolve_extra_channels
from scate_model.rl.config import ENV_ID, TrainConfig

__all__ = [
    "INFO_KEYS",
    "Replayable",
    "TerrainPool",
    "env_kwargs",
    "get_env_states",
    "make_encoder",
    "make_env",
    "make_vec_env",
    "set_env_states",
]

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


class TerrainPool(gym.Wrapper):
    """Draws each episode's terrain from a pool of ``size`` terrain seeds of the env's split.

    The first ``size`` episodes each add a new seed (built once, then cached by the env's
    ``world_cache``); later episodes draw a pooled seed uniformly; every ``refresh_episodes``
    episodes the oldest pooled seed is replaced by a new draw (its world is closed) and that
    episode drives the new terrain. Seeds are drawn from the split's range (``split="train"``:
    the scene's train seeds, never the test ones) by this wrapper's generator, seeded by the
    reset seed. A scene with a fixed layout, ``size`` 0, or a reset with an explicit
    ``terrain_seed`` option pass through unchanged.

    Raises:
        ValueError: ``size`` < 0, ``refresh_episodes`` < 1, or an env without world cache room.
    """

    def __init__(self, env: gym.Env, size: int, refresh_episodes: int) -> None:
        super().__init__(env)
        if size < 0 or refresh_episodes < 1:
            raise ValueError(
                f"terrain pool needs size >= 0 and refresh_episodes >= 1, got {size}, "
                f"{refresh_episodes}"
            )
        base = env.unwrapped
        spec = getattr(base, "scene_spec", None)
        self.active = bool(size) and spec is not None and spec.layout_seed is None
        if self.active and base.config.world_cache < size:
            raise ValueError(
                f"terrain pool of {size} needs the env's world_cache >= {size}, got "
                f"{base.config.world_cache}"
            )
        self.size = size
        self.refresh_episodes = refresh_episodes
        self.seeds: list[int] = []
        """Pooled terrain seeds, oldest first."""
        self.episodes = 0
        self._rng: np.random.Generator | None = None

    def _draw(self) -> int:
        assert self._rng is not None
        base = self.env.unwrapped
        spec = base.scene_spec
        lo, hi = spec.train_seeds if base.config.split == "train" else spec.test_seeds
        for _ in range(100):
            seed = int(self._rng.integers(lo, hi))
            if seed not in self.seeds:
                return seed
        return seed  # a range smaller than the pool: repeats allowed

    def next_seed(self) -> int:
        """The terrain seed of the next episode (updates the pool)."""
        assert self._rng is not None
        if len(self.seeds) < self.size:
            self.seeds.append(self._draw())
            seed = self.seeds[-1]
        elif self.episodes % self.refresh_episodes == 0:
            old = self.seeds.pop(0)
            self.env.unwrapped.release_world(old)
            self.seeds.append(self._draw())
            seed = self.seeds[-1]
        else:
            seed = self.seeds[int(self._rng.integers(len(self.seeds)))]
        self.episodes += 1
        return seed

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if not self.active or "terrain_seed" in (options or {}):
            return self.env.reset(seed=seed, options=options)
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
            for old in self.seeds:
                self.env.unwrapped.release_world(old)
            self.seeds, self.episodes = [], 0
        options = {**(options or {}), "terrain_seed": self.next_seed()}
        return self.env.reset(seed=seed, options=options)

    def get_state(self) -> dict[str, Any]:
        """JSON-able state (seeds, episode count, generator state)."""
        return {
            "seeds": list(self.seeds),
            "episodes": self.episodes,
            "rng": None if self._rng is None else self._rng.bit_generator.state,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state` (worlds are rebuilt on demand)."""
        self.seeds = [int(s) for s in state["seeds"]]
        self.episodes = int(state["episodes"])
        self._rng = None
        if state["rng"] is not None:
            self._rng = np.random.default_rng()
            self._rng.bit_generator.state = state["rng"]


class _TerrainKey(gym.Wrapper):
    """Tells an extra-channel hook with ``set_terrain`` (the ScaTE channels' per-terrain cache)
    the seed of each episode's terrain, right after the env's reset (before the encoder)."""

    def __init__(self, env: gym.Env, hook: Any) -> None:
        super().__init__(env)
        self.hook = hook

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        out = self.env.reset(seed=seed, options=options)
        self.hook.set_terrain(self.env.unwrapped.terrain.seed)
        return out


class Replayable(gym.Wrapper):
    """Records what re-derives the env's state: the RNG states before the current episode's
    reset (the base env's ``np_random`` and the :class:`TerrainPool`'s) and the actions since.

    :meth:`get_state` returns them (JSON-able); :meth:`restore` on a freshly made env of the
    same config replays them and returns the observation the original env was at, bit for bit
    (the physics, the sensor noise keyed by step, the BEV encoder and an extra-channel hook
    are deterministic functions of those).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._pre_reset: dict[str, Any] | None = None
        self._actions: list[list[float]] = []

    def _pool(self) -> TerrainPool | None:
        env = self.env
        while isinstance(env, gym.Wrapper):
            if isinstance(env, TerrainPool):
                return env
            env = env.env
        return None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        base = self.env.unwrapped
        pool = self._pool()
        rng = getattr(base, "_np_random", None)
        self._pre_reset = {
            "seed": seed,
            "options": options,
            "np_random": None if rng is None else rng.bit_generator.state,
            "pool": None if pool is None else pool.get_state(),
        }
        self._actions = []
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        act = np.asarray(action, dtype=np.float32).reshape(-1)
        self._actions.append([float(v) for v in act])
        return self.env.step(action)

    def get_state(self) -> dict[str, Any]:
        """JSON-able replay record of the current episode.

        Raises:
            RuntimeError: the env was never reset.
        """
        if self._pre_reset is None:
            raise RuntimeError("Replayable.get_state before the first reset")
        return {"pre_reset": self._pre_reset, "actions": [list(a) for a in self._actions]}

    def restore(self, state: dict[str, Any]) -> Any:
        """Replay :meth:`get_state` of another env of the same config; returns the observation
        after the last recorded action.

        Raises:
            RuntimeError: the recorded episode ends before its last action (another config or
                a nondeterministic env).
        """
        pre = state["pre_reset"]
        base = self.env.unwrapped
        pool = self._pool()
        if pool is not None and pre["pool"] is not None:
            pool.set_state(pre["pool"])
        if pre["np_random"] is not None:
            rng = np.random.default_rng()
            rng.bit_generator.state = pre["np_random"]
            base.np_random = rng
        obs, _ = self.reset(seed=pre["seed"], options=pre["options"])
        actions = state["actions"]
        for k, action in enumerate(actions):
            obs, _, terminated, truncated, _ = self.step(np.asarray(action, dtype=np.float32))
            if (terminated or truncated) and k < len(actions) - 1:
                raise RuntimeError(
                    f"replayed episode ended at action {k + 1} of {len(actions)}: not the env "
                    "the state was recorded on"
                )
        return obs


def get_env_states(venv: Any) -> list[dict[str, Any]]:
    """:meth:`Replayable.get_state` of every env of an SB3 vector env (any wrapper above it)."""
    return list(venv.env_method("get_state"))


def set_env_states(venv: Any, states: list[dict[str, Any]]) -> list[Any]:
    """Replay ``states`` (:func:`get_env_states`) into a fresh vector env of the same config;
    returns each env's observation.

    Raises:
        ValueError: another number of envs.
    """
    if len(states) != venv.num_envs:
        raise ValueError(f"{len(states)} env states for {venv.num_envs} envs")
    return [venv.env_method("restore", s, indices=[i])[0] for i, s in enumerate(states)]


def env_kwargs(config: TrainConfig, scene: str, split: str, jitter: bool) -> dict[str, Any]:
    """The ``ScaTE-OffRoad-v0`` keywords of ``config`` on ``scene`` and ``split``; with
    ``jitter``, the start jitter too."""
    kwargs: dict[str, Any] = {
        "vehicle": config.vehicle,
        "scene": scene,
        "lidar": config.lidar,
        "split": split,
        "time_limit_s": config.time_limit_s,
        "lidar_every": config.bev.scan_every,
    }
    if jitter:
        kwargs["start_jitter_m"] = config.start_jitter_m
        kwargs["start_jitter_yaw_deg"] = config.start_jitter_yaw_deg
    return kwargs


def make_env(
    config: TrainConfig, scene: str, *, split: str = "train", numba_threads: int = 0
) -> gym.Env:
    """One training env: ``ScaTE-OffRoad-v0`` (LiDAR every ``bev.scan_every`` steps, a world
    cache of ``terrain_pool``) + :class:`TerrainPool` + :class:`BevObservation` + slim ``info``
    + :class:`Replayable`.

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
    kwargs = env_kwargs(config, scene, split, jitter=True)
    env = gym.make(ENV_ID, world_cache=max(1, config.terrain_pool), **kwargs)
    env = TerrainPool(env, config.terrain_pool, config.terrain_refresh_episodes)
    if callable(getattr(hook, "set_terrain", None)):
        env = _TerrainKey(env, hook)
    env = BevObservation(env, config.bev, extra_channels=hook, extra_channel_names=names)
    return Replayable(_SlimInfo(env))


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
