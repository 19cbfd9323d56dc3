"""Spinning LiDAR: configurable channels, horizontal resolution, vertical field of view, range,
mount pose and range noise.

Frames: the sensor frame is the mount frame on the chassis (x forward, y left, z up, rotated by
``mount_rpy_deg``). Rays are ordered channel-major: ray ``c * horizontal_resolution + h`` has
elevation ``elevations_rad[c]`` (lowest first) and azimuth ``2 pi h / horizontal_resolution``
counter-clockwise from the sensor x axis. A scan is instantaneous (no motion distortion).

Engines (``LidarConfig.engine``) differ only in how they find what each ray hits:

- ``"numba"`` (default): :mod:`scate_gym.raycast`, a caster built for this scene kind (height
  field plus obstacle primitives), parallel on all cores, about ten times faster than
  ``rayTestBatch`` and agreeing with it on over 99.9 % of rays (a ray that grazes an obstacle
  within about a millimetre may differ). It casts against the terrain and obstacles only, so the
  vehicle never sees itself. The kernels compile on first use and are cached on disk.
- ``"pybullet"``: the reference, PyBullet's ``rayTestBatch`` in chunks below its 16,384-ray
  limit (a batch of exactly 16,384 comes back short, or empty with numpy input). The vehicle's
  own body is in a collision group that the rays do not see.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from scate_gym.config import (
    Bound,
    at_least,
    between,
    check_bounds,
    finite,
    from_dict,
    non_negative,
    positive,
)
from scate_gym.raycast import HeightfieldScene
from scate_gym.rotation import rpy_matrix
from scate_gym.semantics import NO_HIT
from scate_gym.terrain import Terrain
from scate_gym.world import ENV_GROUP, World

__all__ = ["LIDAR_PRESETS", "Lidar", "LidarConfig", "LidarScan", "make_lidar_config"]

RAY_BATCH_LIMIT = 16383
"""Largest ``rayTestBatch`` call that PyBullet answers completely."""


@dataclass(frozen=True)
class LidarConfig:
    """A spinning LiDAR."""

    channels: int = 32
    """Number of laser channels (rows)."""
    horizontal_resolution: int = 512
    """Rays per channel over one 360 deg revolution."""
    vertical_fov_deg: tuple[float, float] = (-25.0, 15.0)
    """(lowest, highest) channel elevation [deg], channels spread evenly in between."""
    max_range_m: float = 60.0
    min_range_m: float = 0.3
    range_noise_std_m: float = 0.0
    """Standard deviation of Gaussian range noise on hits [m]."""
    mount_xyz_m: tuple[float, float, float] | None = None
    """Sensor origin in the chassis frame [m]; ``None``: the vehicle spec's LiDAR mount."""
    mount_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Sensor orientation relative to the chassis (roll, pitch, yaw) [deg]."""
    engine: Literal["numba", "pybullet"] = "numba"
    """Ray-casting engine: ``"numba"`` (:mod:`scate_gym.raycast`) or ``"pybullet"``
    (``rayTestBatch``, the reference)."""

    BOUNDS: ClassVar[dict[str, Bound]] = {
        "channels": at_least(1),
        "horizontal_resolution": at_least(1),
        "vertical_fov_deg": between(-90.0, 90.0),
        "max_range_m": positive(),
        "min_range_m": non_negative(),
        "range_noise_std_m": non_negative(),
        # a mount position and orientation anywhere on (or off) the chassis is a valid sensor
        "mount_xyz_m": finite(none="the vehicle spec's LiDAR mount"),
        "mount_rpy_deg": finite(),
    }
    """Accepted values of each numeric field (:func:`scate_gym.config.check_bounds`)."""

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)
        if len(self.vertical_fov_deg) != 2:
            raise ValueError(
                f"vertical_fov_deg must be (lowest, highest) [deg], got {self.vertical_fov_deg}"
            )
        lo, hi = self.vertical_fov_deg
        if not -90.0 <= lo <= hi <= 90.0:
            raise ValueError(
                f"vertical_fov_deg must satisfy -90 <= low <= high <= 90, got {lo, hi}"
            )
        if not 0.0 <= self.min_range_m < self.max_range_m:
            raise ValueError(
                f"need 0 <= min_range_m < max_range_m, got {self.min_range_m}, {self.max_range_m}"
            )
        if self.engine not in ("numba", "pybullet"):
            raise ValueError(f"unknown engine {self.engine!r}; valid engines are numba, pybullet")

    @property
    def num_rays(self) -> int:
        return self.channels * self.horizontal_resolution


LIDAR_PRESETS: dict[str, LidarConfig] = {
    # 128-channel sensor as in the paper (Ouster OS1-128-like, 45 deg vertical FOV).
    "os128": LidarConfig(128, 1024, (-22.5, 22.5), 100.0, 0.3, 0.01),
    "hdl32": LidarConfig(32, 512, (-30.0, 10.0), 60.0, 0.3, 0.01),
    "vlp16": LidarConfig(16, 512, (-15.0, 15.0), 60.0, 0.3, 0.01),
    # Small sensor for tests.
    "tiny": LidarConfig(8, 64, (-30.0, 10.0), 30.0, 0.3, 0.0),
}
"""Named LiDAR configurations."""


def make_lidar_config(lidar: str | LidarConfig | dict | None) -> LidarConfig:
    """A :class:`LidarConfig` from a preset name, a config, a mapping of fields, or ``None``
    (the ``hdl32`` preset).

    Raises:
        ValueError: unknown preset name (lists the presets) or unknown field.
    """
    if lidar is None:
        return LIDAR_PRESETS["hdl32"]
    if isinstance(lidar, LidarConfig):
        return lidar
    if isinstance(lidar, str):
        if lidar not in LIDAR_PRESETS:
            raise ValueError(
                f"unknown lidar preset {lidar!r}; valid presets are {sorted(LIDAR_PRESETS)}"
            )
        return LIDAR_PRESETS[lidar]
    if isinstance(lidar, dict):
        return from_dict(LidarConfig, lidar, where="lidar")
    raise ValueError(f"lidar must be a preset name, a LidarConfig or a dict, got {lidar!r}")


@dataclass(frozen=True, eq=False)
class LidarScan:
    """One revolution. All arrays have ``num_rays`` rows in ray order (see module docstring)."""

    origin_m: np.ndarray
    """(3,) sensor origin in the world frame [m]."""
    rotation: np.ndarray
    """(3, 3) sensor-to-world rotation."""
    hit: np.ndarray
    """(N,) bool: the ray returned within [min_range_m, max_range_m]."""
    range_m: np.ndarray
    """(N,) float32 measured range (noise included); ``max_range_m`` where no hit [m]."""
    points_sensor: np.ndarray
    """(N, 3) float32 return in the sensor frame; 0 where no hit [m]."""
    points_world: np.ndarray
    """(N, 3) float32 return in the world frame; 0 where no hit [m]."""
    semantic: np.ndarray
    """(N,) int8 semantic class of what the ray hit; ``NO_HIT`` (-1) where no hit."""


class Lidar:
    """Casts a :class:`LidarConfig` scan in a :class:`~scate_gym.world.World`."""

    def __init__(self, config: LidarConfig) -> None:
        self.config = config
        elev = np.radians(np.linspace(*config.vertical_fov_deg, config.channels))
        azim = 2.0 * np.pi * np.arange(config.horizontal_resolution) / config.horizontal_resolution
        el, az = np.meshgrid(elev, azim, indexing="ij")
        self.directions_sensor = np.stack(
            [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1
        ).reshape(-1, 3)
        """(N, 3) unit ray directions in the sensor frame."""
        self._mount_rot = rpy_matrix(*np.radians(config.mount_rpy_deg))
        self._scene: tuple[weakref.ref[Terrain], HeightfieldScene, np.ndarray] | None = None

    def __getstate__(self) -> dict:
        # The cached scene holds a weak reference (not picklable); it is rebuilt on demand.
        return {**self.__dict__, "_scene": None}

    def sensor_pose(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        """Sensor origin (3,) [m] and sensor-to-world rotation (3, 3) at the vehicle's pose."""
        pos, rot = world.body_pose()
        mount = self.config.mount_xyz_m or world.spec.resolved_lidar_mount_m
        return pos + rot @ np.asarray(mount, dtype=np.float64), rot @ self._mount_rot

    def scan(self, world: World, rng: np.random.Generator | None = None) -> LidarScan:
        """One scan from the vehicle's current pose; ``rng`` draws the range noise."""
        origin, rot = self.sensor_pose(world)
        return self.cast(world, origin, rot, rng)

    def cast(
        self,
        world: World,
        origin_m: np.ndarray,
        rotation: np.ndarray,
        rng: np.random.Generator | None = None,
    ) -> LidarScan:
        """Cast all rays from ``origin_m`` (3,) with sensor-to-world ``rotation`` (3, 3)."""
        cfg = self.config
        # (einsum, not BLAS: a threaded (N, 3) x (3, 3) product stalls on a loaded machine.)
        dirs_world = np.einsum("nj,ij->ni", self.directions_sensor, rotation)
        starts = origin_m + dirs_world * cfg.min_range_m
        ends = origin_m + dirs_world * cfg.max_range_m
        n = len(dirs_world)
        if cfg.engine == "numba":
            hit, frac, semantic = self._cast_numba(world, starts, ends)
        else:
            hit, frac, semantic = self._cast_pybullet(world, starts, ends)
        span = cfg.max_range_m - cfg.min_range_m
        rng_m = np.where(hit, cfg.min_range_m + frac * span, cfg.max_range_m)
        if cfg.range_noise_std_m > 0 and rng is not None:
            noise = rng.normal(0.0, cfg.range_noise_std_m, size=n)
            rng_m = np.where(hit, np.clip(rng_m + noise, cfg.min_range_m, cfg.max_range_m), rng_m)
        pts_sensor = np.where(hit[:, None], self.directions_sensor * rng_m[:, None], 0.0)
        pts_world = np.where(hit[:, None], origin_m + dirs_world * rng_m[:, None], 0.0)
        return LidarScan(
            origin_m=origin_m,
            rotation=rotation,
            hit=hit,
            range_m=rng_m.astype(np.float32),
            points_sensor=pts_sensor.astype(np.float32),
            points_world=pts_world.astype(np.float32),
            semantic=semantic,
        )

    def scene(self, terrain: Terrain) -> HeightfieldScene:
        """The ``"numba"`` engine's scene of ``terrain``, built on first use (about 0.1 s for a
        1001 x 1001 grid) and kept while this Lidar casts in worlds of the same terrain."""
        return self._scene_of(terrain)[0]

    def _scene_of(self, terrain: Terrain) -> tuple[HeightfieldScene, np.ndarray]:
        """The scene of ``terrain`` and the (K,) int8 semantic class of each obstacle."""
        cached = self._scene
        if cached is None or cached[0]() is not terrain:
            classes = np.array([ob.semantic_class for ob in terrain.obstacles], dtype=np.int8)
            scene = HeightfieldScene.from_terrain(terrain)
            cached = (weakref.ref(terrain), scene, classes.reshape(len(terrain.obstacles)))
            self._scene = cached
        return cached[1], cached[2]

    def _cast_numba(
        self, world: World, starts: np.ndarray, ends: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hit mask (N,), hit fraction (N,) along each segment ``starts -> ends`` (N, 3) [m]
        and semantic class (N,) int8 of what it hit, by :mod:`scate_gym.raycast`."""
        terrain = world.terrain
        scene, classes = self._scene_of(terrain)
        hits = scene.cast(starts, ends)
        semantic = np.full(len(starts), NO_HIT, dtype=np.int8)
        on_terrain = hits.terrain
        if on_terrain.any():
            pos = hits.point_m[on_terrain]
            semantic[on_terrain] = terrain.class_at(pos[:, 0], pos[:, 1])
        on_obstacle = hits.obstacle >= 0
        if on_obstacle.any():
            semantic[on_obstacle] = classes[hits.obstacle[on_obstacle]]
        return hits.hit, hits.fraction, semantic

    def _cast_pybullet(
        self, world: World, starts: np.ndarray, ends: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`_cast_numba`, by PyBullet's ``rayTestBatch``."""
        n = len(starts)
        body = np.full(n, -1, dtype=np.int64)
        link = np.full(n, -1, dtype=np.int64)
        frac = np.ones(n)
        pos = np.zeros((n, 3))
        client = world.client
        for lo in range(0, n, RAY_BATCH_LIMIT):
            hi = min(lo + RAY_BATCH_LIMIT, n)
            results = client.rayTestBatch(
                starts[lo:hi].tolist(),
                ends[lo:hi].tolist(),
                numThreads=0,
                collisionFilterMask=ENV_GROUP,
            )
            if len(results) != hi - lo:  # pragma: no cover - PyBullet's batch limit
                raise RuntimeError(f"rayTestBatch answered {len(results)} of {hi - lo} rays")
            body[lo:hi] = [r[0] for r in results]
            link[lo:hi] = [r[1] for r in results]
            frac[lo:hi] = [r[2] for r in results]
            pos[lo:hi] = [r[3] for r in results]
        hit = body >= 0
        semantic = np.full(n, NO_HIT, dtype=np.int8)
        terrain_hit = body == world.terrain_body
        if terrain_hit.any():
            semantic[terrain_hit] = world.terrain.class_at(pos[terrain_hit, 0], pos[terrain_hit, 1])
        obstacle_hit = hit & ~terrain_hit
        if obstacle_hit.any():
            lut = world.obstacle_class_lut
            b, k = body[obstacle_hit], link[obstacle_hit]
            valid = (b < len(lut)) & (k >= 0)
            cls = np.full(len(b), NO_HIT, np.int8)
            cls[valid] = lut[b[valid], k[valid]]
            semantic[obstacle_hit] = cls
        return hit, frac, semantic
