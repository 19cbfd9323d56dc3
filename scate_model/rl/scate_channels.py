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

Training only: a per-terrain prediction cache. The training env
(:func:`scate_model.rl.envs.make_env`) calls :meth:`ScateChannels.set_terrain` with the pooled
terrain's seed at every reset; a perception whose scan falls at least ``cache_min_hit`` (by
points) into map cells that an earlier forward pass on the same terrain predicted skips the
network and inserts those cells' cached features and scores (points in cells not cached yet are
left out of that perception). The map of each episode still starts empty and holds only what the
episode's own scans covered: what the cache changes is that a cell's score and features come
from the first viewpoint any episode predicted it from, not the current one. At test time
(:class:`~scate_model.rl.agent.RLAgent`, the benchmark) nothing calls ``set_terrain`` and every
perception runs the network, as before; the layout and the channels' meaning are the same.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scate_gym.observations import BevConfig, BevEncoder
from scate_gym.vehicle import VehicleSpec
from scate_model.learn.protocol import TraversabilityPredictor
from scate_model.nav.costmap import CostMap, CostMapConfig

__all__ = ["CHANNELS", "ScateChannels", "TerrainCache", "scate_channels"]

CHANNELS = ("scate_score", "scate_known", "scate_force")
"""Channel names, in the order the hook returns them."""


class TerrainCache:
    """Per-cell features and scores predicted on one terrain, keyed by world cell.

    Cells are ``cell_size_m`` squares on the world grid ``floor(x / s), floor(y / s)`` (the
    cost map's cell size); each holds the mean feature ``(d,)`` and score of the points of the
    forward pass that first predicted it.
    """

    def __init__(self, cell_size_m: float, feature_dim: int) -> None:
        self.cell_size_m = float(cell_size_m)
        self.keys = np.zeros(0, dtype=np.int64)
        """Sorted cell keys."""
        self.values = np.zeros((0, feature_dim + 1), dtype=np.float32)
        """(M, d + 1) features, then the score, of each key."""

    def cell_keys(self, points_world: np.ndarray) -> np.ndarray:
        """(N,) int64 keys of the cells of world points (N, 3) [m]."""
        cell = np.floor(np.asarray(points_world, np.float64)[:, :2] / self.cell_size_m)
        cell = cell.astype(np.int64) + 2**30
        return cell[:, 0] * 2**31 + cell[:, 1]

    def find(self, keys: np.ndarray) -> np.ndarray:
        """(N,) int64 row of each key in :attr:`values`, -1 where not cached."""
        if len(self.keys) == 0:
            return np.full(len(keys), -1, dtype=np.int64)
        pos = np.minimum(np.searchsorted(self.keys, keys), len(self.keys) - 1)
        return np.where(self.keys[pos] == keys, pos, -1)

    def add(self, keys: np.ndarray, features: np.ndarray, scores: np.ndarray) -> None:
        """Cache the per-cell means of per-point ``features`` (N, d) and ``scores`` (N,) for
        the cells not cached yet."""
        cells, inverse = np.unique(keys, return_inverse=True)
        fresh = self.find(cells) < 0
        if not fresh.any():
            return
        count = np.bincount(inverse, minlength=len(cells)).astype(np.float64)
        rows = np.concatenate([features, scores[:, None]], axis=1).astype(np.float64)
        sums = np.zeros((len(cells), rows.shape[1]))
        np.add.at(sums, inverse, rows)
        means = (sums / count[:, None]).astype(np.float32)
        keys_all = np.concatenate([self.keys, cells[fresh]])
        values_all = np.concatenate([self.values, means[fresh]])
        order = np.argsort(keys_all, kind="stable")
        self.keys, self.values = keys_all[order], values_all[order]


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
        cache_min_hit: share of a scan's points in cached cells from which a perception uses
            the terrain cache instead of the network (training only, see the module docstring).
        cache_terrains: terrains whose caches are kept (least recently set dropped first).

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
        cache_min_hit: float = 0.95,
        cache_terrains: int = 4,
    ) -> None:
        if vehicle is None:
            raise ValueError("ScaTE cost channels need the vehicle (its checkpoint fills the map)")
        if perception_every < 1:
            raise ValueError(f"perception_every must be >= 1, got {perception_every}")
        if perception_every % bev.scan_every:
            raise ValueError(
                f"perception_every ({perception_every}) must be a multiple of the BEV's "
                f"scan_every ({bev.scan_every}): the map perceives fresh scans only"
            )
        if not 0.0 < cache_min_hit <= 1.0 or cache_terrains < 1:
            raise ValueError(
                f"cache_min_hit must be in (0, 1] and cache_terrains >= 1, got {cache_min_hit}, "
                f"{cache_terrains}"
            )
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
        self.cache_min_hit = float(cache_min_hit)
        self.cache_terrains = int(cache_terrains)
        self._caches: OrderedDict[Any, TerrainCache] = OrderedDict()
        self._cache: TerrainCache | None = None
        self.forward_passes = 0
        """Perceptions that ran the network (all time)."""
        self.cached_perceptions = 0
        """Perceptions answered from the terrain cache (all time)."""

    def set_terrain(self, key: Any) -> None:
        """Training only: the episodes from now on drive terrain ``key`` (e.g. its seed), whose
        predictions are cached and reused (see the module docstring); ``None``: no cache."""
        if key is None:
            self._cache = None
            return
        cache = self._caches.pop(key, None)
        if cache is None:
            cache = TerrainCache(self.costmap.cell_size_m, self.costmap.feature_dim)
        self._caches[key] = cache
        while len(self._caches) > self.cache_terrains:
            self._caches.popitem(last=False)
        self._cache = cache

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
        cache = self._cache
        if cache is None:
            try:
                self.costmap.integrate(self.predictor, pts, mask)
                self.forward_passes += 1
            except PredictionError:
                self.skipped_scans += 1  # too sparse a scan: keep the map as it was
            return
        keep = np.isfinite(pts).all(axis=1)
        if mask is not None:
            keep &= np.asarray(mask).reshape(-1).astype(bool)
        x0, x1, y0, y1 = self.costmap.extent_m
        keep &= (pts[:, 0] >= x0) & (pts[:, 0] < x1) & (pts[:, 1] >= y0) & (pts[:, 1] < y1)
        pts = np.ascontiguousarray(pts[keep])
        if len(pts) == 0:
            return
        keys = cache.cell_keys(pts)
        rows = cache.find(keys)
        hit = rows >= 0
        if hit.mean() >= self.cache_min_hit:
            values = torch.as_tensor(cache.values[rows[hit]])
            self.costmap.insert(pts[hit], values[:, :-1], values[:, -1])
            self.cached_perceptions += 1
            return
        try:
            features, scores = self.predictor.encode(pts)
        except PredictionError:
            self.skipped_scans += 1
            return
        self.forward_passes += 1
        self.costmap.insert(pts, features, scores)
        cache.add(
            keys,
            torch.as_tensor(features).detach().cpu().numpy().reshape(len(pts), -1),
            torch.as_tensor(scores).detach().cpu().numpy().reshape(-1),
        )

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
