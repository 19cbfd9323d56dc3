"""Diagnostics of the navigator in the closed loop: the logic behind ``scate-diag cost-terms``
and ``scate-diag costmap-classes``.

:func:`cost_terms` replays an episode and reports the weighted cost terms of each plan and of
chosen rollouts; :func:`costmap_classes` drives an episode and reads the cost map by the true
class under each cell. Both take a built env and agent (an
:class:`~scate_model.nav.agents.SMPPIAgent` or another map agent with ``costmap``, ``cost``
and ``controller``); :func:`suite_episode` builds them exactly as ``scate-bench`` does for
one job of a suite, so that a replay is the episode of that suite's ``results.csv``. Every
function returns a JSON-able dict.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from scate_gym.semantics import OBSTACLE_CLASSES, SemanticClass

__all__ = ["FORCE_CLASSES", "HEIGHT_BINS_M", "cost_terms", "costmap_classes", "suite_episode"]

HEIGHT_BINS_M = ((0.0, 0.1), (0.1, 0.2), (0.2, 0.3), (0.3, 0.6))
"""Bins of true height above the median ground [m] of :func:`costmap_classes`' bump table."""
FORCE_CLASSES = (SemanticClass.GROUND, SemanticClass.BUMP, SemanticClass.TREE, SemanticClass.BUSH)
"""Classes whose predicted wheel force :func:`costmap_classes` reports."""


def suite_episode(suite: str | Path, key: str) -> tuple[gym.Env, Any, int, dict[str, Any] | None]:
    """``(env, agent, seed, reset options)`` of the job ``key`` (e.g.
    ``"suv/scenario_1/scate/0"``) of ``suite`` (a shipped suite name or a suite TOML), built
    as the benchmark runner builds them (same seed, env kwargs, agent kwargs; one thread).
    The caller closes the env.

    Raises:
        ValueError: the suite has no job ``key`` (the message lists a few keys).
    """
    import scate_gym  # noqa: F401 - registers the env
    from scate_gym.bench.runner import _pin_threads, payload_for
    from scate_gym.bench.suite import load_suite
    from scate_gym.episode import load_agent
    from scate_gym.vehicle import load_vehicle

    s = load_suite(suite)
    jobs = s.jobs()
    job = next((j for j in jobs if j.key == key), None)
    if job is None:
        some = [j.key for j in jobs[:5]]
        raise ValueError(f"suite {s.name!r} has no job {key!r}; its keys look like {some}")
    p = payload_for(s, job, None, 1)
    _pin_threads(1)
    agent = load_agent(p["agent"], load_vehicle(job.vehicle), seed=job.seed, **p["agent_kwargs"])
    env = gym.make("ScaTE-OffRoad-v0", **p["env"])
    _pin_threads(1)
    options = None if job.terrain_seed is None else {"terrain_seed": job.terrain_seed}
    return env, agent, job.seed, options


def _rollout_row(agent: Any, i: int, ahead: torch.Tensor, parts: dict[str, torch.Tensor]):
    ctl, cost = agent.controller, agent.cost
    return {
        "rollout": i,
        "ahead_m": float(ahead[i]),
        "final_speed_mps": float(ctl.states[i, -1, 3]),
        "terms": {k: float(v[i]) for k, v in cost.terms.items()},
        "total": float(ctl.costs[i]),
        "uncertainty_parts": {k: float(v[i]) for k, v in parts.items()},
    }


def cost_terms(
    env: gym.Env,
    agent: Any,
    *,
    seed: int,
    steps: int,
    options: dict[str, Any] | None = None,
    every: int = 3,
    ahead: int = 5,
    behind: int = 3,
) -> dict[str, Any]:
    """Drive ``agent`` on ``env`` from ``reset(seed=seed, options=options)`` for at most
    ``steps`` control steps and report the navigator's cost terms.

    Returns ``plans``: every ``every``-th step's ``step``, ``action`` (2,), ``speed_mps`` and
    ``costs`` (each cost term of the plan, weighted by the rollouts' SMPPI weights, as
    ``agent.debug()`` gives them); ``rollouts``: at the last step, the ``ahead`` rollouts that
    get farthest in +x of the world frame over the horizon and the ``behind`` that get least
    far, each with its ``ahead_m`` [m], ``final_speed_mps``, per-rollout ``terms`` (summed over the
    horizon), ``total`` and its Uncertainty split into its summands before ``alpha1``
    (:meth:`~scate_model.nav.costs.NavigationCost.uncertainty_parts`); ``steps`` driven and
    the ``outcome``.
    """
    if steps < 1 or every < 1:
        raise ValueError(f"steps and every must be >= 1, got {steps} and {every}")
    obs, info = env.reset(seed=seed, options=options)
    agent.reset()
    plans = []
    t = 0
    for t in range(steps):
        action = agent.act(obs, info)
        obs, _, terminated, truncated, info = env.step(action)
        if t % every == 0:
            dbg = agent.debug() or {}
            plans.append(
                {
                    "step": t,
                    "action": [float(a) for a in action],
                    "speed_mps": float(info["speed_mps"]),
                    "costs": {k: float(v) for k, v in dbg.get("costs", {}).items()},
                }
            )
        if terminated or truncated:
            break
    ctl, cost = agent.controller, agent.cost
    progress = ctl.states[:, -1, 0] - ctl.states[:, 0, 0]
    order = [int(i) for i in torch.argsort(progress, descending=True)]
    parts = {
        k: v.double().sum(-1) for k, v in cost.uncertainty_parts(*cost.lookups(ctl.states)).items()
    }
    picked = list(dict.fromkeys([*order[:ahead], *order[len(order) - behind :]]))
    return {
        "steps": t + 1,
        "outcome": str(info.get("outcome", "")),
        "plans": plans,
        "rollouts": [_rollout_row(agent, i, progress, parts) for i in picked],
    }


def costmap_classes(
    env: gym.Env,
    agent: Any,
    *,
    seed: int,
    steps: int,
    options: dict[str, Any] | None = None,
    levels: tuple[float, ...] = (0.5, 0.4, 0.3, 0.2, 0.1),
    speed_mps: float = 4.0,
) -> dict[str, Any]:
    """How the cost map reads each true class after ``steps`` control steps of ``agent`` on
    ``env`` (from ``reset(seed=seed, options=options)``).

    Every known cell is labelled by the class under its centre (the terrain's class map; a
    cell holding an obstacle point of the scans takes that obstacle's class). Returns
    ``threshold`` (the map's traversable threshold), ``known_cells``, ``position_m`` (x, y) at
    the end, ``classes`` (per class with >= 5 cells: ``cells``, ``raw_q10_q50`` of the raw
    score of seen cells, ``query_q10_q50`` of the query layer the cost reads (after gap
    filling and inflation), ``query_below``: the share of cells below each of ``levels``),
    ``force`` (for :data:`FORCE_CLASSES`: q50 and q90 of the regression head's front-left peak
    force / static load at ``speed_mps`` heading +x) and ``bump_heights`` (bump cells per bin
    of :data:`HEIGHT_BINS_M` above the median ground height: cells, raw and query share below
    the threshold, force q50).
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    obs, info = env.reset(seed=seed, options=options)
    agent.reset()
    cm = agent.costmap
    n = cm.n
    obstacle_class = np.full(n * n, -1, dtype=np.int64)
    obstacle_ids = [int(c) for c in OBSTACLE_CLASSES]
    for _ in range(steps):
        action = agent.act(obs, info)
        sem = np.asarray(info["lidar_semantic"]).astype(np.int64)
        pts = np.asarray(info["lidar_points_world"], dtype=np.float32)
        hit = np.isin(sem, obstacle_ids) & np.isfinite(pts).all(axis=1)
        if hit.any():
            idx, inside = cm.flat_index(torch.as_tensor(pts[hit, :2]))
            obstacle_class[idx[inside].numpy()] = sem[hit][inside.numpy()]
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    terrain = env.unwrapped.terrain
    cx, cy = cm.cell_centres()
    classes = terrain.class_at(cx, cy).astype(np.int64).ravel()
    classes = np.where(obstacle_class >= 0, obstacle_class, classes)
    height = terrain.height_at(cx, cy).ravel()
    known = cm.known.numpy().ravel().astype(bool)
    seen = cm.seen.numpy().ravel().astype(bool)
    raw = np.where(seen, cm.score.numpy().ravel(), np.nan)
    query = cm.q_score.numpy().ravel()
    thr = float(cm.config.traversable_threshold)

    def q(values: np.ndarray, qs: list[float]) -> list[float | None]:
        values = values[np.isfinite(values)]
        return [float(v) for v in np.quantile(values, qs)] if values.size else [None] * len(qs)

    per_class = {}
    for c in SemanticClass:
        sel = known & (classes == int(c))
        if sel.sum() < 5:
            continue
        per_class[c.name] = {
            "cells": int(sel.sum()),
            "raw_q10_q50": q(raw[sel & seen], [0.1, 0.5]),
            "query_q10_q50": q(query[sel], [0.1, 0.5]),
            "query_below": {f"{x:g}": float(np.mean(query[sel] < x)) for x in levels},
        }
    rows = torch.as_tensor(np.flatnonzero(known))
    force = np.full(n * n, np.nan)
    if len(rows):
        feats = cm.features_at(rows)
        m = len(rows)
        mean, _ = agent.predictor.wheel_force(
            feats,
            torch.full((m,), float(speed_mps)),
            torch.zeros(m),
            torch.zeros(m, dtype=torch.int64),
        )
        force[rows.numpy()] = (mean.double() / agent.spec.static_wheel_load_n).numpy()
    forces = {}
    for c in FORCE_CLASSES:
        sel = known & (classes == int(c))
        if sel.sum() >= 5:
            forces[c.name] = dict(zip(("q50", "q90"), q(force[sel], [0.5, 0.9]), strict=True))
    bumps = []
    bump = known & (classes == int(SemanticClass.BUMP))
    ground = known & (classes == int(SemanticClass.GROUND))
    if bump.any() and ground.any():
        rel = height - np.median(height[ground])
        for lo, hi in HEIGHT_BINS_M:
            sel = bump & (rel >= lo) & (rel < hi)
            if sel.any():
                seen_sel = sel & seen
                raw_below = float(np.mean(raw[seen_sel] < thr)) if seen_sel.any() else None
                bumps.append(
                    {
                        "range_m": [lo, hi],
                        "cells": int(sel.sum()),
                        "raw_below": raw_below,
                        "query_below": float(np.mean(query[sel] < thr)),
                        "force_q50": q(force[sel], [0.5])[0],
                    }
                )
    pos = np.asarray(info["position_m"], dtype=np.float64)
    return {
        "threshold": thr,
        "known_cells": int(known.sum()),
        "position_m": [float(pos[0]), float(pos[1])],
        "classes": per_class,
        "force": forces,
        "bump_heights": bumps,
    }
