"""A ray caster for ScaTE scenes: a 2.5D height field plus simple obstacle primitives.

It answers what PyBullet's ``rayTestBatch`` answers for the same world (see
:mod:`scate_gym.world`), an order of magnitude faster: the first surface that each segment
``start -> end`` crosses, as a hit fraction along the segment, a hit point and what was hit
(the height field or obstacle ``k`` of ``terrain.obstacles``).

Modules, along the data path:

- :mod:`~scate_gym.raycast.scene`: a ``Terrain`` becomes :class:`SceneArrays`, the one record
  of arrays the kernels read (max-height pyramid, obstacle parameters, bucket grid);
- :mod:`~scate_gym.raycast.heightfield`: the height-field kernel;
- :mod:`~scate_gym.raycast.obstacles`: the obstacle kernel;
- :mod:`~scate_gym.raycast.cast`: :class:`HeightfieldScene`, the entry point, which casts a
  batch of segments on all cores.

The geometry is Bullet's (checked against ``rayTestBatch`` in
``tests/scate_gym/test_raycast.py``), as each kernel module describes. Where the two differ:
Bullet's convex ray test stops within about a millimetre of a surface, so a ray that grazes an
obstacle within that distance may hit in one and miss in the other, and its range may differ by
more than 1 cm (about 0.05 % of LiDAR rays on the ``train`` scene). Bullet's height-field ray
cast also skips some chunks of the grid that a *rising* segment crosses (see
:func:`~scate_gym.raycast.heightfield.chunk_skipped`), so a segment that starts below the
ground may pass through it; this caster hits the first surface instead, or reproduces the skip
with ``HeightfieldScene.from_terrain(terrain, bullet_chunks=True)``. LiDAR rays from above the
ground are hardly affected (11 of 2.6 million rays from 20 sensor poses on ``train``).

Frames: everything is in the world frame [m].
"""

from scate_gym.raycast.cast import HeightfieldScene, RayHits
from scate_gym.raycast.scene import HULL_MARGIN_M, SceneArrays, ellipsoid_hull_planes

__all__ = ["HULL_MARGIN_M", "HeightfieldScene", "RayHits", "SceneArrays", "ellipsoid_hull_planes"]
