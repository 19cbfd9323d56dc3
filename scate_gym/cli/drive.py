"""``scate-drive``: run one seeded episode and print its outcome and metrics.

Example::

    scate-drive --vehicle compact_car --scene scenario_1 --seed 0
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from typing import Any

import gymnasium as gym

import scate_gym  # noqa: F401 - registers the environments
from scate_gym.metrics import EpisodeLog, EpisodeMetrics, summarize

__all__ = ["load_agent", "main", "run_episode"]


def load_agent(spec: str, vehicle: Any) -> Any:
    """Instantiate an agent from ``"module:Class"``; ``Class.for_vehicle(vehicle)`` if it has it.

    Raises:
        ValueError: malformed string, module or class not found.
    """
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise ValueError(f"agent must be 'module:Class', got {spec!r}")
    try:
        cls = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"cannot load agent {spec!r}: {exc}") from exc
    factory = getattr(cls, "for_vehicle", None)
    return factory(vehicle) if callable(factory) else cls()


def run_episode(env: gym.Env, agent: Any, seed: int) -> EpisodeMetrics:
    """Run one episode of ``agent`` on ``env`` from ``reset(seed=seed)``."""
    obs, info = env.reset(seed=seed)
    agent.reset()
    log = EpisodeLog.start(env, info)
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(agent.act(obs, info))
        log.record(reward, info)
        done = terminated or truncated
    return summarize(log)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="scate-drive", description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", default="compact_car", help="vehicle name or TOML path")
    ap.add_argument("--scene", default="scenario_1", help="scene name or TOML path")
    ap.add_argument("--seed", type=int, default=0, help="episode seed")
    ap.add_argument(
        "--agent",
        default="scate_gym.agents:PurePursuitAgent",
        help="agent as 'module:Class' (default: straight to the goal, no perception)",
    )
    ap.add_argument("--lidar", default="hdl32", help="LiDAR preset, or 'none'")
    ap.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    lidar = None if args.lidar == "none" else args.lidar
    try:
        env = gym.make("ScaTE-OffRoad-v0", vehicle=args.vehicle, scene=args.scene, lidar=lidar)
        agent = load_agent(args.agent, env.unwrapped.vehicle)
    except ValueError as exc:
        print(f"scate-drive: error: {exc}", file=sys.stderr)
        return 2
    try:
        metrics = run_episode(env, agent, args.seed)
    finally:
        env.close()
    print(f"vehicle={args.vehicle} scene={args.scene} seed={args.seed} agent={args.agent}")
    width = max(len(k) for k in metrics.as_dict())
    for key, value in metrics.as_dict().items():
        shown = f"{value:.3f}" if isinstance(value, float) else str(value)
        print(f"  {key:<{width}}  {shown}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(metrics.as_dict(), fh, indent=2)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
