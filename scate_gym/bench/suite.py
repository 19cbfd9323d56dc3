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

Each cell (vehicle, scene, method) runs once per episode seed; the seed is the env's
``reset(seed=)`` (start pose jitter, sensor noise) and the agent's ``seed`` keyword (its
sampling); a random terrain runs the first ``random_seeds`` of them (all by default), so with
``random_seeds = 1`` the ``random`` cell of a method is one episode on each of
``random_scenes`` terrains. A ``random`` scene ``k`` is terrain ``test_seeds[0] + k`` of
``terrains/random.toml`` (``split = "test"``), never one the RL baselines trained on.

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

from scate_gym.config import Bound, at_least, check_bounds, load_toml
from scate_gym.env import EnvConfig
from scate_gym.methods import COST_PROFILES, METHODS, MethodSpec
from scate_gym.terrain_spec import load_scene
from scate_gym.vehicle import load_vehicle

__all__ = [
    "SUITES_DIR",
    "Job",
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
)
_ENV_FORBIDDEN = ("vehicle", "scene", "split")
_SENSOR_KEYS = ("range_noise_std_m",)


@dataclass(frozen=True)
class Job:
    """One episode of a suite."""

    vehicle: str
    scene: str
    terrain_seed: int | None
    """Terrain of a ``random`` scene (test split), ``None`` for a fixed layout."""
    method: str
    seed: int

    @property
    def scene_id(self) -> str:
        """The scene's name: as given, or the file stem of a scene TOML path."""
        return scene_id(self.scene)

    @property
    def scene_label(self) -> str:
        """``scenario_1``, or ``random@1000003`` for a random terrain."""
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

    def jobs(self) -> list[Job]:
        """Every episode, vehicle-major then scene, method, seed."""
        scenes: list[tuple[str, int | None]] = [(s, None) for s in self.scenes]
        scenes += [(RANDOM_SCENE, t) for t in self.terrain_seeds()]
        return [
            Job(v, s, t, m, seed)
            for v in self.vehicles
            for s, t in scenes
            for m in self.methods
            for seed in self.episode_seeds(t)
        ]

    def _scene_ids(self) -> tuple[str, ...]:
        return tuple(scene_id(s) for s in self.scenes)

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
        ``random_seeds`` only when set, so suites without it keep their digest)."""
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
        return content

    def digest(self) -> str:
        """sha256 of :meth:`as_dict` (the description excluded): what makes two suites the
        same experiment."""
        content = {k: v for k, v in self.as_dict().items() if k != "description"}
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
        """The suite's jobs restricted to some vehicles, scenes (``random`` for all random
        terrains), methods, and the first ``seeds`` seeds.

        Raises:
            ValueError: a name that is not in the suite (naming it and the suite's).
        """
        for what, asked, have in (
            ("vehicle", vehicles, self.vehicles),
            (
                "scene",
                scenes,
                (*self._scene_ids(), *((RANDOM_SCENE,) if self.random_scenes else ())),
            ),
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


def parse_suite(raw: Mapping[str, Any], where: str = "suite") -> Suite:
    """Build a :class:`Suite` from a parsed TOML mapping, checking every name.

    Raises:
        ValueError: an unknown key, vehicle, scene, method or env field; a malformed value.
    """
    raw = dict(raw)
    unknown = sorted(set(raw) - set(_SUITE_KEYS))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; valid keys are {sorted(_SUITE_KEYS)}")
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
            raise ValueError(f"{where}: scene {s!r} is procedural; use random_scenes = N for those")
    random_scenes = raw.get("random_scenes", 0)
    if not isinstance(random_scenes, int) or isinstance(random_scenes, bool) or random_scenes < 0:
        raise ValueError(f"{where}: random_scenes must be an integer >= 0, got {random_scenes!r}")
    if random_scenes:
        lo, hi = load_scene(RANDOM_SCENE).test_seeds
        if random_scenes > hi - lo:
            raise ValueError(f"{where}: random_scenes must be <= {hi - lo} (the test split)")
    if not scenes and not random_scenes:
        raise ValueError(f"{where}: no scenes: give 'scenes' and/or random_scenes > 0")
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
