"""The scene and vehicle files a results folder's rows were made with, by sha256.

A row's key names its scene and vehicle, not their content: edit ``terrains/scenario_1.toml``
and a resumed run would add rows of the new scene beside rows of the old one under one name.
So ``suite.json`` keeps ``inputs`` (:func:`input_digests`): the sha256 of every scene and
vehicle TOML of the suite, written when a run starts. A run refuses to start where a file
that has rows in ``results.csv`` changed since (:func:`changed_inputs`, the error names the
file, its rows and the command that removes them, ``scate-bench drop DIR --scenes NAME``), and
``adopt`` leaves the rows of a changed file behind.

What the digests cover: the TOML files. A procedural scene is also its generator's code, and
every episode the env's and the agents' code; those are the package version and the commit,
which each run records. A folder written before ``inputs`` existed gets them at its next run,
so its older rows are taken to be of the files of that moment.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from scate_gym.provenance import sha256_file
from scate_gym.resources import data_dir
from scate_gym.terrain_spec import scene_path

if TYPE_CHECKING:
    from scate_gym.bench.suite import Suite

__all__ = ["INPUT_KINDS", "InputChange", "changed_inputs", "input_digests", "input_file"]

INPUT_KINDS = ("scenes", "vehicles")
"""The keys of ``suite.json``'s ``inputs``; each maps a row's ``scene`` or ``vehicle`` value to
the sha256 of its TOML file."""

_ROW_COLUMN = {"scenes": "scene", "vehicles": "vehicle"}


def input_file(kind: str, name: str) -> Path:
    """The TOML file of a suite's scene or vehicle ``name`` (a shipped name or a path).

    Raises:
        ValueError: ``kind`` is not one of :data:`INPUT_KINDS`, or no such scene or vehicle.
    """
    if kind not in INPUT_KINDS:
        raise ValueError(f"kind must be one of {list(INPUT_KINDS)}, got {kind!r}")
    if name.endswith(".toml"):
        path = Path(name)
    elif kind == "scenes":
        path = scene_path(name)
    else:
        path = data_dir("vehicles") / f"{name}.toml"
    if not path.is_file():
        raise ValueError(f"{kind[:-1]} file {path} does not exist")
    return path


def input_digests(suite: Suite) -> dict[str, dict[str, str]]:
    """``{"scenes": {scene: sha256}, "vehicles": {vehicle: sha256}}`` of every scene and
    vehicle ``suite`` runs, keyed as its ``results.csv`` rows name them (a scene's id, the
    vehicle as the suite gives it). The scenes are the fixed ones, ``random`` when the suite
    draws from it, and the ``[[procedural]]`` tiers'."""
    from scate_gym.bench.suite import RANDOM_SCENE, scene_id

    scenes = list(suite.scenes)
    if suite.random_scenes:
        scenes.append(RANDOM_SCENE)
    scenes += [t.scene for t in suite.procedural]
    return {
        "scenes": {scene_id(s): sha256_file(input_file("scenes", s)) for s in scenes},
        "vehicles": {v: sha256_file(input_file("vehicles", v)) for v in suite.vehicles},
    }


@dataclass(frozen=True)
class InputChange:
    """A scene or vehicle file whose digest differs from the one its rows were made with."""

    kind: str
    """``scenes`` or ``vehicles``."""
    name: str
    """The row value (scene id or vehicle)."""
    recorded: str
    """sha256 in ``suite.json``."""
    current: str
    """sha256 of the file now."""
    rows: int
    """Rows of ``results.csv`` made with the recorded file."""

    def describe(self) -> str:
        """One line for an error message."""
        return (
            f"{self.kind[:-1]} {self.name!r}: {self.rows} row(s) were made with sha256 "
            f"{self.recorded[:12]}, the file is now {self.current[:12]}"
        )


def changed_inputs(
    recorded: Mapping[str, Mapping[str, str]] | None,
    current: Mapping[str, Mapping[str, str]],
    rows: Iterable[Mapping[str, str]],
) -> list[InputChange]:
    """The files of ``current`` whose ``recorded`` digest differs and that have ``rows``.

    A name missing from ``recorded`` (a folder older than ``inputs``, or a scene or vehicle
    new to the folder) is not a change; neither is a changed file without rows.
    """
    if not recorded:
        return []
    rows = list(rows)
    out = []
    for kind in INPUT_KINDS:
        counts = Counter(r.get(_ROW_COLUMN[kind], "") for r in rows)
        before = recorded.get(kind, {})
        for name, digest in current.get(kind, {}).items():
            old = before.get(name)
            if old is not None and old != digest and counts[name]:
                out.append(InputChange(kind, name, old, digest, counts[name]))
    return out
