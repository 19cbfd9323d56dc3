"""Gymnasium wrappers for ``ScaTE-OffRoad-v0`` envs."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from scate_gym.recording import EpisodeRecorder, RecorderConfig, require_rerun

__all__ = ["RecordEpisode"]


class RecordEpisode(gym.Wrapper):
    """Write each (triggered) episode of a ``ScaTE-OffRoad-v0`` env to its own Rerun ``.rrd``.

    One :class:`~scate_gym.recording.EpisodeRecorder` per episode: opened after ``reset`` (the
    terrain exists then), fed every ``step``, closed when the episode terminates or truncates,
    at the next ``reset`` or at ``close``. The wrapper reads only ``obs``, ``info``, the action,
    the reward, ``env.unwrapped.terrain`` and ``env.unwrapped.vehicle``.

    Args:
        env: a ``ScaTE-OffRoad-v0`` env (any wrappers around it).
        path: file name template, formatted with ``episode`` (0-based count of resets of this
            wrapper) and ``seed`` (the reset seed, or ``"none"``), e.g.
            ``"runs/ep{episode:04d}_seed{seed}.rrd"``. A path without ``{episode`` gets
            ``_{episode:04d}`` appended to its stem, so episodes never overwrite each other.
        episode_trigger: ``episode -> bool``, which episodes to record; default all.
        config: :class:`~scate_gym.recording.RecorderConfig` (decimation and such).
        debug_source: called at each ``step`` before the env steps (so after ``agent.act``);
            returns the agent's debug dict (see :mod:`scate_gym.recording`) or ``None``, e.g.
            ``agent.debug``. It is logged with the action at the step of the observation the
            agent acted on.

    Raises:
        gymnasium.error.DependencyNotInstalled: rerun-sdk is missing.
        ValueError: the path template does not end in ``.rrd``.

    Attributes:
        paths: the files written so far, in order.
    """

    def __init__(
        self,
        env: gym.Env,
        path: str | os.PathLike[str],
        *,
        episode_trigger: Callable[[int], bool] | None = None,
        config: RecorderConfig | None = None,
        debug_source: Callable[[], Mapping[str, Any] | None] | None = None,
    ) -> None:
        require_rerun()
        super().__init__(env)
        template = str(path)
        if not template.endswith(".rrd"):
            raise ValueError(f"recording path must end in .rrd, got {template!r}")
        if "{episode" not in template:
            template = template[: -len(".rrd")] + "_{episode:04d}.rrd"
        self.path_template = template
        self.episode_trigger = episode_trigger or (lambda _episode: True)
        self.config = config or RecorderConfig()
        self.debug_source = debug_source
        self.paths: list[Path] = []
        self.episode = -1
        self._recorder: EpisodeRecorder | None = None

    def _debug(self) -> Mapping[str, Any] | None:
        return self.debug_source() if self.debug_source is not None else None

    def _finish(self) -> None:
        if self._recorder is not None:
            self.paths.append(self._recorder.close())
            self._recorder = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        self._finish()
        obs, info = self.env.reset(seed=seed, options=options)
        self.episode += 1
        if self.episode_trigger(self.episode):
            base = self.env.unwrapped
            path = self.path_template.format(
                episode=self.episode, seed="none" if seed is None else seed
            )
            self._recorder = EpisodeRecorder(
                path,
                base.terrain,
                base.vehicle,
                config=self.config,
                recording_name=f"{base.vehicle.name} {base.terrain.name} episode {self.episode}",
            )
            self._recorder.log_reset(obs, info)
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._recorder is not None:
            self._recorder.log_agent(
                action=np.asarray(action, dtype=np.float64), agent_debug=self._debug()
            )
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self._recorder is not None:
            self._recorder.log_step(obs, info, reward=float(reward))
            if terminated or truncated:
                self._finish()
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self._finish()
        super().close()
