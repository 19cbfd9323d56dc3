"""Benchmark suites: vehicles x scenes x methods x seeds, read from TOML.

A suite file (``benchmarks/suites/<name>.toml``)::

    name = "quick"
    description = "what it is for"
    vehicles = ["compact_car", "offroad_6x6"]
    scenes = ["scenario_1"]          # fixed-layout scenes, by name or TOML path
    random_scenes = 0                # plus this many `random` terrains of the test split
    random_seeds = 1                 # seeds per random terrain (default: all of `seeds`)
    methods = ["pure_pursuit", "oracle", "scate"]
    seeds = 2                        # episode seeds 0..seeds-1, or an explicit list

    [env]                            # fields of scate_gym.env.EnvConfig (not vehicle/scene)
    lidar = "hdl32"
    start_jitter_m = 0.5
    start_jitter_yaw_deg = 5.0

    [sensor]
    range_noise_std_m = 0.02         # Gaussian LiDAR range noise, drawn from the episode seed

    [agents.my_planner]              # a method of your own (list it in `methods`), or
    agent = "my_pkg.agents:MyAgent"  # new kwargs for a built-in one
    kwargs = { horizon = 40 }

    [agents.scate]                   # another cost profile for a built-in SMPPI method
    profile = "default"              # (scate_gym.methods.COST_PROFILES; = kwargs.profile)

    [[procedural]]                   # a tier: terrains of a procedural scene's test split
    scene = "random_hard"            # by name or TOML path (layout_seed unset)
    count = 20                       # the first `count` terrains of the test split, or
    solvable = true                  # the first `count` with a route for every vehicle
    seeds = 1                        # episodes per terrain (default: all of `seeds`)

    [compare]                        # paired comparisons of the report (scate_gym.bench.report)
    reference = "scate"
    alpha = 0.05

    [[findings]]                     # rules of scate_gym.bench.findings (default: the paper's)
    id = "..."

Each cell (vehicle, scene, method) runs once per episode seed; the seed is the env's
``reset(seed=)`` (start pose jitter, sensor noise) and the agent's ``seed`` keyword (its
sampling); a random terrain runs the first ``random_seeds`` of them (all by default), so with
``random_seeds = 1`` the ``random`` cell of a method is one episode on each of
``random_scenes`` terrains. A ``random`` scene ``k`` is terrain ``test_seeds[0] + k`` of
``terrains/random.toml`` (``split = "test"``), never one the RL baselines trained on.

A ``[[procedural]]`` tier runs ``count`` terrains of its scene's test split, ``seeds`` episodes
each (its key ``vehicle/<scene>@<terrain>/method/seed``). With ``solvable = true`` they are the
first ``count`` on which every suite vehicle has a route
(:func:`scate_gym.solvable.solvable_seeds`, cached), found once, when the suite's jobs, manifest
or digest are first asked for; the chosen terrains are part of :meth:`Suite.as_dict` (a tier's
``terrain_seeds``, which a suite file may also list itself) and of the digest. ``[compare]``
and ``[[findings]]`` are checked when the suite is parsed, carried in :meth:`Suite.as_dict` for
the report, and left out of the digest (like ``description``): they judge the rows, they do not
change them.

Methods are names in :data:`scate_gym.methods.METHODS` (the built-in navigators, taken by import
string so this module never imports torch) or tables of the suite's own ``[agents]``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from math import inf
from pathlib import Path
from typing import Any, ClassVar

from scate_gym.config import Bound, at_least, check_bounds, check_keys, load_toml
from scate_gym.env import EnvConfig
from scate_gym.methods import COST_PROFILES, METHODS, MethodSpec
from scate_gym.terrain_spec import load_scene
from scate_gym.vehicle import load_vehicle

__all__ = [
    "SUITES_DIR",
    "Job",
    "ProceduralTier",
    "Suite",
    "load_suite",
    "parse_suite",
    "scene_id",
    "suite_names",
]


def _suites_dir() -> Path:
    package = Path(__file__).resolve().parents[1]
    for candidate in (package / "suites", package.parent / "benchmarks" / "suites"):
        if candidate.is_dir():
            return candidate
    return package.parent / "benchmarks" / "suites"


SUITES_DIR = _suites_dir()
"""Where suites are looked up by name: ``benchmarks/suites`` of the source checkout, shipped in
the wheel as ``scate_gym/suites``."""

RANDOM_SCENE = "random"


_SUITE_KEYS = (
    "name",
    "description",
    "vehicles",
    "scenes",
    "random_scenes",
    "random_seeds",
    "methods",
    "seeds",
    "max_steps",
    "env",
    "sensor",
    "agents",
    "procedural",
    "compare",
    "findings",
)
_TIER_KEYS = ("scene", "count", "solvable", "seeds", "terrain_seeds")
_NOT_DIGESTED = ("description", "compare", "findings")
_ENV_FORBIDDEN = ("vehicle", "scene", "split")
_SENSOR_KEYS = ("range_noise_std_m",)


@dataclass(frozen=True)
class Job:
    """One episode of a suite."""

    vehicle: str
    scene: str
    terrain_seed: int | None
    """Terrain of a procedural scene (``random`` or a tier; test split), ``None`` for a fixed
    layout."""
    method: str
    seed: int

    @property
    def scene_id(self) -> str:
        """The scene's name: as given, or the file stem of a scene TOML path."""
        return scene_id(self.scene)

    @property
    def scene_label(self) -> str:
        """``scenario_1``, or ``random@1000003`` / ``random_hard@5000007`` for a procedural
        terrain."""
        sid = self.scene_id
        return sid if self.terrain_seed is None else f"{sid}@{self.terrain_seed}"

    @property
    def key(self) -> str:
        """Unique, stable id: ``vehicle/scene[@terrain]/method/seed``."""
        return f"{self.vehicle}/{self.scene_label}/{self.method}/{self.seed}"


def scene_id(scene: str) -> str:
    """``scenario_1`` for ``scenario_1``; ``small`` for ``path/to/small.toml``."""
    return Path(scene).stem if scene.endswith(".toml") else scene


@dataclass(frozen=True)
class ProceduralTier:
    """One ``[[procedural]]`` table of a suite: terrains of a procedural scene's test split."""

    scene: str
    """Scene name or TOML path (procedural: ``layout_seed`` unset)."""
    count: int
    """Terrains of the tier (>= 1, at most the test split's size)."""
    solvable: bool = False
    """Only terrains with a route for every suite vehicle (else the first ``count``)."""
    seeds: int | None = None
    """Episodes per terrain (the first ones of the suite's ``seeds``); ``None``: all."""
    terrain_seeds: tuple[int, ...] | None = None
    """The terrains, when given (a suite file or a manifest); ``None``: chosen on first use."""

    @property
    def scene_id(self) -> str:
        """The scene's name (file stem of a TOML path)."""
        return scene_id(self.scene)


@dataclass(frozen=True)
class Suite:
    """A parsed suite (see the module docstring)."""

    name: str
    description: str
    vehicles: tuple[str, ...]
    scenes: tuple[str, ...]
    random_scenes: int
    methods: dict[str, MethodSpec]
    seeds: tuple[int, ...]
    env: dict[str, Any]
    sensor: dict[str, Any]
    max_steps: int | None = None
    random_seeds: int | None = None
    """Seeds per random terrain (the first ones of ``seeds``); ``None``: all."""
    procedural: tuple[ProceduralTier, ...] = ()
    """The ``[[procedural]]`` tiers, in file order."""
    compare: dict[str, Any] | None = None
    """The ``[compare]`` table as given (validated; not part of the digest)."""
    findings: tuple[dict[str, Any], ...] | None = None
    """The ``[[findings]]`` tables as given (validated; not part of the digest)."""
    _tier_seeds: dict[int, tuple[int, ...]] = dataclasses.field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    BOUNDS: ClassVar[dict[str, Bound]] = {
        "random_scenes": at_least(0),
        "seeds": at_least(0),
        "max_steps": at_least(1, none="the env's time limit only"),
        "random_seeds": at_least(1, none="every seed"),
    }
    """Accepted values of each numeric field (:func:`scate_gym.config.check_bounds`); the
    test split's size bounds ``random_scenes`` and ``len(seeds)`` bounds ``random_seeds``
    (checked by :func:`parse_suite`, which knows the scene)."""

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)
        if not self.seeds:
            raise ValueError("seeds must hold at least one episode seed, got ()")
        if self.random_seeds is not None and self.random_seeds > len(self.seeds):
            raise ValueError(
                f"random_seeds must be in 1..{len(self.seeds)} (the number of seeds), "
                f"got {self.random_seeds}"
            )

    def episode_seeds(self, terrain_seed: int | None) -> tuple[int, ...]:
        """The episode seeds of a fixed scene (``None``) or a random terrain."""
        if terrain_seed is None or self.random_seeds is None:
            return self.seeds
        return self.seeds[: self.random_seeds]

    def terrain_seeds(self) -> tuple[int, ...]:
        """The ``random`` terrains of the suite (test split, in order)."""
        if self.random_scenes == 0:
            return ()
        lo, _ = load_scene(RANDOM_SCENE).test_seeds
        return tuple(lo + k for k in range(self.random_scenes))

    def tier_seeds(self, index: int) -> tuple[int, ...]:
        """The terrains of tier ``procedural[index]`` (test split, ascending): as given, the
        first ``count`` of the split, or (``solvable``) the first ``count`` with a route for
        every vehicle, found once per suite object and cached on disk by
        :func:`scate_gym.solvable.solvable_seeds`.

        Raises:
            ValueError: fewer than ``count`` solvable terrains in the split.
        """
        if index in self._tier_seeds:
            return self._tier_seeds[index]
        tier = self.procedural[index]
        if tier.terrain_seeds is not None:
            seeds = tier.terrain_seeds
        elif tier.solvable:
            from scate_gym.solvable import solvable_seeds

            specs = [load_vehicle(v) for v in self.vehicles]
            try:
                found = solvable_seeds(tier.scene, specs, "test", tier.count)
            except ValueError as exc:
                raise ValueError(
                    f"suite {self.name!r} [[procedural]] {tier.scene!r}: {exc}"
                ) from exc
            seeds = tuple(int(s) for s in found)
        else:
            lo, _ = load_scene(tier.scene).test_seeds
            seeds = tuple(lo + k for k in range(tier.count))
        self._tier_seeds[index] = seeds
        return seeds

    def _procedural_scenes(self) -> list[tuple[str, int, tuple[int, ...]]]:
        """``(scene, terrain, episode seeds)`` of every procedural terrain, in order."""
        out = [(RANDOM_SCENE, t, self.episode_seeds(t)) for t in self.terrain_seeds()]
        for i, tier in enumerate(self.procedural):
            episodes = self.seeds if tier.seeds is None else self.seeds[: tier.seeds]
            out += [(tier.scene, t, episodes) for t in self.tier_seeds(i)]
        return out

    def jobs(self) -> list[Job]:
        """Every episode, scene-major (fixed scenes, ``random`` terrains, tiers), then
        vehicle, method, seed: a run stopped partway (the runner goes in this order) holds
        every vehicle and method on the scenes and terrains it reached."""
        scenes: list[tuple[str, int | None, tuple[int, ...]]] = [
            (s, None, self.seeds) for s in self.scenes
        ]
        scenes += self._procedural_scenes()
        return [
            Job(v, s, t, m, seed)
            for s, t, episodes in scenes
            for v in self.vehicles
            for m in self.methods
            for seed in episodes
        ]

    def _scene_ids(self) -> tuple[str, ...]:
        return tuple(scene_id(s) for s in self.scenes)

    def scene_names(self) -> tuple[str, ...]:
        """Every scene name of the suite: fixed, ``random`` (when used), then the tiers'."""
        names = [*self._scene_ids(), *((RANDOM_SCENE,) if self.random_scenes else ())]
        return (*names, *(t.scene_id for t in self.procedural))

    def env_kwargs(self, job: Job) -> dict[str, Any]:
        """``gym.make("ScaTE-OffRoad-v0", **kwargs)`` for ``job``."""
        kwargs: dict[str, Any] = {**self.env, "vehicle": job.vehicle, "scene": job.scene}
        if job.terrain_seed is not None:
            kwargs["split"] = "test"
        noise = float(self.sensor.get("range_noise_std_m", 0.0))
        lidar = kwargs.get("lidar", "hdl32")
        if noise > 0 and lidar is not None:
            from scate_gym.lidar import make_lidar_config

            cfg = make_lidar_config(lidar)
            kwargs["lidar"] = {**dataclasses.asdict(cfg), "range_noise_std_m": noise}
        return kwargs

    def as_dict(self) -> dict[str, Any]:
        """JSON-able content (what the results folder's manifest stores and hashes;
        ``random_seeds``, ``procedural``, ``compare`` and ``findings`` only when set, so suites
        without them keep their digest). A ``solvable`` tier's terrains are found here on
        first use (:meth:`tier_seeds`)."""
        content = {
            "name": self.name,
            "description": self.description,
            "vehicles": list(self.vehicles),
            "scenes": list(self.scenes),
            "random_scenes": self.random_scenes,
            "methods": {k: v.as_dict() for k, v in self.methods.items()},
            "seeds": list(self.seeds),
            "max_steps": self.max_steps,
            "env": dict(self.env),
            "sensor": dict(self.sensor),
        }
        if self.random_seeds is not None:
            content["random_seeds"] = self.random_seeds
        if self.procedural:
            tiers = []
            for i, tier in enumerate(self.procedural):
                entry: dict[str, Any] = {
                    "scene": tier.scene,
                    "count": tier.count,
                    "solvable": tier.solvable,
                    "terrain_seeds": list(self.tier_seeds(i)),
                }
                if tier.seeds is not None:
                    entry["seeds"] = tier.seeds
                tiers.append(entry)
            content["procedural"] = tiers
        if self.compare is not None:
            content["compare"] = dict(self.compare)
        if self.findings is not None:
            content["findings"] = [dict(r) for r in self.findings]
        return content

    def digest(self) -> str:
        """sha256 of :meth:`as_dict` without ``description``, ``compare`` and ``findings``
        (which describe or judge the rows, not make them): what makes two suites the same
        experiment."""
        content = {k: v for k, v in self.as_dict().items() if k not in _NOT_DIGESTED}
        blob = json.dumps(content, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()

    def select(
        self,
        *,
        vehicles: list[str] | None = None,
        scenes: list[str] | None = None,
        methods: list[str] | None = None,
        seeds: int | None = None,
    ) -> list[Job]:
        """The suite's jobs restricted to some vehicles, scenes (``random`` or a tier's scene
        for all its terrains), methods, and the first ``seeds`` seeds.

        Raises:
            ValueError: a name that is not in the suite (naming it and the suite's).
        """
        for what, asked, have in (
            ("vehicle", vehicles, self.vehicles),
            ("scene", scenes, self.scene_names()),
            ("method", methods, tuple(self.methods)),
        ):
            for name in asked or ():
                if name not in have:
                    raise ValueError(
                        f"suite {self.name!r} has no {what} {name!r}; it has {list(have)}"
                    )
        if seeds is not None and not 1 <= seeds <= len(self.seeds):
            raise ValueError(f"--seeds must be in 1..{len(self.seeds)} for suite {self.name!r}")
        keep_seeds = set(self.seeds[: seeds or len(self.seeds)])
        return [
            j
            for j in self.jobs()
            if (not vehicles or j.vehicle in vehicles)
            and (not scenes or j.scene_id in scenes)
            and (not methods or j.method in methods)
            and j.seed in keep_seeds
        ]


def suite_names() -> list[str]:
    """Names of the suites in :data:`SUITES_DIR`."""
    return sorted(p.stem for p in SUITES_DIR.glob("*.toml"))


def _str_list(raw: Any, key: str, where: str) -> tuple[str, ...]:
    if not isinstance(raw, list) or not raw or not all(isinstance(x, str) for x in raw):
        raise ValueError(f"{where}: {key!r} must be a non-empty list of strings, got {raw!r}")
    if len(set(raw)) != len(raw):
        raise ValueError(f"{where}: {key!r} lists a name twice: {raw!r}")
    return tuple(raw)


def _methods(raw: dict[str, Any], where: str) -> dict[str, MethodSpec]:
    names = _str_list(raw.get("methods"), "methods", where)
    custom = raw.get("agents", {})
    if not isinstance(custom, dict):
        raise ValueError(f"{where}: [agents] must be a table of [agents.<method>] tables")
    unused = sorted(set(custom) - set(names))
    if unused:
        raise ValueError(f"{where}: [agents.{unused[0]}] is defined but not listed in 'methods'")
    out: dict[str, MethodSpec] = {}
    for name in names:
        table = custom.get(name)
        if table is None:
            if name not in METHODS:
                raise ValueError(
                    f"{where}: unknown method {name!r}; built-in methods are "
                    f"{sorted(METHODS)} (or define [agents.{name}] with agent = 'module:Class')"
                )
            out[name] = METHODS[name]
            continue
        if not isinstance(table, dict):
            raise ValueError(f"{where}: [agents.{name}] must be a table")
        unknown = sorted(set(table) - {"agent", "kwargs", "description", "profile"})
        if unknown:
            raise ValueError(
                f"{where}: [agents.{name}] has unknown key(s) {unknown}; valid keys are "
                "['agent', 'description', 'kwargs', 'profile']"
            )
        base = METHODS.get(name)
        agent = table.get("agent", base.agent if base else None)
        if not isinstance(agent, str) or ":" not in agent:
            raise ValueError(f"{where}: [agents.{name}] needs agent = 'module:Class'")
        kwargs = table.get("kwargs", {})
        if not isinstance(kwargs, dict):
            raise ValueError(f"{where}: [agents.{name}].kwargs must be a table")
        same = base is not None and agent == base.agent
        merged = {**(base.kwargs if same else {}), **kwargs}
        if "profile" in table:
            if "profile" in kwargs:
                raise ValueError(
                    f"{where}: [agents.{name}] sets the profile twice (profile and "
                    "kwargs.profile); keep one"
                )
            if same and base is not None and not base.smppi:
                raise ValueError(
                    f"{where}: [agents.{name}].profile: method {name!r} does not plan on a cost "
                    "map, it takes no cost profile"
                )
            merged["profile"] = table["profile"]
        if "profile" in merged and merged["profile"] not in COST_PROFILES:
            raise ValueError(
                f"{where}: [agents.{name}] profile {merged['profile']!r} is not a cost profile; "
                f"valid profiles are {sorted(COST_PROFILES)}"
            )
        description = str(table.get("description", base.description if same else ""))
        if same:
            out[name] = dataclasses.replace(base, kwargs=merged, description=description)
        else:
            out[name] = MethodSpec(agent, merged, description)
    return out


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _tier(table: Any, where: str, n_seeds: int) -> ProceduralTier:
    """One ``[[procedural]]`` table, checked (``where`` names it)."""
    if not isinstance(table, dict):
        raise ValueError(f"{where} must be a table with scene and count")
    check_keys(table, _TIER_KEYS, where)
    scene = table.get("scene")
    if not isinstance(scene, str) or not scene:
        raise ValueError(f"{where}: scene must be a procedural scene's name or TOML path")
    try:
        spec = load_scene(scene)
    except ValueError as exc:
        raise ValueError(f"{where}: scene {scene!r}: {exc}") from exc
    if spec.layout_seed is not None or spec.test_seeds is None:
        raise ValueError(
            f"{where}: scene {scene!r} is a fixed layout (layout_seed set); list it in "
            "'scenes', a tier needs a procedural scene (test_seeds)"
        )
    lo, hi = spec.test_seeds
    given = table.get("terrain_seeds")
    count = table.get("count", len(given) if isinstance(given, list) else None)
    if not _is_int(count) or not 1 <= count <= hi - lo:
        raise ValueError(
            f"{where}: count must be an integer in 1..{hi - lo} (the test split of "
            f"{scene!r}), got {count!r}"
        )
    solvable = table.get("solvable", False)
    if not isinstance(solvable, bool):
        raise ValueError(f"{where}: solvable must be true or false, got {solvable!r}")
    seeds = table.get("seeds")
    if seeds is not None and (not _is_int(seeds) or not 1 <= seeds <= n_seeds):
        raise ValueError(
            f"{where}: seeds must be an integer in 1..{n_seeds} (the number of seeds), "
            f"got {seeds!r}"
        )
    terrain_seeds = None
    if given is not None:
        if (
            not isinstance(given, list)
            or len(given) != count
            or not all(_is_int(t) and lo <= t < hi for t in given)
            or len(set(given)) != len(given)
        ):
            raise ValueError(
                f"{where}: terrain_seeds must be {count} (count) distinct integers of the "
                f"test split [{lo}, {hi}) of {scene!r}, got {given!r}"
            )
        terrain_seeds = tuple(given)
    return ProceduralTier(scene, count, solvable, seeds, terrain_seeds)


def _tiers(raw: Any, where: str, n_seeds: int) -> tuple[ProceduralTier, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, list) or not raw:
        raise ValueError(f"{where}: procedural must be a non-empty array of [[procedural]] tables")
    return tuple(_tier(t, f"{where} [[procedural]][{i}]", n_seeds) for i, t in enumerate(raw))


def _judging(raw: dict[str, Any], where: str) -> tuple[dict | None, tuple[dict, ...] | None]:
    """``[compare]`` and ``[[findings]]``, checked by the report's own parsers."""
    from scate_gym.bench.compare import comparison_settings
    from scate_gym.bench.findings import parse_rules

    compare = raw.get("compare")
    if compare is not None:
        try:
            comparison_settings({"compare": compare})
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from exc
        if not compare:
            raise ValueError(f"{where}: [compare] is empty; set reference and/or alpha")
        compare = dict(compare)
    findings = raw.get("findings")
    if findings is not None:
        if not isinstance(findings, list) or not findings:
            raise ValueError(f"{where}: findings must be a non-empty array of [[findings]] tables")
        parse_rules(findings, where=f"{where} [[findings]]")
        findings = tuple(dict(r) for r in findings)
    return compare, findings


def parse_suite(raw: Mapping[str, Any], where: str = "suite") -> Suite:
    """Build a :class:`Suite` from a parsed TOML mapping, checking every name.

    Raises:
        ValueError: an unknown key, vehicle, scene, method or env field; a malformed value.
    """
    raw = dict(raw)
    check_keys(raw, _SUITE_KEYS, where)
    name = raw.get("name")
    if not isinstance(name, str) or not name:
        raise ValueError(f"{where}: 'name' must be a non-empty string")
    vehicles = _str_list(raw.get("vehicles"), "vehicles", where)
    for v in vehicles:
        try:
            load_vehicle(v)
        except ValueError as exc:
            raise ValueError(f"{where}: vehicle {v!r}: {exc}") from exc
    scenes = tuple(raw.get("scenes", ()))
    if scenes:
        scenes = _str_list(list(scenes), "scenes", where)
    ids = [scene_id(s) for s in scenes]
    if len(set(ids)) != len(ids):
        raise ValueError(f"{where}: two scenes share a name: {list(scenes)}")
    for s in scenes:
        if s == RANDOM_SCENE:
            raise ValueError(
                f"{where}: list fixed-layout scenes in 'scenes' and set random_scenes = N for "
                "N terrains of the random scene's test split"
            )
        try:
            spec = load_scene(s)
        except ValueError as exc:
            raise ValueError(f"{where}: scene {s!r}: {exc}") from exc
        if spec.layout_seed is None:
            raise ValueError(
                f"{where}: scene {s!r} is procedural; use random_scenes = N (random) or a "
                "[[procedural]] table for those"
            )
    random_scenes = raw.get("random_scenes", 0)
    if not isinstance(random_scenes, int) or isinstance(random_scenes, bool) or random_scenes < 0:
        raise ValueError(f"{where}: random_scenes must be an integer >= 0, got {random_scenes!r}")
    if random_scenes:
        lo, hi = load_scene(RANDOM_SCENE).test_seeds
        if random_scenes > hi - lo:
            raise ValueError(f"{where}: random_scenes must be <= {hi - lo} (the test split)")
    methods = _methods(raw, where)
    seeds_raw = raw.get("seeds", 1)
    if isinstance(seeds_raw, int) and not isinstance(seeds_raw, bool):
        if seeds_raw < 1:
            raise ValueError(f"{where}: seeds must be >= 1, got {seeds_raw}")
        seeds = tuple(range(seeds_raw))
    elif (
        isinstance(seeds_raw, list)
        and seeds_raw
        and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds_raw)
        and len(set(seeds_raw)) == len(seeds_raw)
    ):
        seeds = tuple(seeds_raw)
    else:
        raise ValueError(
            f"{where}: seeds must be a count >= 1 or a list of distinct integers >= 0, "
            f"got {seeds_raw!r}"
        )
    procedural = _tiers(raw.get("procedural"), where, len(seeds))
    if not scenes and not random_scenes and not procedural:
        raise ValueError(
            f"{where}: no scenes: give 'scenes', random_scenes > 0 and/or [[procedural]] tiers"
        )
    taken = [*ids, *([RANDOM_SCENE] if random_scenes else [])]
    for tier in procedural:
        if tier.scene_id in taken:
            raise ValueError(
                f"{where}: [[procedural]] scene {tier.scene_id!r} is already in the suite "
                f"(scenes: {taken}); give each scene once"
            )
        taken.append(tier.scene_id)
    compare, findings = _judging(raw, where)
    random_seeds = raw.get("random_seeds")
    if random_seeds is not None:
        if not random_scenes:
            raise ValueError(f"{where}: random_seeds needs random_scenes > 0")
        if (
            not isinstance(random_seeds, int)
            or isinstance(random_seeds, bool)
            or not 1 <= random_seeds <= len(seeds)
        ):
            raise ValueError(
                f"{where}: random_seeds must be an integer in 1..{len(seeds)} (the number of "
                f"seeds), got {random_seeds!r}"
            )
    max_steps = raw.get("max_steps")
    if max_steps is not None and (not isinstance(max_steps, int) or max_steps < 1):
        raise ValueError(f"{where}: max_steps must be an integer >= 1, got {max_steps!r}")
    env = raw.get("env", {})
    if not isinstance(env, dict):
        raise ValueError(f"{where}: [env] must be a table")
    fields = {f.name for f in dataclasses.fields(EnvConfig)}
    for key in env:
        if key in _ENV_FORBIDDEN:
            raise ValueError(f"{where}: [env] must not set {key!r}: the suite's jobs set it")
        if key not in fields:
            raise ValueError(
                f"{where}: [env] has unknown key {key!r}; valid keys are "
                f"{sorted(fields - set(_ENV_FORBIDDEN))}"
            )
    sensor = raw.get("sensor", {})
    if not isinstance(sensor, dict):
        raise ValueError(f"{where}: [sensor] must be a table")
    for key, value in sensor.items():
        if key not in _SENSOR_KEYS:
            raise ValueError(
                f"{where}: [sensor] has unknown key {key!r}; valid keys are {list(_SENSOR_KEYS)}"
            )
        if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value < inf:
            raise ValueError(f"{where}: [sensor].{key} must be a finite number >= 0, got {value!r}")
    try:
        suite = Suite(
            name=name,
            description=str(raw.get("description", "")),
            vehicles=vehicles,
            scenes=scenes,
            random_scenes=random_scenes,
            methods=methods,
            seeds=seeds,
            env=dict(env),
            sensor=dict(sensor),
            max_steps=max_steps,
            random_seeds=random_seeds,
            procedural=procedural,
            compare=compare,
            findings=findings,
        )
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc
    # one env config per vehicle, checked without building a world (a bad field fails here)
    from scate_gym.config import from_dict

    for v in vehicles:
        probe = suite.env_kwargs(Job(v, scenes[0] if scenes else RANDOM_SCENE, None, "", 0))
        lidar = probe.pop("lidar", None)
        from_dict(EnvConfig, probe, where=f"{where} [env]")
        if lidar is not None:
            from scate_gym.lidar import make_lidar_config

            try:
                make_lidar_config(lidar)
            except ValueError as exc:
                raise ValueError(f"{where} [env].lidar: {exc}") from exc
    return suite


def load_suite(name_or_path: str | Path) -> Suite:
    """A suite by name (``benchmarks/suites/<name>.toml``) or by path.

    Raises:
        ValueError: no such suite (listing the known ones), malformed TOML, or any error of
            :func:`parse_suite`.
    """
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or text.endswith(".toml") or "/" in text:
        path = Path(name_or_path)
        if not path.is_file():
            raise ValueError(f"no suite file {path}")
    else:
        path = SUITES_DIR / f"{text}.toml"
        if not path.is_file():
            raise ValueError(f"unknown suite {text!r}; known suites are {suite_names()}")
    return parse_suite(load_toml(path), where=str(path))
