"""Replay one benchmark episode step by step and print the navigator's cost terms.

    python benchmarks/diag_cost_terms.py SUITE KEY STEPS

e.g. ``python benchmarks/diag_cost_terms.py paper suv/scenario_1/no_classification/0 40``.
Every 3rd control step: the action, the speed and the weighted cost terms of the plan; at the
end, the terms of the 5 rollouts that get farthest ahead and the 3 that go farthest back, each
with its Uncertainty split into its summands (``NavigationCost.uncertainty_parts``). The
env and agent are built exactly as the runner builds them for that job (same seed, jitter,
noise), so the replay is the episode of ``results.csv``.
"""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np
import torch

import scate_gym  # noqa: F401 - registers the env
from scate_gym.bench.runner import _pin_threads, payload_for
from scate_gym.bench.suite import load_suite
from scate_gym.episode import load_agent
from scate_gym.vehicle import load_vehicle


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    suite, key, steps = load_suite(argv[0]), argv[1], int(argv[2])
    job = next((j for j in suite.jobs() if j.key == key), None)
    if job is None:
        print(f"suite {suite.name!r} has no job {key!r}", file=sys.stderr)
        return 2
    p = payload_for(suite, job, None, 1)
    _pin_threads(1)
    agent = load_agent(p["agent"], load_vehicle(job.vehicle), seed=job.seed, **p["agent_kwargs"])
    env = gym.make("ScaTE-OffRoad-v0", **p["env"])
    options = None if job.terrain_seed is None else {"terrain_seed": job.terrain_seed}
    obs, info = env.reset(seed=job.seed, options=options)
    agent.reset()
    for t in range(steps):
        action = agent.act(obs, info)
        obs, _, terminated, truncated, info = env.step(action)
        if t % 3 == 0:
            terms = {k: round(v, 1) for k, v in agent.debug()["costs"].items()}
            print(
                t, "action", np.round(action, 2), "speed", round(float(info["speed_mps"]), 2), terms
            )
        if terminated or truncated:
            break
    ctl, cost = agent.controller, agent.cost
    ahead = ctl.states[:, -1, 0] - ctl.states[:, 0, 0]
    order = torch.argsort(ahead, descending=True)
    parts = {
        k: v.double().sum(-1) for k, v in cost.uncertainty_parts(*cost.lookups(ctl.states)).items()
    }
    for i in [int(i) for i in (*order[:5], *order[-3:])]:
        terms = {k: round(float(v[i]), 1) for k, v in cost.terms.items()}
        print(
            f"rollout ahead {float(ahead[i]):.2f} m, final speed "
            f"{float(ctl.states[i, -1, 3]):.2f} m/s: {terms}, total {float(ctl.costs[i]):.1f}"
        )
        print("   Uncertainty before alpha1:", {k: round(float(v[i]), 1) for k, v in parts.items()})
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
