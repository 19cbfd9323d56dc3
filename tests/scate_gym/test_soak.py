"""Soak: 200 resets on ``random`` terrains (train split) hold memory and PyBullet clients flat.

Each reset draws a new terrain, so each one builds a new world (terrain generation, a fresh
PyBullet client, the vehicle settling on its springs) and closes the previous one. The scene
is the shipped ``random`` scene on a 30 m x 30 m map with every feature group's count scaled
by the area, so that 200 resets fit the slow tier; ``lidar=None`` leaves the sensor out (its
memory is the ray-cast scene, rebuilt with the terrain and covered by ``test_lidar.py``).
"""

from __future__ import annotations

import dataclasses
import time
import tracemalloc

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest

import scate_gym  # noqa: F401 - registers the env ids
from scate_gym.terrain import SceneSpec, load_scene

RESETS = 200
WARMUP = 20
TRACE_FROM = 160
"""Resets ``WARMUP..TRACE_FROM`` are timed, ``TRACE_FROM..RESETS`` traced by ``tracemalloc``."""
SIDE_M = 30.0
GROWTH_MB = 48.0
"""RSS growth allowed between the end of the warm-up and the last reset [MB] (RSS moves by
+-15 MB from reset to reset with the allocator's free lists; a leaked PyBullet client holds
tens of MB)."""
HEAP_GROWTH_MB = 4.0
"""Growth of the Python heap (``tracemalloc``) allowed over the traced resets [MB]: the last
terrain's arrays (under 1 MB) and nothing per reset. Objects that PyBullet keeps a reference
to add about 0.15 MB per reset on this scene."""


def _open_clients() -> int:
    return sum(p.isConnected(physicsClientId=i) for i in range(256))


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * 4096 / 2**20


def _small_random_scene() -> SceneSpec:
    spec = load_scene("random")
    share = (SIDE_M / spec.size_m[0]) * (SIDE_M / spec.size_m[1])
    groups = {
        f.name: tuple(
            dataclasses.replace(g, count=max(1, round(g.count * share)))
            for g in getattr(spec, f.name)
        )
        for f in dataclasses.fields(spec)
        if f.name.endswith("_groups") and f.name != "trail_groups"
    }
    endpoints = dataclasses.replace(spec.endpoints, distance_m=(16.0, 20.0), margin_m=3.0)
    return dataclasses.replace(spec, size_m=(SIDE_M, SIDE_M), endpoints=endpoints, **groups)


@pytest.mark.slow
def test_200_resets_on_random_terrains_hold_memory_and_clients() -> None:
    scene = _small_random_scene()
    assert scene.layout_seed is None  # procedural: every reset seed draws a terrain
    before = _open_clients()
    rss_base = _rss_mb()
    env = gym.make("ScaTE-OffRoad-v0", scene=scene, split="train", lidar=None)
    terrains = set()
    try:
        for seed in range(RESETS):
            if seed == WARMUP:
                rss_warm = _rss_mb()
                warm = time.perf_counter()
            if seed == TRACE_FROM:
                per_reset_s = (time.perf_counter() - warm) / (TRACE_FROM - WARMUP)
                tracemalloc.start()
            env.reset(seed=seed)
            obs, *_ = env.step(np.array([0.5, 0.0], dtype=np.float32))
            assert np.isfinite(obs["state"]).all(), f"reset seed {seed}"
            terrains.add(env.unwrapped.terrain.seed)
            assert _open_clients() == before + 1, f"clients after reset seed {seed}"
        heap_mb = tracemalloc.get_traced_memory()[0] / 2**20
        rss_end = _rss_mb()
        growth = rss_end - rss_warm
    finally:
        tracemalloc.stop()
        env.close()
    assert _open_clients() == before
    lo, hi = scene.train_seeds
    assert len(terrains) > RESETS * 0.95 and all(lo <= t < hi for t in terrains)
    print(
        f"\nsoak: {RESETS} resets; RSS {rss_base:.0f} MB before the env, {rss_end:.0f} MB with "
        f"it after the last reset ({rss_end - rss_base:.0f} MB for the env); growth after "
        f"warm-up {growth:.1f} MB (Python heap {heap_mb:.1f} MB); {per_reset_s:.2f} s per reset "
        "(reset + one step)"
    )
    assert heap_mb < HEAP_GROWTH_MB, (
        f"the Python heap grew by {heap_mb:.1f} MB over {RESETS - TRACE_FROM} terrain rebuilds"
    )
    assert growth < GROWTH_MB, (
        f"RSS grew by {growth:.1f} MB over {RESETS - WARMUP} terrain rebuilds after warm-up"
    )
