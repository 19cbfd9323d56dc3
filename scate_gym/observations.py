"""Fixed-shape observations for learning: an ego-centric bird's-eye grid plus a scaled vector.

:class:`BevEncoder` turns one ``ScaTE-OffRoad-v0`` observation (``points`` ``(N, 3)`` in the
chassis frame, ``mask``, ``state``, ``goal``; see :mod:`scate_gym.env`) into::

    {"bev": uint8 (C, H, W), "vector": float32 (16,)}

which stable-baselines3's ``MultiInputPolicy`` takes as is: ``bev`` is a channel-first image
space (``Box(0, 255, (C, H, W), uint8)``, which SB3 divides by 255 before its CNN), ``vector`` a
flat ``Box``. :class:`BevObservation` is the same encoder as a ``gymnasium`` wrapper. Numpy only.

Grid geometry (the *BEV frame*): origin at the chassis origin, x forward, y left, z up. With
``BevConfig.level`` (default) the points are first rotated by the chassis roll and pitch from
``obs["state"]`` into the *heading frame* (yaw-only, z along gravity), so that heights read
against gravity on slopes; otherwise the chassis frame is used as is. Cell ``(row, col)`` covers

- ``x`` in ``[x_front - (row + 1) * s, x_front - row * s)`` with ``x_front = H * s - behind_m``:
  **row 0 is the farthest ahead, "forward is up"** when the image is shown with row 0 on top;
- ``y`` in ``[y_left - (col + 1) * s, y_left - col * s)`` with ``y_left = W * s / 2``: column 0
  is the farthest left, so the image is a top view (left on the left).

:meth:`BevEncoder.cell_centers_m` gives the ``(H, W, 2)`` cell centres in that frame.

Channels (``BevConfig.channels``, in order; every value is 0 where the cell holds no point):

- ``max_height``, ``min_height``, ``mean_height``: highest / lowest / mean point z in the cell,
  clipped to ``height_range_m`` and mapped linearly onto 1..255 (0 = empty);
- ``height_spread``: max - min height, ``min(spread / spread_max_m, 1) * 255``;
- ``seen``: 255 where the cell holds at least one LiDAR return (free space the sensor cannot
  tell from unobserved space stays 0);
- ``density``: ``min(count / density_saturation, 1) * 255``.

Extra channels (e.g. ScaTE cost-map channels from a checkpoint) come from a hook
``extra_channels(obs, info) -> (C_extra, H, W) float32`` with values in ``[0, 1]``, computed on
the grid of :meth:`BevEncoder.cell_centers_m` (BEV frame; ``info`` carries the world pose
``position_m`` / ``rpy_rad`` to map it to the world). They are appended after the built-in
channels, NaN/inf read as 0, values are clipped to ``[0, 1]`` and quantised to ``round(v * 255)``.
A hook that keeps state across steps (a map) may have a ``reset()`` method:
:meth:`BevEncoder.reset` calls it, and :class:`BevObservation` does so at every env reset.
``extra_channel_names`` declares them (their count fixes the observation shape; the names go into
:meth:`BevEncoder.layout`, so a policy trained with other extra channels is refused on load).
For training, ``scate_model.rl.train.TrainConfig.extra_channels`` names a factory of such a hook
by import string (see ``scate_model.rl.agent.resolve_extra_channels``), so that vector-env
workers and a reloaded policy build the same hook: this is how ScaTE cost-map channels from a
checkpoint plug in.

Vector (``VECTOR_FIELDS``, each clipped to ``±vector_clip``): body velocity / velocity scale (3),
body angular velocity / rate scale (3), roll and pitch [rad] (2), IMU specific force / accel
scale (3), steering (1, in [-1, 1]), goal bearing in the heading frame as (cos, sin) (2; (1, 0)
at the goal), goal distance / ``goal_scale_m`` (1), ``min(distance, goal_near_m) /
goal_near_m`` (1).

Scan rate (``BevConfig.scan_every = k``, default 1): the encoder grids a scan at its reset call
and every k-th call after; the calls between grid that scan's valid world-frame points
(``info["lidar_points_world"]``) brought into the current BEV frame by ``info``'s
``position_m`` / ``rpy_rad`` and ``obs["state"]``'s roll and pitch. The grid depends only on the
scans at those calls, so it is the same whether the env scans every step (the benchmark) or only
every k steps (training, ``EnvConfig.lidar_every = k``). ``scan_every`` other than 1 is part of
:meth:`BevEncoder.layout`.

No output is ever NaN: non-finite inputs are dropped (points) or read as 0 (vector, hook).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from scate_gym.config import (
    Bound,
    at_least,
    check_bounds,
    finite,
    from_dict,
    non_negative,
    positive,
)
from scate_gym.rotation import level_rotation, rpy_matrix

__all__ = [
    "BEV_CHANNELS",
    "LAYOUT_VERSION",
    "VECTOR_FIELDS",
    "BevConfig",
    "BevEncoder",
    "BevObservation",
    "ExtraChannels",
    "layout_diff",
    "make_bev_config",
    "world_to_chassis",
]

LAYOUT_VERSION = 1
"""Bumped whenever the meaning of an observation value changes; part of :meth:`layout`."""

BEV_CHANNELS = (
    "max_height",
    "min_height",
    "mean_height",
    "height_spread",
    "seen",
    "density",
)
"""Built-in grid channels :class:`BevConfig` may select."""

VECTOR_FIELDS = (
    "vx",
    "vy",
    "vz",
    "wx",
    "wy",
    "wz",
    "roll",
    "pitch",
    "ax",
    "ay",
    "az",
    "steer",
    "goal_cos",
    "goal_sin",
    "goal_distance",
    "goal_near",
)
"""Entries of ``obs["vector"]``, in order (see the module docstring for units and scales)."""

ExtraChannels = Callable[[Mapping[str, np.ndarray], Mapping[str, Any]], np.ndarray]
"""``(obs, info) -> (C_extra, H, W)`` float32 in ``[0, 1]`` on the BEV grid."""


@dataclass(frozen=True)
class BevConfig:
    """Grid geometry, channels and vector scales of :class:`BevEncoder`."""

    cells: tuple[int, int] = (64, 64)
    """Grid size (H rows along x, W columns along y) [cells]."""
    cell_size_m: float = 0.5
    """Side of a square cell [m]."""
    behind_m: float = 8.0
    """How far the grid reaches behind the chassis origin [m]; it reaches
    ``H * cell_size_m - behind_m`` ahead and ``W * cell_size_m / 2`` to each side."""
    height_range_m: tuple[float, float] = (-3.0, 3.0)
    """Heights (BEV-frame z) mapped onto 1..255; values outside are clipped [m]."""
    spread_max_m: float = 2.0
    """Height spread that saturates ``height_spread`` [m]."""
    density_saturation: int = 8
    """Point count that saturates ``density``."""
    channels: tuple[str, ...] = ("max_height", "min_height", "height_spread", "seen")
    """Built-in channels, in order; a subset of :data:`BEV_CHANNELS`."""
    level: bool = True
    """Rotate the points by the chassis roll and pitch into the heading frame first."""
    velocity_scale_mps: float = 10.0
    rate_scale_radps: float = 2.0
    accel_scale_mps2: float = 9.81
    goal_scale_m: float = 50.0
    goal_near_m: float = 10.0
    vector_clip: float = 5.0
    """Every vector entry is clipped to ``±vector_clip``."""
    scan_every: int = 1
    """Grid a LiDAR scan every ``scan_every`` encoder calls (counted from :meth:`BevEncoder.reset`,
    the reset's observation being call 0); the calls between grid the last gridded scan's
    world-frame points re-expressed in the current chassis frame (:func:`world_to_chassis`,
    from ``info``'s ``lidar_points_world``, ``position_m`` and ``rpy_rad``). The same grid
    whether the env scans every step (the benchmark) or only every ``scan_every`` steps
    (``EnvConfig.lidar_every``, training): what a policy sees does not depend on the env's
    sensor rate."""

    BOUNDS: ClassVar[dict[str, Bound]] = {
        "cells": at_least(8),
        "cell_size_m": positive(),
        "behind_m": non_negative(),
        # any finite (low, high) with low < high is a valid height window
        "height_range_m": finite(),
        "spread_max_m": positive(),
        "density_saturation": at_least(1),
        "velocity_scale_mps": positive(),
        "rate_scale_radps": positive(),
        "accel_scale_mps2": positive(),
        "goal_scale_m": positive(),
        "goal_near_m": positive(),
        "vector_clip": positive(),
        "scan_every": at_least(1),
    }
    """Accepted values of each numeric field (:func:`scate_gym.config.check_bounds`)."""

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)
        if len(self.cells) != 2 or len(self.height_range_m) != 2:
            raise ValueError(
                f"cells and height_range_m must be pairs, got {self.cells}, {self.height_range_m}"
            )
        h = self.cells[0]
        if not 0.0 <= self.behind_m < h * self.cell_size_m:
            raise ValueError(
                f"behind_m must be in [0, cells[0] * cell_size_m = {h * self.cell_size_m}), "
                f"got {self.behind_m}"
            )
        lo, hi = self.height_range_m
        if not lo < hi:
            raise ValueError(f"height_range_m must be (low, high) with low < high, got {lo, hi}")
        if not self.channels:
            raise ValueError(f"channels must name at least one of {list(BEV_CHANNELS)}")
        unknown = [c for c in self.channels if c not in BEV_CHANNELS]
        if unknown:
            raise ValueError(
                f"unknown channel(s) {unknown}; valid channels are {list(BEV_CHANNELS)}"
            )
        if len(set(self.channels)) != len(self.channels):
            raise ValueError(f"channels repeat a name: {list(self.channels)}")

    def as_dict(self) -> dict[str, Any]:
        """JSON-able fields (tuples as lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))


def make_bev_config(config: BevConfig | Mapping[str, Any] | None = None) -> BevConfig:
    """A :class:`BevConfig` from a config, a mapping of its fields (strict: unknown keys are
    rejected, naming the valid ones) or ``None`` (the defaults)."""
    if config is None:
        return BevConfig()
    if isinstance(config, BevConfig):
        return config
    if isinstance(config, Mapping):
        return from_dict(BevConfig, config, where="bev")
    raise ValueError(f"bev config must be a BevConfig, a mapping or None, got {config!r}")


def world_to_chassis(
    points_world: np.ndarray, hit: np.ndarray, position_m: np.ndarray, rpy_rad: np.ndarray
) -> np.ndarray:
    """World-frame points ``(N, 3)`` [m] in the chassis frame of the pose ``position_m`` (3,)
    [m], ``rpy_rad`` (3,) [rad] (:func:`~scate_gym.rotation.rpy_matrix`): ``R^T (p - position)``,
    ``(N, 3)`` float32, rows where ``hit`` (N,) is false set to 0. The env's held scan
    (``EnvConfig.lidar_every``) and :class:`BevEncoder`'s (``BevConfig.scan_every``) both use it,
    so the two agree bit for bit."""
    mask = np.asarray(hit).astype(bool)
    rot = rpy_matrix(*(float(v) for v in np.asarray(rpy_rad, np.float64).reshape(3)))
    offset = np.asarray(points_world)[mask].astype(np.float64)
    offset -= np.asarray(position_m, np.float64).reshape(1, 3)
    out = np.zeros((len(mask), 3), dtype=np.float32)
    # einsum, not a BLAS matmul (see OffRoadEnv._observe).
    out[mask] = np.einsum("nj,ji->ni", offset, rot)
    return out


class BevEncoder:
    """Raw env observation -> ``{"bev": (C, H, W) uint8, "vector": (16,) float32}``.

    See the module docstring for the grid geometry, channels and vector entries.

    Args:
        config: :class:`BevConfig`, a mapping of its fields, or ``None`` (defaults).
        extra_channels: optional hook ``(obs, info) -> (C_extra, H, W)`` float32 in ``[0, 1]``.
        extra_channel_names: one name per extra channel; required with ``extra_channels``.

    Raises:
        ValueError: a bad config, or a hook without names (or names without a hook).
    """

    def __init__(
        self,
        config: BevConfig | Mapping[str, Any] | None = None,
        *,
        extra_channels: ExtraChannels | None = None,
        extra_channel_names: tuple[str, ...] | list[str] = (),
    ) -> None:
        self.config = cfg = make_bev_config(config)
        names = tuple(str(n) for n in extra_channel_names)
        if (extra_channels is None) != (not names):
            raise ValueError(
                "extra_channels and extra_channel_names go together: give the hook and one "
                f"name per channel it returns (got hook={extra_channels!r}, names={list(names)})"
            )
        clash = sorted(set(names) & set(cfg.channels)) or (
            sorted({n for n in names if names.count(n) > 1})
        )
        if clash:
            raise ValueError(f"extra channel names must be new and unique, repeated: {clash}")
        self.extra_channels = extra_channels
        self.extra_channel_names = names
        self._calls = 0
        self._held: np.ndarray | None = None
        """(M, 3) float64 valid world points of the last gridded scan (``scan_every`` > 1)."""
        self.channel_names: tuple[str, ...] = cfg.channels + names
        h, w = cfg.cells
        self.shape: tuple[int, int, int] = (len(self.channel_names), h, w)
        self.x_front_m = h * cfg.cell_size_m - cfg.behind_m
        self.y_left_m = w * cfg.cell_size_m / 2.0
        clip = np.float32(cfg.vector_clip)
        self.observation_space = spaces.Dict(
            {
                "bev": spaces.Box(0, 255, self.shape, np.uint8),
                "vector": spaces.Box(-clip, clip, (len(VECTOR_FIELDS),), np.float32),
            }
        )

    # ---------------------------------------------------------------- geometry
    def reset(self) -> None:
        """Start a new episode: calls the extra-channel hook's ``reset()`` if it has one (a
        hook that keeps a map, e.g. the ScaTE cost channels, forgets it) and forgets the held
        scan (``BevConfig.scan_every``)."""
        self._calls = 0
        self._held = None
        reset = getattr(self.extra_channels, "reset", None)
        if callable(reset):
            reset()

    def cell_of(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) int64 arrays of the cells holding BEV-frame points ``(x_m, y_m)``; -1 in
        both where a point lies outside the grid."""
        s = self.config.cell_size_m
        h, w = self.config.cells
        row = np.floor((self.x_front_m - np.asarray(x_m, np.float64)) / s)
        col = np.floor((self.y_left_m - np.asarray(y_m, np.float64)) / s)
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        return np.where(inside, row, -1).astype(np.int64), np.where(inside, col, -1).astype(
            np.int64
        )

    def cell_centers_m(self) -> np.ndarray:
        """``(H, W, 2)`` float64 BEV-frame (x, y) of every cell centre [m]."""
        s = self.config.cell_size_m
        h, w = self.config.cells
        x = self.x_front_m - (np.arange(h) + 0.5) * s
        y = self.y_left_m - (np.arange(w) + 0.5) * s
        xx, yy = np.meshgrid(x, y, indexing="ij")
        return np.stack([xx, yy], axis=-1)

    def layout(self) -> dict[str, Any]:
        """JSON-able description of the observation (stored with a trained policy and compared
        on load by :func:`layout_diff`)."""
        return {
            "version": LAYOUT_VERSION,
            "bev": {
                "shape": list(self.shape),
                "dtype": "uint8",
                "channels": list(self.channel_names),
                "extra_channels": list(self.extra_channel_names),
                "frame": "heading" if self.config.level else "chassis",
                "orientation": "row 0 farthest ahead (forward up), column 0 farthest left",
            },
            "vector": {
                "shape": [len(VECTOR_FIELDS)],
                "dtype": "float32",
                "fields": list(VECTOR_FIELDS),
            },
            "config": self._layout_config(),
        }

    def _layout_config(self) -> dict[str, Any]:
        """``config.as_dict()`` without ``scan_every`` when it is 1: a layout saved before that
        field existed (a policy gridding every scan) still matches."""
        config = self.config.as_dict()
        if config["scan_every"] == 1:
            del config["scan_every"]
        return config

    # ---------------------------------------------------------------- encoding
    def bev_frame_points(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """``(M, 3)`` float64 valid, finite LiDAR points in the BEV frame [m]."""
        mask = np.asarray(obs["mask"]).astype(bool)
        pts = np.asarray(obs["points"])[mask].astype(np.float64)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if self.config.level and len(pts):
            roll, pitch = (float(v) for v in np.asarray(obs["state"], np.float64)[6:8])
            if math.isfinite(roll) and math.isfinite(pitch):
                # einsum, not a BLAS matmul (see OffRoadEnv._observe: spinning BLAS threads
                # slow the next numba ray cast).
                pts = np.einsum("nj,ij->ni", pts, level_rotation(roll, pitch))
        return pts

    def grid(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """The built-in channels, ``(len(config.channels), H, W)`` uint8."""
        return self.grid_of_points(self.bev_frame_points(obs))

    def grid_of_points(self, pts: np.ndarray) -> np.ndarray:
        """The built-in channels of BEV-frame points ``(M, 3)`` [m] (finite),
        ``(len(config.channels), H, W)`` uint8."""
        cfg = self.config
        h, w = cfg.cells
        row, col = self.cell_of(pts[:, 0], pts[:, 1])
        keep = row >= 0
        idx = row[keep] * w + col[keep]
        lo, hi = cfg.height_range_m
        z = np.clip(pts[keep, 2], lo, hi)
        count = np.bincount(idx, minlength=h * w)
        seen = count > 0
        out = np.zeros((len(cfg.channels), h * w), dtype=np.uint8)
        zmax = zmin = None
        if {"max_height", "height_spread"} & set(cfg.channels):
            zmax = np.full(h * w, lo)
            np.maximum.at(zmax, idx, z)
        if {"min_height", "height_spread"} & set(cfg.channels):
            zmin = np.full(h * w, hi)
            np.minimum.at(zmin, idx, z)

        def height(values: np.ndarray) -> np.ndarray:
            q = 1.0 + np.rint((values - lo) / (hi - lo) * 254.0)
            return np.where(seen, q, 0.0)

        for k, name in enumerate(cfg.channels):
            if name == "max_height":
                assert zmax is not None
                value = height(zmax)
            elif name == "min_height":
                assert zmin is not None
                value = height(zmin)
            elif name == "mean_height":
                mean = np.bincount(idx, weights=z, minlength=h * w) / np.maximum(count, 1)
                value = height(mean)
            elif name == "height_spread":
                assert zmax is not None and zmin is not None
                spread = np.where(seen, zmax - zmin, 0.0)
                value = np.rint(np.minimum(spread / cfg.spread_max_m, 1.0) * 255.0)
            elif name == "seen":
                value = np.where(seen, 255.0, 0.0)
            else:  # density
                value = np.rint(np.minimum(count / cfg.density_saturation, 1.0) * 255.0)
            out[k] = np.clip(value, 0, 255).astype(np.uint8)
        return out.reshape(len(cfg.channels), h, w)

    def extra(self, obs: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> np.ndarray:
        """The hook's channels, ``(C_extra, H, W)`` uint8 (empty when there is no hook).

        Raises:
            ValueError: the hook returned another shape than ``(C_extra, H, W)``.
        """
        h, w = self.config.cells
        n = len(self.extra_channel_names)
        if self.extra_channels is None:
            return np.zeros((0, h, w), dtype=np.uint8)
        value = np.asarray(self.extra_channels(obs, info), dtype=np.float64)
        if value.shape != (n, h, w):
            raise ValueError(
                f"extra_channels returned shape {value.shape}; expected {(n, h, w)} "
                f"(one channel per name in {list(self.extra_channel_names)} on the "
                f"{h}x{w} BEV grid)"
            )
        value = np.clip(np.nan_to_num(value, nan=0.0, posinf=0.0, neginf=0.0), 0.0, 1.0)
        return np.rint(value * 255.0).astype(np.uint8)

    def vector(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """``(16,)`` float32 scaled state and goal (:data:`VECTOR_FIELDS`)."""
        cfg = self.config
        state = np.nan_to_num(np.asarray(obs["state"], np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        gx, gy = np.nan_to_num(np.asarray(obs["goal"], np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        dist = math.hypot(gx, gy)
        bearing = (gx / dist, gy / dist) if dist > 1e-6 else (1.0, 0.0)
        vec = np.concatenate(
            [
                state[0:3] / cfg.velocity_scale_mps,
                state[3:6] / cfg.rate_scale_radps,
                state[6:8],
                state[8:11] / cfg.accel_scale_mps2,
                state[11:12],
                bearing,
                [dist / cfg.goal_scale_m, min(dist, cfg.goal_near_m) / cfg.goal_near_m],
            ]
        )
        return np.clip(vec, -cfg.vector_clip, cfg.vector_clip).astype(np.float32)

    def __call__(
        self, obs: Mapping[str, np.ndarray], info: Mapping[str, Any] | None = None
    ) -> dict[str, np.ndarray]:
        """Encode one raw observation (and its ``info``, for the extra-channel hook).

        Raises:
            ValueError: ``obs`` has no LiDAR points (an env made with ``lidar=None``).
        """
        missing = [k for k in ("points", "mask", "state", "goal") if k not in obs]
        if missing:
            raise ValueError(
                f"the BEV observation needs obs keys points, mask, state, goal; missing "
                f"{missing} (make the env with a LiDAR, not lidar=None)"
            )
        bev = self.grid_of_points(self._scan_points(obs, info))
        if self.extra_channels is not None:
            bev = np.concatenate([bev, self.extra(obs, info or {})], axis=0)
        return {"bev": bev, "vector": self.vector(obs)}

    def _scan_points(
        self, obs: Mapping[str, np.ndarray], info: Mapping[str, Any] | None
    ) -> np.ndarray:
        """The BEV-frame points to grid: ``obs``'s, or at the calls between scans
        (``BevConfig.scan_every``) the held scan's valid world points brought into the current
        BEV frame by the pose in ``info`` and the roll and pitch in ``obs["state"]``."""
        k = self.config.scan_every
        call = self._calls
        self._calls += 1
        if k == 1:
            return self.bev_frame_points(obs)
        info = info or {}
        if call % k == 0:
            if "lidar_points_world" not in info:
                raise ValueError(
                    f"BevConfig.scan_every = {k} needs the env's info with lidar_points_world "
                    "(pass info to the encoder)"
                )
            world = np.asarray(info["lidar_points_world"])[np.asarray(obs["mask"]).astype(bool)]
            world = world.astype(np.float64)
            self._held = world[np.isfinite(world).all(axis=1)]
            return self.bev_frame_points(obs)
        if self._held is None:
            return self.bev_frame_points(obs)  # no scan gridded since the reset
        missing = [key for key in ("position_m", "rpy_rad") if key not in info]
        if missing:
            raise ValueError(
                f"BevConfig.scan_every = {k} needs the env's info with position_m and rpy_rad; "
                f"missing {missing}"
            )
        pos = np.nan_to_num(np.asarray(info["position_m"], np.float64).reshape(3))
        rpy = np.nan_to_num(np.asarray(info["rpy_rad"], np.float64).reshape(3))
        to_bev = rpy_matrix(*rpy).T  # world -> chassis
        if self.config.level:
            roll, pitch = np.nan_to_num(np.asarray(obs["state"], np.float64)[6:8])
            to_bev = level_rotation(float(roll), float(pitch)) @ to_bev
        # einsum, not a BLAS matmul (see OffRoadEnv._observe).
        return np.einsum("nj,ij->ni", self._held - pos, to_bev)


class BevObservation(gym.Wrapper):
    """``ScaTE-OffRoad-v0`` with the :class:`BevEncoder` observation (actions, rewards and
    ``info`` unchanged). Keywords are those of :class:`BevEncoder`.

    Raises:
        ValueError: the env has no LiDAR (its observation space lacks ``points``/``mask``).
    """

    def __init__(
        self,
        env: gym.Env,
        config: BevConfig | Mapping[str, Any] | None = None,
        *,
        extra_channels: ExtraChannels | None = None,
        extra_channel_names: tuple[str, ...] | list[str] = (),
    ) -> None:
        super().__init__(env)
        space = env.observation_space
        keys = set(space.spaces) if isinstance(space, spaces.Dict) else set()
        missing = sorted({"points", "mask", "state", "goal"} - keys)
        if missing:
            raise ValueError(
                f"BevObservation needs an env observation with points, mask, state, goal; "
                f"missing {missing} (make the env with a LiDAR, not lidar=None)"
            )
        self.encoder = BevEncoder(
            config, extra_channels=extra_channels, extra_channel_names=extra_channel_names
        )
        self.observation_space = self.encoder.observation_space

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.encoder.reset()
        return self.encoder(obs, info), info

    def step(
        self, action: Any
    ) -> tuple[dict[str, np.ndarray], SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.encoder(obs, info), reward, terminated, truncated, info


def layout_diff(saved: Mapping[str, Any], wanted: Mapping[str, Any], prefix: str = "") -> list[str]:
    """Dotted keys where two :meth:`BevEncoder.layout` dicts differ, each as
    ``"key: saved X, wanted Y"``; empty when they agree."""
    saved = json.loads(json.dumps(saved))
    wanted = json.loads(json.dumps(wanted))
    out: list[str] = []
    for key in sorted(set(saved) | set(wanted)):
        name = f"{prefix}{key}"
        a, b = saved.get(key, "<absent>"), wanted.get(key, "<absent>")
        if isinstance(a, dict) and isinstance(b, dict):
            out.extend(layout_diff(a, b, prefix=f"{name}."))
        elif a != b:
            out.append(f"{name}: saved {a!r}, wanted {b!r}")
    return out
