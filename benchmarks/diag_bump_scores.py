"""How the learned cost map reads each ground-truth class along one navigation episode.

    python benchmarks/diag_bump_scores.py VEHICLE [SCENE] [SEED] [STEPS] [--costmap JSON] \
        [--contact-share S|none]

e.g. ``python benchmarks/diag_bump_scores.py offroad_6x6 scenario_1 0 60``. Drives the
``scate`` navigator (shipped checkpoint, default settings unless ``--costmap`` gives
:class:`~scate_model.nav.costmap.CostMapConfig` fields as JSON or ``--contact-share`` sets the
share of the vehicle's own contacts the threshold is calibrated on; ``none``: the paper's
0.5) and, at the last perception step, labels every known cell of the map by the true class
under its centre (terrain classes from the class map; a cell with an obstacle point of the
scans is that obstacle's class). Per class it prints the cell count, quantiles of the raw and
query score (the query layer after gap filling and inflation, what the cost reads), the share
below several thresholds and the regression head's predicted force; the bump cells also by
true height above the base ground.
"""

from __future__ import annotations

import json
import sys

import gymnasium as gym
import numpy as np
import torch

import scate_gym  # noqa: F401 - registers the env
from scate_gym.semantics import OBSTACLE_CLASSES, SemanticClass
from scate_model.nav.agents import SMPPIAgent


def main(argv: list[str]) -> int:
    costmap, contact_share = None, "auto"
    if "--costmap" in argv:
        i = argv.index("--costmap")
        costmap = json.loads(argv[i + 1])
        argv = argv[:i] + argv[i + 2 :]
    if "--contact-share" in argv:
        i = argv.index("--contact-share")
        contact_share = None if argv[i + 1] == "none" else float(argv[i + 1])
        argv = argv[:i] + argv[i + 2 :]
    if not 1 <= len(argv) <= 4:
        print(__doc__, file=sys.stderr)
        return 2
    vehicle = argv[0]
    scene = argv[1] if len(argv) > 1 else "scenario_1"
    seed = int(argv[2]) if len(argv) > 2 else 0
    steps = int(argv[3]) if len(argv) > 3 else 60
    torch.set_num_threads(1)
    env = gym.make("ScaTE-OffRoad-v0", vehicle=vehicle, scene=scene)
    agent = SMPPIAgent.for_vehicle(vehicle, seed=seed, costmap=costmap, contact_share=contact_share)
    obs, info = env.reset(seed=seed)
    agent.reset()
    cm = agent.costmap
    n = cm.n
    obstacle_class = np.full(n * n, -1, dtype=np.int64)
    for _ in range(steps):
        action = agent.act(obs, info)
        sem = np.asarray(info["lidar_semantic"]).astype(np.int64)
        pts = np.asarray(info["lidar_points_world"], dtype=np.float32)
        hit = np.isin(sem, list(OBSTACLE_CLASSES))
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
    known = cm.known.numpy().ravel()
    seen = cm.seen.numpy().ravel()
    raw = np.where(seen, cm.score.numpy().ravel(), np.nan)
    query = cm.q_score.numpy().ravel()
    thr = cm.config.traversable_threshold
    pos = np.asarray(info["position_m"])
    print(
        f"{vehicle} {scene} seed {seed}: {steps} steps, at x = {pos[0]:.1f} m, y = {pos[1]:.1f} "
        f"m; threshold {thr:.3f}; {int(known.sum())} known cells"
    )
    levels = (0.5, 0.4, 0.3, 0.2, 0.1)
    print(
        "class     cells  raw q10/q50 (seen)  query q10/q50   query below "
        + " / ".join(f"{x:.1f}" for x in levels)
    )
    for c in SemanticClass:
        sel = known & (classes == int(c))
        if sel.sum() < 5:
            continue
        r, q = raw[sel & seen], query[sel]
        rq = np.nanquantile(r, [0.1, 0.5]) if r.size else (np.nan, np.nan)
        below = " / ".join(f"{np.mean(q < x):.2f}" for x in levels)
        print(
            f"{c.name:8s} {int(sel.sum()):6d}  {rq[0]:.2f} / {rq[1]:.2f}           "
            f"{np.quantile(q, 0.1):.2f} / {np.quantile(q, 0.5):.2f}     {below}"
        )
    # the regression head at 4 m/s heading +x, front-left wheel, on every known cell
    rows = torch.as_tensor(np.flatnonzero(known))
    feats = cm.features_at(rows)
    m = len(rows)
    mean, _ = agent.predictor.wheel_force(
        feats, torch.full((m,), 4.0), torch.zeros(m), torch.zeros(m, dtype=torch.int64)
    )
    static = agent.spec.static_wheel_load_n
    force = np.full(n * n, np.nan)
    force[rows.numpy()] = (mean / static).numpy()
    print("predicted front-left peak force / static load at 4 m/s: class  q50  q90")
    for c in (SemanticClass.GROUND, SemanticClass.BUMP, SemanticClass.TREE, SemanticClass.BUSH):
        sel = known & (classes == int(c))
        if sel.sum() >= 5:
            q = np.quantile(force[sel], [0.5, 0.9])
            print(f"  {c.name:8s} {q[0]:.2f}  {q[1]:.2f}")
    bump = known & (classes == int(SemanticClass.BUMP))
    if bump.any():
        base = np.median(height[known & (classes == int(SemanticClass.GROUND))])
        rel = height - base
        print("bump cells by height above the ground: range  cells  raw<thr  query<thr  force q50")
        for lo, hi in ((0.0, 0.1), (0.1, 0.2), (0.2, 0.3), (0.3, 0.6)):
            sel = bump & (rel >= lo) & (rel < hi)
            if sel.any():
                r_low, q_low = np.mean(raw[sel & seen] < thr), np.mean(query[sel] < thr)
                f50 = np.median(force[sel])
                print(
                    f"  {lo:.1f}-{hi:.1f} m  {int(sel.sum()):5d}  {r_low:.2f}     {q_low:.2f}"
                    f"       {f50:.2f}"
                )
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
