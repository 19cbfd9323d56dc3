"""Which terrains a collection drives: seed lists, splits, and rebuilding a dataset's terrain.

A fixed-layout scene (``train``, ``eval``, ``scenario_*``) has one terrain, its ``layout_seed``.
A procedural scene (``random``) has a terrain per seed, and its seeds come in splits:

- ``test``: the scene's ``test_seeds``; never collected for training.
- ``val``: the last tenth (:data:`VAL_FRACTION`) of the scene's ``train_seeds``, for model
  choices (``[900000, 1000000)`` for ``random``).
- ``train``: the rest of ``train_seeds`` (``[0, 900000)`` for ``random``).

The three are disjoint, so a training set, a validation set and a test set collected with their
``--split`` never share a terrain. A dataset records its scene, its split, its terrain seeds and
each terrain's digest (:func:`terrain_digest`); :func:`dataset_terrain` rebuilds the terrain of
any of its seeds and checks the digest, so evaluation labels points on the very terrain they were
collected on.
"""

from __future__ import annotations

import hashlib
import re
from typing import Any

import numpy as np

from scate_gym.terrain import Terrain, generate, load_scene
from scate_gym.terrain_spec import SceneSpec

__all__ = [
    "SPLITS",
    "VAL_FRACTION",
    "TerrainMismatchError",
    "check_terrain_seeds",
    "dataset_terrain",
    "dataset_terrain_seeds",
    "format_seeds",
    "parse_seeds",
    "split_range",
    "terrain_digest",
]

SPLITS = ("train", "val", "test")
"""The seed splits of a procedural scene (module docstring)."""
VAL_FRACTION = 0.1
"""Share of a procedural scene's ``train_seeds``, taken from their end, that forms ``val``."""

_ITEM = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")


class TerrainMismatchError(ValueError):
    """A dataset's terrain rebuilt today differs from the one it was collected on."""


def split_range(spec: SceneSpec, split: str) -> tuple[int, int]:
    """Half-open seed range ``[first, last)`` of ``split`` in procedural scene ``spec``.

    Raises:
        ValueError: an unknown split (the valid ones are named), a fixed-layout scene, or a
            train range too short to hold a validation subset.
    """
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; valid splits are {list(SPLITS)}")
    if spec.train_seeds is None or spec.test_seeds is None:
        raise ValueError(
            f"scene {spec.name!r} has a fixed layout (layout_seed = {spec.layout_seed}): it has "
            "no seed splits; terrain seeds and a split are for procedural scenes such as 'random'"
        )
    if split == "test":
        return (int(spec.test_seeds[0]), int(spec.test_seeds[1]))
    a0, a1 = int(spec.train_seeds[0]), int(spec.train_seeds[1])
    n_val = int((a1 - a0) * VAL_FRACTION)
    if n_val < 1 or a1 - a0 - n_val < 1:
        raise ValueError(
            f"scene {spec.name!r}: train_seeds {[a0, a1]} are too few to split off a "
            "validation subset"
        )
    cut = a1 - n_val
    return (a0, cut) if split == "train" else (cut, a1)


def parse_seeds(text: str) -> tuple[int, ...]:
    """Seeds from ``"1000000-1000004,1000010"``: integers and inclusive ranges ``A-B``,
    comma-separated, in the order given.

    Raises:
        ValueError: a malformed item, a range with B < A, or a seed given twice.
    """
    seeds: list[int] = []
    for item in str(text).split(","):
        m = _ITEM.match(item)
        if m is None:
            raise ValueError(
                f"terrain seeds {text!r}: item {item.strip()!r} is not an integer or an "
                "inclusive range A-B; write e.g. '1000000-1000004' or '0-99,200'"
            )
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise ValueError(f"terrain seeds {text!r}: range {lo}-{hi} ends before it starts")
        seeds.extend(range(lo, hi + 1))
    if len(set(seeds)) != len(seeds):
        dup = sorted({s for s in seeds if seeds.count(s) > 1})
        raise ValueError(f"terrain seeds {text!r}: seed(s) {dup[:5]} given twice")
    return tuple(seeds)


def format_seeds(seeds: list[int] | tuple[int, ...]) -> str:
    """The inverse of :func:`parse_seeds` for sorted seeds: runs of consecutive seeds as
    ``A-B`` (``[1, 2, 3, 7]`` -> ``"1-3,7"``)."""
    parts: list[str] = []
    s = sorted(int(v) for v in seeds)
    i = 0
    while i < len(s):
        j = i
        while j + 1 < len(s) and s[j + 1] == s[j] + 1:
            j += 1
        parts.append(f"{s[i]}-{s[j]}" if j > i else f"{s[i]}")
        i = j + 1
    return ",".join(parts)


def check_terrain_seeds(spec: SceneSpec, seeds: tuple[int, ...], split: str) -> None:
    """Raise ``ValueError`` unless every seed lies in ``split`` of ``spec``.

    A test-split seed asked for as ``train`` or ``val`` is refused in so many words: test
    terrains are never collected for training or model choice.
    """
    lo, hi = split_range(spec, split)
    if not seeds:
        raise ValueError("terrain seeds: give at least one seed")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
            raise ValueError(f"terrain seed {s!r}: seeds are non-negative integers")
    bad = [int(s) for s in seeds if not lo <= s < hi]
    if not bad:
        return
    t0, t1 = split_range(spec, "test")
    in_test = [s for s in bad if t0 <= s < t1]
    if split != "test" and in_test:
        raise ValueError(
            f"terrain seed(s) {format_seeds(in_test)} belong to the test split [{t0}, {t1}) of "
            f"scene {spec.name!r}: test terrains are never collected for {split}; the {split} "
            f"split is seeds [{lo}, {hi})"
        )
    ranges = {name: split_range(spec, name) for name in SPLITS}
    where = {
        s: next((n for n, (a, b) in ranges.items() if a <= s < b), "no split") for s in bad[:5]
    }
    raise ValueError(
        f"terrain seed(s) {format_seeds(bad)} are outside the {split} split [{lo}, {hi}) of scene "
        f"{spec.name!r} (they lie in: {where}); the splits are "
        + ", ".join(f"{n} [{a}, {b})" for n, (a, b) in ranges.items())
    )


def terrain_digest(terrain: Terrain) -> str:
    """sha256 (hex) of a terrain's heights, classes, grid and obstacles: equal digests, same
    terrain."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(terrain.heights_m, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(terrain.classes, dtype=np.int8).tobytes())
    h.update(repr((terrain.cell_size_m, terrain.x_min_m, terrain.y_min_m)).encode())
    for ob in terrain.obstacles:
        h.update(repr((ob.kind, ob.semantic_class, ob.position_m, ob.size_m, ob.yaw_rad)).encode())
    return h.hexdigest()


def dataset_terrain(manifest: dict[str, Any], seed: int | None = None) -> Terrain:
    """Rebuild the terrain a dataset was collected on.

    Args:
        manifest: a dataset manifest (``PUDataset.manifest``).
        seed: the terrain seed (one of the dataset's); ``None`` for a single-terrain dataset.

    Raises:
        ValueError: the scene cannot be loaded (its name or path is in the message), ``seed`` is
            not one of the dataset's.
        TerrainMismatchError: the rebuilt terrain's digest differs from the recorded one (the
            terrain generator or the scene file changed since the collection).
    """
    scene = manifest["scene"]
    seeds = dataset_terrain_seeds(manifest)
    if seed is None:
        if len(seeds) != 1:
            raise ValueError(f"the dataset holds {len(seeds)} terrains; name one of {seeds[:5]}")
        seed = seeds[0]
    if int(seed) not in seeds:
        raise ValueError(f"terrain seed {seed} is not in this dataset; it holds {seeds[:10]}")
    spec = load_scene(manifest["config"]["scene"])
    terrain = generate(spec, int(seed))
    expected = scene.get("terrain_sha256", {}).get(str(seed))
    if expected is not None and terrain_digest(terrain) != expected:
        raise TerrainMismatchError(
            f"terrain {seed} of scene {manifest['config']['scene']!r} rebuilds differently from "
            f"the one collected (sha256 {expected[:12]}...): the scene file or the terrain "
            "generator changed since; recollect the dataset"
        )
    return terrain


def dataset_terrain_seeds(manifest: dict[str, Any]) -> list[int]:
    """The terrain seeds of a dataset, in collection order (one for a fixed scene)."""
    scene = manifest["scene"]
    if "terrain_seeds" in scene:
        return [int(s) for s in scene["terrain_seeds"]]
    return [int(scene["terrain_seed"])]
