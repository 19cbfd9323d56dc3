"""Scene build: a :class:`~scate_gym.terrain_types.Terrain` and its obstacles become the one
record of arrays, :class:`SceneArrays`, that the kernels read.

The height field gets a max-height pyramid (level ``k`` holds the highest vertex of each
``2^k x 2^k`` block of cells) and, for Bullet's chunk test, the height range of each
``CHUNK x CHUNK`` chunk; the obstacles get their primitive parameters, bounding radii, the face
planes of the ellipsoid hulls and a coarse 2D bucket grid (CSR lists of the obstacles whose
footprint touches each bucket). Everything is in the world frame [m].
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from scate_gym.terrain_types import Obstacle, Terrain

HULL_MARGIN_M = 0.001
"""Collision margin of PyBullet's convex-hull mesh shapes (the ellipsoids) [m]: a ray sees the
hull grown by this much (measured: a ray along an axis hits ``a + 0.001``)."""

KIND_CYLINDER, KIND_SPHERE, KIND_BOX, KIND_ELLIPSOID = 0, 1, 2, 3
KINDS = {"cylinder": KIND_CYLINDER, "sphere": KIND_SPHERE, "box": KIND_BOX}
KINDS["ellipsoid"] = KIND_ELLIPSOID
"""``Obstacle.kind`` -> the ``KIND_*`` code the obstacle kernel switches on."""
ELLIPSOID_LAT, ELLIPSOID_LON = 10, 20
"""Latitude and longitude counts of the ellipsoid hull (as ``world._ellipsoid_vertices``)."""
BUCKET_M = 2.0
"""Default side of an obstacle bucket [m]."""
CHUNK = 16
"""Side of the chunks of Bullet's height-field accelerator (``buildAccelerator()``) [cells]."""


class SceneArrays(NamedTuple):
    """Every array the kernels read, as one record (a numba namedtuple argument).

    Built by :func:`build_scene_arrays`; all arrays are read-only. ``K`` obstacles, ``P``
    ellipsoid hull planes, ``nbx x nby`` buckets.
    """

    heights_m: np.ndarray
    """(ny, nx) float64 vertex heights [m]; row ``i`` along y, column ``j`` along x."""
    x_min_m: float
    """World x of vertex column 0 [m]."""
    y_min_m: float
    """World y of vertex row 0 [m]."""
    cell_size_m: float
    """Vertex spacing [m]."""
    pyramid: np.ndarray
    """Flat float64 max-height pyramid (see :func:`max_pyramid`) [m]."""
    pyramid_offset: np.ndarray
    """(L,) int64 start of each pyramid level in ``pyramid``."""
    pyramid_width: np.ndarray
    """(L,) int64 blocks along x of each pyramid level."""
    h_min_m: float
    """Lowest vertex [m]."""
    h_max_m: float
    """Highest vertex [m]."""
    obstacle_kind: np.ndarray
    """(K,) int64 ``KIND_*`` code of each obstacle."""
    obstacle_center_m: np.ndarray
    """(K, 3) float64 primitive centre [m]."""
    obstacle_size_m: np.ndarray
    """(K, 3) float64 ``Obstacle.size_m`` (cylinder: radius, radius, full height) [m]."""
    obstacle_yaw_cs: np.ndarray
    """(K, 2) float64 cos and sin of the obstacle's yaw about z."""
    obstacle_radius_m: np.ndarray
    """(K,) float64 radius of a sphere about the centre that holds the primitive [m]."""
    obstacle_footprint_sq_m2: np.ndarray
    """(K,) float64 squared radius of a vertical cylinder about the centre that holds the
    primitive [m^2]."""
    obstacle_plane_start: np.ndarray
    """(K + 1,) int64: the face planes of obstacle ``k`` are rows ``[start[k], start[k+1])`` of
    ``planes`` (ellipsoids only)."""
    planes: np.ndarray
    """(P, 4) float64 hull face planes ``(nx, ny, nz, d)`` in the obstacle's frame, margin
    included [m]."""
    obstacle_z_range_m: np.ndarray
    """(2,) float64 lowest bottom and highest top over all obstacles [m]."""
    bucket_origin_m: np.ndarray
    """(2,) float64 world (x, y) of the bucket grid's corner [m]."""
    bucket_size_m: float
    """Side of a bucket [m]."""
    bucket_shape: np.ndarray
    """(2,) int64 buckets along (x, y)."""
    bucket_start: np.ndarray
    """(nbx * nby + 1,) int64 CSR row starts; bucket ``(bx, by)`` is row ``by * nbx + bx``."""
    bucket_items: np.ndarray
    """int64 obstacle indices of each bucket, CSR order."""
    bucket_top_m: np.ndarray
    """(nbx * nby,) float64 highest obstacle top in each bucket; -inf where empty [m]."""
    chunk_min_m: np.ndarray
    """(ceil(ny / 16), ceil(nx / 16)) float64 lowest vertex of each chunk of Bullet's height-field
    accelerator (vertices ``16 c .. 16 c + 16``); (0, 0) when Bullet's chunk test is off [m]."""
    chunk_max_m: np.ndarray
    """Highest vertex of each chunk, as ``chunk_min_m`` [m]."""


@functools.cache
def _unit_hull() -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) of the unit-sphere latitude-longitude polytope, in the order of
    :func:`scate_gym.world._ellipsoid_vertices`, and its faces (F, 3) as vertex indices: the
    triangles around each pole and one (planar) trapezoid, given by three of its corners,
    between each pair of neighbouring rings."""
    n_lat, n_lon = ELLIPSOID_LAT, ELLIPSOID_LON
    verts = [[0.0, 0.0, 1.0]]
    for i in range(1, n_lat):
        theta = math.pi * i / n_lat
        for j in range(n_lon):
            phi = 2 * math.pi * j / n_lon
            verts.append(
                [math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)]
            )
    verts.append([0.0, 0.0, -1.0])

    def ring(i: int, j: int) -> int:
        return 1 + (i - 1) * n_lon + j % n_lon

    south = len(verts) - 1
    faces = []
    for j in range(n_lon):
        faces.append((0, ring(1, j), ring(1, j + 1)))
        faces.append((south, ring(n_lat - 1, j + 1), ring(n_lat - 1, j)))
        for i in range(1, n_lat - 1):
            faces.append((ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)))
    return np.array(verts), np.array(faces)


def ellipsoid_hull_planes(a: float, b: float, c: float) -> np.ndarray:
    """Face planes of the convex hull of the ellipsoid polytope with semi-axes ``a, b, c`` [m]
    (the mesh of :func:`scate_gym.world._ellipsoid_vertices`).

    Returns:
        (200, 4) float64 rows ``(nx, ny, nz, d)``: unit outward normal and offset [m] of each
        face in the ellipsoid's own frame, so that the hull is ``{x : n . x <= d}``. The hull
        margin is not included.
    """
    unit, faces = _unit_hull()
    verts = unit * np.array([a, b, c])
    p0, p1, p2 = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    normal = np.cross(p1 - p0, p2 - p0)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    offset = np.einsum("ij,ij->i", normal, p0)
    normal[offset < 0] *= -1.0
    offset = np.abs(offset)
    # Every vertex lies inside every plane: these are the hull's faces (an affine image of a
    # convex polytope keeps its faces).
    if (verts @ normal.T - offset).max() > 1e-9 * max(a, b, c):  # pragma: no cover
        raise RuntimeError("ellipsoid hull construction produced a non-supporting plane")
    return np.column_stack([normal, offset])


def max_pyramid(heights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Max-height pyramid of the cells of ``heights`` (ny, nx) [m].

    Returns a flat float64 buffer and per level its offset and width (blocks along x); a level
    is stored row-major (rows along y). Level 0 holds each cell's highest corner, level ``k``
    the highest vertex of each block of ``2^k x 2^k`` cells (blocks at the far edges are
    smaller).
    """
    h = heights
    level = np.maximum(np.maximum(h[:-1, :-1], h[:-1, 1:]), np.maximum(h[1:, :-1], h[1:, 1:]))
    levels = [level]
    while max(level.shape) > 1:
        ny, nx = level.shape
        pad = np.full((ny + ny % 2, nx + nx % 2), -np.inf)
        pad[:ny, :nx] = level
        level = np.maximum(
            np.maximum(pad[0::2, 0::2], pad[0::2, 1::2]),
            np.maximum(pad[1::2, 0::2], pad[1::2, 1::2]),
        )
        levels.append(level)
    sizes = np.array([lv.size for lv in levels])
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    flat = np.concatenate([lv.ravel() for lv in levels]).astype(np.float64)
    widths = np.array([lv.shape[1] for lv in levels], dtype=np.int64)
    return flat, offsets, widths


def chunk_ranges(heights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest vertex of each ``CHUNK`` x ``CHUNK`` chunk of ``heights`` (ny, nx),
    one extra vertex row and column included, as ``btHeightfieldTerrainShape::buildAccelerator``
    computes them [m]; both (ceil(ny / CHUNK), ceil(nx / CHUNK))."""
    ny, nx = heights.shape
    cy, cx = -(-ny // CHUNK), -(-nx // CHUNK)
    lo = np.empty((cy, cx))
    hi = np.empty((cy, cx))
    for i in range(cy):
        for j in range(cx):
            block = heights[i * CHUNK : (i + 1) * CHUNK + 1, j * CHUNK : (j + 1) * CHUNK + 1]
            lo[i, j], hi[i, j] = block.min(), block.max()
    return lo, hi


def _primitive_bounds(obs: tuple[Obstacle, ...]) -> tuple[np.ndarray, np.ndarray, list]:
    """Bounding-sphere radius (K,) [m], half height above the centre (K,) [m] and the face
    plane blocks (margin included) of the ellipsoids, in obstacle order."""
    k = len(obs)
    radius = np.empty(k)
    half_z = np.empty(k)
    plane_blocks = []
    for n, o in enumerate(obs):
        sx, sy, sz = o.size_m
        if o.kind == "cylinder":
            radius[n], half_z[n] = math.hypot(sx, 0.5 * sz), 0.5 * sz
        elif o.kind == "sphere":
            radius[n], half_z[n] = sx, sx
        elif o.kind == "box":
            radius[n], half_z[n] = math.sqrt(sx * sx + sy * sy + sz * sz), sz
        else:
            planes = ellipsoid_hull_planes(sx, sy, sz)
            planes[:, 3] += HULL_MARGIN_M
            plane_blocks.append(planes)
            radius[n], half_z[n] = max(sx, sy, sz) + HULL_MARGIN_M, sz + HULL_MARGIN_M
    return radius, half_z, plane_blocks


def _bucket_grid(
    center: np.ndarray, foot: np.ndarray, half_z: np.ndarray, bucket_size_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The obstacle buckets of obstacles with centres ``center`` (K, 3) [m], footprint radii
    ``foot`` (K,) [m] and tops ``half_z`` (K,) [m] above their centres: grid corner (2,) [m],
    shape (2,) along (x, y), CSR row starts and items, and each bucket's highest top [m]."""
    k = len(center)
    if k:
        lo = (center[:, :2] - foot[:, None]).min(axis=0)
        hi = (center[:, :2] + foot[:, None]).max(axis=0)
    else:
        lo, hi = np.zeros(2), np.zeros(2)
    shape = np.maximum(np.ceil((hi - lo) / bucket_size_m).astype(np.int64), 1)
    lists: list[list[int]] = [[] for _ in range(int(shape[0] * shape[1]))]
    for n in range(k):
        b0 = np.floor((center[n, :2] - foot[n] - lo) / bucket_size_m).astype(np.int64)
        b1 = np.floor((center[n, :2] + foot[n] - lo) / bucket_size_m).astype(np.int64)
        b0, b1 = np.clip(b0, 0, shape - 1), np.clip(b1, 0, shape - 1)
        for by in range(b0[1], b1[1] + 1):
            for bx in range(b0[0], b1[0] + 1):
                lists[by * shape[0] + bx].append(n)
    start = np.zeros(len(lists) + 1, dtype=np.int64)
    start[1:] = np.cumsum([len(items) for items in lists])
    items = np.array([n for row in lists for n in row], dtype=np.int64)
    top = center[:, 2] + half_z
    bucket_top = np.array([max((top[n] for n in row), default=-np.inf) for row in lists])
    return lo.astype(np.float64), shape, start, items, bucket_top


def build_scene_arrays(
    terrain: Terrain, *, bullet_chunks: bool = False, bucket_size_m: float = BUCKET_M
) -> SceneArrays:
    """The kernels' record for ``terrain`` (heights and obstacles; classes are not needed).

    Args:
        terrain: the height field and obstacles, world frame [m].
        bullet_chunks: also compute the chunk height ranges of Bullet's height-field ray test;
            ``False`` leaves them empty (0, 0) and the kernel casts against the exact surface.
        bucket_size_m: side of the obstacle buckets [m], > 0.

    Returns:
        A :class:`SceneArrays` whose arrays are read-only.
    """
    if not bucket_size_m > 0.0:
        raise ValueError(f"bucket_size_m = {bucket_size_m}: must be > 0 [m]")
    heights = np.ascontiguousarray(terrain.heights_m, dtype=np.float64)
    pyramid, offset, width = max_pyramid(heights)
    obs: tuple[Obstacle, ...] = terrain.obstacles
    k = len(obs)
    kind = np.array([KINDS[o.kind] for o in obs], dtype=np.int64)
    center = np.array([o.position_m for o in obs], dtype=np.float64).reshape(k, 3)
    size = np.array([o.size_m for o in obs], dtype=np.float64).reshape(k, 3)
    yaw = np.array([o.yaw_rad for o in obs], dtype=np.float64)
    yaw_cs = np.column_stack([np.cos(yaw), np.sin(yaw)]).reshape(k, 2)
    radius, half_z, plane_blocks = _primitive_bounds(obs)
    ellipsoid = np.array([o.kind == "ellipsoid" for o in obs], dtype=bool).reshape(k)
    plane_count = np.zeros(k, dtype=np.int64)
    plane_count[ellipsoid] = [len(p) for p in plane_blocks]
    plane_start = np.zeros(k + 1, dtype=np.int64)
    plane_start[1:] = np.cumsum(plane_count)
    planes_all = np.concatenate(plane_blocks) if plane_blocks else np.zeros((0, 4))
    # Footprint (xy) radius: horizontal extent about the centre.
    foot = np.array(
        [(o.footprint_radius_m + (HULL_MARGIN_M if o.kind == "ellipsoid" else 0.0)) for o in obs]
    ).reshape(k)
    if k:
        z_range = np.array([(center[:, 2] - half_z).min(), (center[:, 2] + half_z).max()])
    else:
        z_range = np.array([np.inf, -np.inf])
    lo, shape, start, items, bucket_top = _bucket_grid(center, foot, half_z, bucket_size_m)
    if bullet_chunks:
        chunk_min, chunk_max = chunk_ranges(heights)
    else:
        chunk_min = chunk_max = np.zeros((0, 0))
    arrays = SceneArrays(
        heights_m=heights,
        x_min_m=float(terrain.x_min_m),
        y_min_m=float(terrain.y_min_m),
        cell_size_m=float(terrain.cell_size_m),
        pyramid=pyramid,
        pyramid_offset=offset,
        pyramid_width=width,
        h_min_m=float(heights.min()),
        h_max_m=float(heights.max()),
        obstacle_kind=kind,
        obstacle_center_m=center,
        obstacle_size_m=size,
        obstacle_yaw_cs=yaw_cs,
        obstacle_radius_m=radius,
        obstacle_footprint_sq_m2=foot**2,
        obstacle_plane_start=plane_start,
        planes=planes_all,
        obstacle_z_range_m=z_range,
        bucket_origin_m=lo,
        bucket_size_m=float(bucket_size_m),
        bucket_shape=shape,
        bucket_start=start,
        bucket_items=items,
        bucket_top_m=bucket_top,
        chunk_min_m=chunk_min,
        chunk_max_m=chunk_max,
    )
    for value in arrays:
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    return arrays
