"""Scene specifications: what a ``terrains/<scene>.toml`` file may say, and how it is loaded.

A :class:`SceneSpec` describes a scene as explicit features (positions and sizes in the world
frame: x east, y north, z up, metres, origin at the map centre) and random groups (a count,
ranges of size and a region) whose members :func:`scate_gym.terrain.generate` draws with
``Group.sample`` and then places. Every table and key goes through the strict loader of
:mod:`scate_gym.config`: a typo is a ``ValueError`` naming the file, the key and the valid keys.

Ranges are ``[low, high]`` pairs drawn uniformly; regions are ``[x_min, x_max, y_min, y_max]``
[m] (absent: the whole map); angles are degrees. Each explicit feature has a ``footprint_m``:
the radius [m] of a circle about its ``center`` that contains it, used to keep features and
obstacles clear of the start, the goal, the trails and each other.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np

from scate_gym.config import from_dict, load_toml
from scate_gym.resources import data_dir

__all__ = [
    "BaseSpec",
    "BumpGroup",
    "BumpSpec",
    "BushGroup",
    "BushSpec",
    "EndpointsSpec",
    "PillarGroup",
    "PillarSpec",
    "PotholeGroup",
    "PotholeSpec",
    "RockGroup",
    "RockSpec",
    "RoughGroup",
    "RoughSpec",
    "SceneSpec",
    "SlopeGroup",
    "SlopeSpec",
    "TrailGroup",
    "TrailSpec",
    "TreeGroup",
    "TreeSpec",
    "check_seed",
    "load_scene",
    "scene_names",
    "scene_path",
]

Range = tuple[float, float]
"""``(low, high)`` of a uniform draw."""
Region = tuple[float, float, float, float]
"""``(x_min, x_max, y_min, y_max)`` in the world frame [m]."""
XY = tuple[float, float]
Placement = Literal["anywhere", "on_trail", "off_trail"]
BumpShape = Literal["gaussian", "cosine", "mound"]
SeedSplit = Literal["train", "test"]
_Rng = np.random.Generator


_OPEN_LIMITS: dict[str, tuple[float, float]] = {
    **dict.fromkeys(
        "height_m radius_m depth_m feature_m width_m shoulder_m size_m trunk_radius_m "
        "crown_radius_m half_extents_m half_width_m half_height_m distance_m wavelengths_m "
        "cell_size_m goal_radius_m friction".split(),
        (0.0, math.inf),
    ),
    "angle_deg": (0.0, 80.0),
    "side_angle_deg": (0.0, 80.0),
    "max_slope_deg": (0.0, 90.0),
    "lift": (-1.0, 1.0),
}
"""Every value of a field of this name (each element of a tuple) lies strictly inside."""
_NON_NEGATIVE = frozenset(
    "count amplitude_m length_m top_m top_length_m top_width_m n_points wiggle_m lateral_m "
    "margin_m clearance_m yaw_jitter_deg".split()
)


@dataclass(frozen=True)
class _Checked:
    """Checks every field by its name (see ``_OPEN_LIMITS``, ``_NON_NEGATIVE``) and that every
    ``Range`` has low <= high."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            if f.name in _OPEN_LIMITS and value is not None:
                lo, hi = _OPEN_LIMITS[f.name]
                if not all(lo < v < hi for v in values):
                    raise ValueError(f"{f.name} = {value!r}: every value must lie in ({lo}, {hi})")
            if f.name in _NON_NEGATIVE and not all(v >= 0 for v in values):
                raise ValueError(f"{f.name} = {value!r}: must be >= 0")
            if f.type == "Range" and values[0] > values[1]:
                raise ValueError(f"{f.name} = {list(value)}: need low <= high")


# --------------------------------------------------------------------------------- whole map


@dataclass(frozen=True)
class BaseSpec(_Checked):
    """Rolling base terrain (class GROUND): sum of smooth noise layers, one per wavelength."""

    amplitude_m: float = 0.3
    """Peak deviation from z = 0 over the map [m]."""
    wavelengths_m: tuple[float, ...] = (30.0, 12.0)
    """Feature size of each layer [m]; a layer weighs in proportion to its wavelength."""


@dataclass(frozen=True)
class EndpointsSpec(_Checked):
    """Start and goal drawn from the seed: a random bearing, on opposite sides of the map."""

    distance_m: Range = (40.0, 50.0)
    """Start-to-goal distance [m]."""
    margin_m: float = 5.0
    """Least distance of start and goal from the map edge [m]."""
    yaw_jitter_deg: float = 20.0
    """The start faces the goal, plus a uniform draw in +- this [deg]."""


# -------------------------------------------------------------------------- explicit features


@dataclass(frozen=True)
class TrailSpec(_Checked):
    """A driving trail (class TRAIL): a corridor levelled across and smoothed along."""

    points: tuple[XY, ...]
    """Control points (x, y) [m]; the trail passes through each."""
    width_m: float = 4.0
    """Full width of the level corridor [m]."""
    curved: bool = False
    """True: a Catmull-Rom spline through the points; False: straight segments."""
    shoulder_m: float = 1.5
    """Width of the smooth blend from the corridor edge back to the terrain [m]."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(set(self.points)) < 2:
            raise ValueError("points: a trail needs at least 2 distinct points")


@dataclass(frozen=True)
class SlopeSpec(_Checked):
    """A plateau with planar ramps on its four sides; the ramps are class SLOPE.

    Driving along ``yaw_deg`` climbs a ramp of ``angle_deg``; driving along a flank gives a
    side slope of ``side_angle_deg``. Edges are rounded over ~0.3 m.
    """

    center: XY
    height_m: float
    angle_deg: float
    top_m: XY = (4.0, 6.0)
    """Plateau length along yaw, width across [m]."""
    yaw_deg: float = 0.0
    side_angle_deg: float | None = None
    """Flank angle [deg]; None: ``angle_deg``."""

    @property
    def ramps_m(self) -> XY:
        """Horizontal length of the ramps along and across yaw [m]."""
        side = self.angle_deg if self.side_angle_deg is None else self.side_angle_deg
        return tuple(self.height_m / math.tan(math.radians(a)) for a in (self.angle_deg, side))

    @property
    def footprint_m(self) -> float:
        ru, rv = self.ramps_m
        return math.hypot(self.top_m[0] / 2.0 + ru, self.top_m[1] / 2.0 + rv)


@dataclass(frozen=True)
class BumpSpec(_Checked):
    """A raised bump (class BUMP where it rises more than 2 cm).

    Shapes: ``gaussian`` dome, ``cosine`` dome, ``mound`` (flat top of half the radius, cosine
    flank). ``length_m`` > 0 stretches it into a ridge whose crest runs along ``yaw_deg``.
    """

    center: XY
    height_m: float
    radius_m: float
    """Footprint radius (ridge: half-width across the crest) [m]."""
    shape: BumpShape = "cosine"
    length_m: float = 0.0
    """Length of the straight crest [m]; 0: round."""
    yaw_deg: float = 0.0

    @property
    def footprint_m(self) -> float:
        return self.radius_m + self.length_m / 2.0


@dataclass(frozen=True)
class PotholeSpec(_Checked):
    """A cosine bowl (class POTHOLE where it is deeper than 2 cm)."""

    center: XY
    depth_m: float
    radius_m: float

    @property
    def footprint_m(self) -> float:
        return self.radius_m


@dataclass(frozen=True)
class RoughSpec(_Checked):
    """A rough patch (class ROUGH): band-limited noise inside an irregular ellipse."""

    center: XY
    radius_m: XY
    """Semi-axes along and across yaw [m]; the outline wanders by up to 30 %."""
    amplitude_m: float
    """Peak height deviation [m]."""
    feature_m: float = 0.5
    """Size of the individual lumps [m]."""
    yaw_deg: float = 0.0

    @property
    def footprint_m(self) -> float:
        return 1.3 * max(self.radius_m)


@dataclass(frozen=True)
class TreeSpec(_Checked):
    """A tree: a cylinder trunk on the ground and a sphere crown centred on the trunk top."""

    center: XY
    trunk_radius_m: float = 0.25
    height_m: float = 5.0
    """Trunk height above the ground [m]."""
    crown_radius_m: float = 1.5

    @property
    def footprint_m(self) -> float:
        return max(self.trunk_radius_m, self.crown_radius_m)


@dataclass(frozen=True)
class BushSpec(_Checked):
    """A bush: an ellipsoid whose bottom dips 30 % of ``size_m[2]`` into the ground."""

    center: XY
    size_m: tuple[float, float, float] = (1.0, 0.8, 0.7)
    """Semi-axes (a along yaw, b across, c vertical) [m]."""
    yaw_deg: float = 0.0

    @property
    def footprint_m(self) -> float:
        return max(self.size_m[:2])


@dataclass(frozen=True)
class PillarSpec(_Checked):
    """A wooden pillar: a box standing 10 cm deep in the ground."""

    center: XY
    half_extents_m: tuple[float, float, float] = (0.15, 0.15, 1.0)
    """Half extents (hx along yaw, hy across, hz vertical) [m]."""
    yaw_deg: float = 0.0

    @property
    def footprint_m(self) -> float:
        return math.hypot(*self.half_extents_m[:2])


@dataclass(frozen=True)
class RockSpec(_Checked):
    """A rock: a sphere sunk partly into the ground."""

    center: XY
    radius_m: float = 0.5
    lift: float = 0.2
    """Height of the centre above the ground as a fraction of the radius (< 0: mostly buried)."""

    @property
    def footprint_m(self) -> float:
        return self.radius_m


# ------------------------------------------------------------------------------ random groups


@dataclass(frozen=True)
class _Group(_Checked):
    """Shared keys of random groups. ``sample`` draws one member centred on the origin."""

    count: int
    """How many to place; a member that finds no free spot in 200 tries is left out."""
    region: Region | None = None
    """Where centres may fall [m]; None: the whole map."""

    def __post_init__(self) -> None:
        super().__post_init__()
        r = self.region
        if r is not None and not (r[0] < r[1] and r[2] < r[3]):
            raise ValueError(f"region = {list(r)}: need x_min < x_max and y_min < y_max")


@dataclass(frozen=True)
class _FeatureGroup(_Group):
    placement: Placement = "anywhere"
    """``on_trail``: centre within ``lateral_m`` of a trail centre line, yaw measured from the
    trail direction; ``off_trail``: footprint clear of every trail and shoulder; ``anywhere``."""
    lateral_m: float = 1.0
    """Largest offset from the trail centre line for ``on_trail`` [m]."""


@dataclass(frozen=True)
class _ObstacleGroup(_Group):
    """Obstacles always keep clear of trails, start, goal and each other."""

    placement: ClassVar[str] = "off_trail"
    lateral_m: ClassVar[float] = 0.0


@dataclass(frozen=True)
class TrailGroup(_Checked):
    """Random curved trails between two map edges (or from the start to the goal)."""

    count: int
    width_m: Range = (3.0, 5.0)
    n_points: int = 3
    """Interior control points."""
    wiggle_m: float = 8.0
    """Largest sideways offset of an interior control point from the straight line [m]."""
    connect_endpoints: bool = False
    """The group's first trail runs from the start to the goal."""
    shoulder_m: float = 1.5


@dataclass(frozen=True)
class SlopeGroup(_FeatureGroup):
    height_m: Range = (0.3, 1.5)
    angle_deg: Range = (5.0, 30.0)
    top_length_m: Range = (2.0, 8.0)
    top_width_m: Range = (3.0, 8.0)
    yaw_deg: Range = (0.0, 180.0)

    def sample(self, rng: _Rng) -> SlopeSpec:
        h, a = rng.uniform(*self.height_m), rng.uniform(*self.angle_deg)
        top = (rng.uniform(*self.top_length_m), rng.uniform(*self.top_width_m))
        return SlopeSpec((0.0, 0.0), h, a, top, rng.uniform(*self.yaw_deg))


@dataclass(frozen=True)
class BumpGroup(_FeatureGroup):
    _STEEPEST: ClassVar[dict[str, float]] = {
        "cosine": math.pi / 2,
        "mound": math.pi,
        "gaussian": 1.84,
    }
    height_m: Range = (0.1, 0.8)
    radius_m: Range = (0.5, 3.0)
    length_m: Range = (0.0, 0.0)
    """Crest length [m]; > 0 makes ridges (on a trail with ``yaw_deg`` ~ 90: across it)."""
    shapes: tuple[BumpShape, ...] = ("gaussian", "cosine", "mound")
    yaw_deg: Range = (0.0, 180.0)
    max_slope_deg: float = 40.0
    """The radius grows where needed so that no flank is steeper than this [deg]."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.shapes:
            raise ValueError("shapes must name at least one shape")

    def sample(self, rng: _Rng) -> BumpSpec:
        h, shape = rng.uniform(*self.height_m), self.shapes[int(rng.integers(len(self.shapes)))]
        least = self._STEEPEST[shape] * h / math.tan(math.radians(self.max_slope_deg))
        r, length = max(rng.uniform(*self.radius_m), least), rng.uniform(*self.length_m)
        return BumpSpec((0.0, 0.0), h, r, shape, length, rng.uniform(*self.yaw_deg))


@dataclass(frozen=True)
class PotholeGroup(_FeatureGroup):
    depth_m: Range = (0.1, 0.4)
    radius_m: Range = (0.4, 1.5)
    max_slope_deg: float = 40.0
    """The radius grows where needed so that no side is steeper than this [deg]."""

    def sample(self, rng: _Rng) -> PotholeSpec:
        d = rng.uniform(*self.depth_m)
        least = math.pi / 2 * d / math.tan(math.radians(self.max_slope_deg))
        return PotholeSpec((0.0, 0.0), d, max(rng.uniform(*self.radius_m), least))


@dataclass(frozen=True)
class RoughGroup(_FeatureGroup):
    radius_m: Range = (2.0, 6.0)
    """Each semi-axis is drawn from this range [m]."""
    amplitude_m: Range = (0.03, 0.15)
    feature_m: Range = (0.3, 1.0)
    yaw_deg: Range = (0.0, 180.0)

    def sample(self, rng: _Rng) -> RoughSpec:
        radius = (rng.uniform(*self.radius_m), rng.uniform(*self.radius_m))
        amp, feature = rng.uniform(*self.amplitude_m), rng.uniform(*self.feature_m)
        return RoughSpec((0.0, 0.0), radius, amp, feature, rng.uniform(*self.yaw_deg))


@dataclass(frozen=True)
class TreeGroup(_ObstacleGroup):
    trunk_radius_m: Range = (0.1, 0.35)
    height_m: Range = (3.0, 8.0)
    crown_radius_m: Range = (1.0, 2.5)
    """Capped at 60 % of the trunk height so that crowns stay off the ground."""

    def sample(self, rng: _Rng) -> TreeSpec:
        trunk, height = rng.uniform(*self.trunk_radius_m), rng.uniform(*self.height_m)
        crown = min(rng.uniform(*self.crown_radius_m), 0.6 * height)
        return TreeSpec((0.0, 0.0), trunk, height, crown)


@dataclass(frozen=True)
class BushGroup(_ObstacleGroup):
    size_m: Range = (0.4, 1.5)
    """Each semi-axis is drawn from this range; the vertical one at most the larger other [m]."""

    def sample(self, rng: _Rng) -> BushSpec:
        a, b, c = (rng.uniform(*self.size_m) for _ in range(3))
        return BushSpec((0.0, 0.0), (a, b, min(c, max(a, b))), rng.uniform(0.0, 180.0))


@dataclass(frozen=True)
class PillarGroup(_ObstacleGroup):
    half_width_m: Range = (0.1, 0.2)
    half_height_m: Range = (0.6, 1.5)

    def sample(self, rng: _Rng) -> PillarSpec:
        hx, hy = rng.uniform(*self.half_width_m), rng.uniform(*self.half_width_m)
        half = (hx, hy, rng.uniform(*self.half_height_m))
        return PillarSpec((0.0, 0.0), half, rng.uniform(0.0, 180.0))


@dataclass(frozen=True)
class RockGroup(_ObstacleGroup):
    radius_m: Range = (0.3, 1.0)
    lift: Range = (-0.2, 0.5)
    """Centre height above the ground as a fraction of the radius."""

    def sample(self, rng: _Rng) -> RockSpec:
        return RockSpec((0.0, 0.0), rng.uniform(*self.radius_m), rng.uniform(*self.lift))


# ---------------------------------------------------------------------------------- the scene


@dataclass(frozen=True)
class SceneSpec(_Checked):
    """One scene: map size and resolution, endpoints, seeds, explicit features, random groups.

    Fixed-layout scenes (train, eval, scenario_*) set ``layout_seed``: the environment passes it
    to :func:`~scate_gym.terrain.generate`, so every episode sees the same map. Procedural scenes
    (random) set ``layout_seed = None`` and two disjoint half-open episode seed ranges.
    """

    name: str
    size_m: XY
    """Map extent along x and y [m], centred on the origin."""
    start: tuple[float, float, float] | None = None
    """(x [m], y [m], yaw [deg]); None only with ``endpoints`` (then the Terrain has them)."""
    goal: XY | None = None
    goal_radius_m: float = 2.0
    cell_size_m: float = 0.1
    friction: float = 1.0
    layout_seed: int | None = None
    train_seeds: tuple[int, int] | None = None
    """Half-open range [first, last) of training episode seeds (procedural scenes)."""
    test_seeds: tuple[int, int] | None = None
    clearance_m: float = 4.0
    """No obstacle footprint and no random feature within this distance of the start and the
    goal; the ground there is levelled [m]."""
    endpoints: EndpointsSpec | None = None
    base: BaseSpec = BaseSpec()
    trails: tuple[TrailSpec, ...] = ()
    trail_groups: tuple[TrailGroup, ...] = ()
    slopes: tuple[SlopeSpec, ...] = ()
    slope_groups: tuple[SlopeGroup, ...] = ()
    rough: tuple[RoughSpec, ...] = ()
    rough_groups: tuple[RoughGroup, ...] = ()
    bumps: tuple[BumpSpec, ...] = ()
    bump_groups: tuple[BumpGroup, ...] = ()
    potholes: tuple[PotholeSpec, ...] = ()
    pothole_groups: tuple[PotholeGroup, ...] = ()
    trees: tuple[TreeSpec, ...] = ()
    tree_groups: tuple[TreeGroup, ...] = ()
    bushes: tuple[BushSpec, ...] = ()
    bush_groups: tuple[BushGroup, ...] = ()
    pillars: tuple[PillarSpec, ...] = ()
    pillar_groups: tuple[PillarGroup, ...] = ()
    rocks: tuple[RockSpec, ...] = ()
    rock_groups: tuple[RockGroup, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        if min(self.size_m) < 2.0 * self.cell_size_m:
            raise ValueError(f"size_m = {list(self.size_m)} must span at least two cells")
        if (self.start is None) != (self.goal is None) or (self.start is None) == (
            self.endpoints is None
        ):
            raise ValueError("give either both start and goal, or an [endpoints] table")
        hx, hy = self.size_m[0] / 2.0, self.size_m[1] / 2.0
        for label, p in (("start", self.start), ("goal", self.goal)):
            if p is not None and not (abs(p[0]) <= hx and abs(p[1]) <= hy):
                raise ValueError(f"{label} {list(p)} lies outside the map +-{hx} x +-{hy} m")
        self._check_seeds()
        groups = self.slope_groups + self.rough_groups + self.bump_groups + self.pothole_groups
        has_trails = self.trails or any(g.count for g in self.trail_groups)
        if any(g.placement == "on_trail" for g in groups) and not has_trails:
            raise ValueError("a group has placement = 'on_trail' but the scene has no trails")
        for label, p in (("start", self.start), ("goal", self.goal)):
            for o in self.obstacles() if p is not None else ():
                gap = math.hypot(o.center[0] - p[0], o.center[1] - p[1]) - o.footprint_m
                if gap < self.clearance_m:
                    raise ValueError(
                        f"{type(o).__name__} at {list(o.center)} comes {gap:.2f} m near the "
                        f"{label}; clearance_m is {self.clearance_m}"
                    )

    def obstacles(self) -> tuple[TreeSpec | BushSpec | PillarSpec | RockSpec, ...]:
        """The explicit obstacles: trees, bushes, pillars, rocks."""
        return self.trees + self.bushes + self.pillars + self.rocks

    def _check_seeds(self) -> None:
        splits = (self.train_seeds, self.test_seeds)
        if self.layout_seed is not None:
            if self.layout_seed < 0 or splits != (None, None):
                raise ValueError("a fixed layout has layout_seed >= 0 and no seed splits")
            return
        if self.train_seeds is None or self.test_seeds is None:
            raise ValueError(
                "set layout_seed (a fixed layout) or both train_seeds and test_seeds (a "
                "procedural scene)"
            )
        (a0, a1), (b0, b1) = self.train_seeds, self.test_seeds
        if not (0 <= a0 < a1 and 0 <= b0 < b1):
            raise ValueError("seed ranges must be [first, last) with 0 <= first < last")
        if a0 < b1 and b0 < a1:
            raise ValueError(f"train_seeds {[a0, a1]} and test_seeds {[b0, b1]} overlap")


# ---------------------------------------------------------------------------------- loading


def scene_names() -> list[str]:
    """Names of the shipped scenes (``terrains/*.toml``), sorted."""
    return sorted(p.stem for p in data_dir("terrains").glob("*.toml"))


def scene_path(name: str) -> Path:
    """Path of shipped scene ``name``, in ``scate_gym/terrains/`` (a wheel) or else in the
    repository's ``terrains/`` (a checkout), as :func:`scate_gym.resources.data_dir` finds it.

    Raises:
        ValueError: no such scene; the message lists the valid names.
    """
    path = data_dir("terrains") / f"{name}.toml"
    if not path.is_file():
        raise ValueError(f"unknown scene {name!r}; valid scenes are {scene_names()}")
    return path


def load_scene(name_or_path: str | Path) -> SceneSpec:
    """Load a shipped scene by name (``"train"``) or any scene file by path.

    A name containing a path separator or ending in ``.toml`` is a path. The scene's ``name``
    defaults to the file stem.

    Raises:
        ValueError: unknown name or missing file (listing the valid names), malformed TOML
            (naming the file), an unknown or mistyped key (naming the file, the key and the
            valid keys), or inconsistent values.
    """
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or text.endswith(".toml") or "/" in text or "\\" in text:
        path = Path(name_or_path)
        if not path.is_file():
            raise ValueError(
                f"scene file {path} does not exist; shipped scenes are {scene_names()}"
            )
    else:
        path = scene_path(text)
    data = load_toml(path)
    data.setdefault("name", path.stem)
    return from_dict(SceneSpec, data, where=str(path))


def check_seed(spec: SceneSpec, seed: int, split: SeedSplit) -> None:
    """Raise ``ValueError`` unless ``seed`` lies in the half-open range of ``split``.

    Only procedural scenes (``layout_seed = None``) have splits; a fixed layout is an error.
    """
    ranges = {"train": spec.train_seeds, "test": spec.test_seeds}
    if split not in ranges:
        raise ValueError(f"unknown seed split {split!r}; valid splits are {sorted(ranges)}")
    lo_hi = ranges[split]
    if lo_hi is None:
        raise ValueError(
            f"scene {spec.name!r} has a fixed layout (layout_seed = {spec.layout_seed}) "
            "and no seed splits"
        )
    if isinstance(seed, bool) or not lo_hi[0] <= seed < lo_hi[1]:
        raise ValueError(
            f"seed {seed} is outside the {split} seeds [{lo_hi[0]}, {lo_hi[1]}) of scene "
            f"{spec.name!r}"
        )
