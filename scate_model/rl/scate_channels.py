"""ScaTE cost-map channels for the RL observation: the ``rl_ppo_scate`` baseline's extra input.

:func:`scate_channels` is an ``extra_channels`` factory (see
:func:`scate_model.rl.agent.resolve_extra_channels`): ``TrainConfig.extra_channels =
"scate_model.rl.scate_channels:scate_channels"`` gives the policy, next to the BEV height grid,
what the SMPPI navigator plans on, from the vehicle's shipped ScaTE checkpoint:

- ``scate_score``: the classification head's normal score of the cell, in [0, 1] (traversable
  at >= 0.5); 0 where the map has not seen the cell;
- ``scate_known``: 1 where the map has seen (or filled) the cell, else 0, so that the policy can
  tell "unseen" from "non-traversable";
- ``scate_force``: the regression heads' expected peak vertical wheel force on the cell, at the
  vehicle's current speed and heading, as a multiple of the static wheel load, mean over the
  wheels, divided by ``force_full_scale`` (clipped to [0, 1]); 0 where unseen.

The channels come from a :class:`~scate_model.nav.costmap.CostMap` (the same fusion as
:class:`~scate_model.nav.agents.SMPPIAgent`: the map keeps what it has seen, perception every
``perception_every`` control steps, 2 Hz by default at the env's 10 Hz) read at the BEV cell
centres. The BEV frame (:mod:`scate_gym.observations`) is the heading frame (x forward along the
chassis yaw, y left) when ``BevConfig.level`` is set; without it, it is the chassis frame, which
this module approximates by the heading frame (the two differ by the roll and pitch only).

The hook has a ``reset()`` that :class:`~scate_gym.observations.BevEncoder` calls at every env
reset (and :class:`~scate_model.rl.agent.RLAgent` at every agent reset): the map of one episode
never leaks into the next.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scate_gym.observations import BevConfig, BevEncoder
from scate_gym.vehicle import VehicleSpec
from scate_model.learn.protocol import TraversabilityPredictor
from scate_model.nav.costmap import CostMap, CostMapConfig

__all__ = ["CHANNELS", "ScateChannels", "scate_channels"]

CHANNELS = ("scate_score", "scate_known", "scate_force")
"""Channel names, in the order the hook returns them."""


class ScateChannels:
    """The hook ``(obs, info) -> (3, H, W)`` float32 in [0, 1] (see the module docstring).

    Args:
        bev: the BEV grid the channels are sampled on.
        vehicle: the vehicle whose model fills the map (must be the predictor's).
        predictor: a :class:`TraversabilityPredictor`; default: the shipped checkpoint of
            ``model`` for ``vehicle`` (``checkpoint`` overrides the path).
        checkpoint: path of a ``scate_model.learn.predictor.Predictor`` checkpoint.
        model: which shipped model (``scate``, ``svdd``, ``soft_svdd``, ``nnpu``).
        perception_every: control steps between map updates (>= 1).
        costmap: :class:`CostMapConfig` (or mapping) of the map; default 48 m at 0.25 m, which
            holds the default 32 m BEV grid wherever the vehicle is in the window.
        force_full_scale: expected peak force / static load that maps to 1 in ``scate_force``.

    Raises:
        ValueError: no vehicle, a predictor of another vehicle or wheel count, bad numbers.
        FileNotFoundError: the shipped checkpoint is missing.
    """

    def __init__(
        self,
        bev: BevConfig,
        vehicle: VehicleSpec | None,
        *,
        predictor: TraversabilityPredictor | None = None,
        checkpoint: str | Path | None = None,
        model: str = "scate",
        perception_every: int = 5,
        costmap: CostMapConfig | dict[str, Any] | None = None,
        force_full_scale: float = 4.0,
    ) -> None:
        if vehicle is None:
            raise ValueError("ScaTE cost channels need the vehicle (its checkpoint fills the map)")
        if perception_every < 1:
            raise ValueError(f"perception_every must be >= 1, got {perception_every}")
        if not (math.isfinite(force_full_scale) and force_full_scale > 0):
            raise ValueError(f"force_full_scale must be > 0, got {force_full_scale!r}")
        self.checkpoint: Path | None = None
        """The checkpoint file the predictor was loaded from (``None``: a predictor given)."""
        if predictor is None:
            from scate_model.learn.shipped import require_checkpoint
            from scate_model.nav.agents import load_predictor

            path = require_checkpoint(vehicle.name, model, checkpoint)
            predictor = load_predictor(path, vehicle.name)
            self.checkpoint = Path(path)
        if predictor.vehicle != vehicle.name or predictor.num_wheels != vehicle.num_wheels:
            raise ValueError(
                f"predictor is for {predictor.vehicle!r} ({predictor.num_wheels} wheels), "
                f"the policy drives {vehicle.name!r} ({vehicle.num_wheels} wheels)"
            )
        self.predictor = predictor
        self.vehicle = vehicle
        self.perception_every = int(perception_every)
        self.force_full_scale = float(force_full_scale)
        self.static_load_n = vehicle.static_wheel_load_n
        self.costmap = CostMap(
            CostMapConfig(size_m=48.0) if costmap is None else costmap,
            feature_dim=int(predictor.feature_dim),
        )
        self.centres_m = BevEncoder(bev).cell_centers_m()
        """(H, W, 2) BEV-frame cell centres [m]."""
        self.skipped_scans = 0
        """Scans the network could not process (too few points) since the last reset."""
        self._steps = 0
        self._force: torch.Tensor | None = None

    def reset(self) -> None:
        """Forget the map (a new episode)."""
        self.costmap.reset()
        self._steps = 0
        self._force = None
        self.skipped_scans = 0

    def _perceive(self, obs: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None:
        from scate_model.learn.predictor import PredictionError

        if "lidar_points_world" not in info:
            raise ValueError(
                "ScaTE cost channels need info['lidar_points_world']: make the env with a LiDAR"
            )
        pts = np.asarray(info["lidar_points_world"], dtype=np.float32)
        mask = obs.get("mask")
        try:
            self.costmap.integrate(self.predictor, pts, mask)
        except PredictionError:
            self.skipped_scans += 1  # too sparse a scan: keep the map as it was

    def __call__(self, obs: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> np.ndarray:
        """``(3, H, W)`` float32 channels :data:`CHANNELS` for one env step.

        Raises:
            ValueError: ``info`` lacks the pose (``position_m``, ``rpy_rad``) or the LiDAR.
        """
        if "position_m" not in info or "rpy_rad" not in info:
            raise ValueError(
                "ScaTE cost channels need the env's info (position_m, rpy_rad, lidar_points_world)"
            )
        pos = np.asarray(info["position_m"], dtype=np.float64).reshape(-1)[:2]
        yaw = float(np.asarray(info["rpy_rad"], dtype=np.float64).reshape(-1)[2])
        h, w = self.centres_m.shape[:2]
        if not (np.isfinite(pos).all() and math.isfinite(yaw)):
            return np.zeros((len(CHANNELS), h, w), dtype=np.float32)  # diverged physics
        c, s = math.cos(yaw), math.sin(yaw)
        bx, by = self.centres_m[..., 0], self.centres_m[..., 1]
        xy = torch.as_tensor(
            np.stack([pos[0] + c * bx - s * by, pos[1] + s * bx + c * by], axis=-1)
        )
        if self._steps == 0:
            self.costmap.reset(pos)
        if self._steps % self.perception_every == 0:
            self.costmap.recentre(pos)
            self._perceive(obs, info)
            self._update_force(xy, info, yaw)
        self._steps += 1
        look = self.costmap.lookup(xy)
        known = look.known
        out = np.zeros((len(CHANNELS), h, w), dtype=np.float32)
        out[0] = torch.where(known, look.score, torch.zeros(())).numpy()
        out[1] = known.numpy()
        if self._force is not None:
            out[2] = torch.where(known, self._force[look.index], torch.zeros(())).numpy()
        return np.nan_to_num(np.clip(out, 0.0, 1.0), nan=0.0)

    def _update_force(self, xy: torch.Tensor, info: Mapping[str, Any], yaw: float) -> None:
        """Cache ``scate_force`` on the known map cells under the BEV grid ``xy`` (H, W, 2)
        world [m]: mean over wheels of the expected peak force / static load / full scale, at
        the current speed and heading. Cells the grid reaches before the next perception read
        0 until then (the head runs at the perception rate, not every step)."""
        cm = self.costmap
        self._force = torch.zeros(cm.n * cm.n, dtype=cm.dtype)
        if not cm.feature_dim:
            return
        look = cm.lookup(xy)
        cells = torch.unique(look.index[look.known])
        if len(cells) == 0:
            return
        feats = cm.features_at(cells)
        m, nw = len(feats), self.vehicle.num_wheels
        v = np.asarray(info.get("body_velocity_mps", [0.0, 0.0]), dtype=np.float64).reshape(-1)
        speed = float(np.linalg.norm(v[:2])) if np.isfinite(v[:2]).all() else 0.0
        mean, _ = self.predictor.wheel_force(
            feats.repeat(nw, 1),
            torch.full((m * nw,), speed, dtype=feats.dtype),
            torch.full((m * nw,), yaw, dtype=feats.dtype),
            torch.arange(nw).repeat_interleave(m),
        )
        ratio = mean.reshape(nw, m).mean(dim=0) / self.static_load_n / self.force_full_scale
        self._force[cells] = torch.nan_to_num(ratio.to(cm.dtype), nan=0.0).clamp(0.0, 1.0)


def scate_channels(bev: BevConfig, vehicle: VehicleSpec | None) -> tuple[ScateChannels, tuple]:
    """The ``extra_channels`` factory of ``rl_ppo_scate``: the shipped ScaTE checkpoint of
    ``vehicle``, perception at 2 Hz; returns ``(hook, CHANNELS)``."""
    return ScateChannels(bev, vehicle), CHANNELS
