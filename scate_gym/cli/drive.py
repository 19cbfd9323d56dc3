"""``scate-drive``: run one seeded episode and print its outcome and metrics.

Example::

    scate-drive --vehicle compact_car --scene scenario_1 --seed 0 [--record episode.rrd]

``--record`` writes the episode to a Rerun file (needs the ``viz`` extra); open it with
``scate-view episode.rrd``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
from gymnasium.error import DependencyNotInstalled

import scate_gym  # noqa: F401 - registers the environments
from scate_gym.metrics import EpisodeLog, EpisodeMetrics, summarize
from scate_gym.recording import EpisodeRecorder, RecorderConfig, agent_debug, require_rerun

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


def run_episode(
    env: gym.Env,
    agent: Any,
    seed: int,
    *,
    record: str | Path | None = None,
    record_config: RecorderConfig | None = None,
) -> EpisodeMetrics:
    """Run one episode of ``agent`` on ``env`` from ``reset(seed=seed)``.

    Args:
        record: also write the episode to this Rerun ``.rrd`` file (observations, ``info``,
            actions, rewards and the agent's ``debug()`` output, see
            :mod:`scate_gym.recording`).
        record_config: a :class:`~scate_gym.recording.RecorderConfig` for ``record``.

    Raises:
        gymnasium.error.DependencyNotInstalled: ``record`` is given and rerun-sdk is missing.
    """
    obs, info = env.reset(seed=seed)
    agent.reset()
    log = EpisodeLog.start(env, info)
    recorder = None
    if record is not None:
        base = env.unwrapped
        recorder = EpisodeRecorder(
            record,
            base.terrain,
            base.vehicle,
            config=record_config,
            recording_name=f"{base.vehicle.name} {base.terrain.name} seed {seed}",
        )
        recorder.log_reset(obs, info)
    try:
        done = False
        while not done:
            action = agent.act(obs, info)
            if recorder is not None:
                recorder.log_agent(action=action, agent_debug=agent_debug(agent))
            obs, reward, terminated, truncated, info = env.step(action)
            log.record(reward, info)
            if recorder is not None:
                recorder.log_step(obs, info, reward=reward)
            done = terminated or truncated
    finally:
        if recorder is not None:
            recorder.close()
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
    ap.add_argument(
        "--record",
        metavar="PATH.rrd",
        help='also record the episode to a Rerun file (needs pip install "scate-gym[viz]")',
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    lidar = None if args.lidar == "none" else args.lidar
    if args.record is not None:
        error = _check_record(args.record)
        if error:
            print(f"scate-drive: error: {error}", file=sys.stderr)
            return 2
    try:
        env = gym.make("ScaTE-OffRoad-v0", vehicle=args.vehicle, scene=args.scene, lidar=lidar)
        agent = load_agent(args.agent, env.unwrapped.vehicle)
    except ValueError as exc:
        print(f"scate-drive: error: {exc}", file=sys.stderr)
        return 2
    try:
        metrics = run_episode(env, agent, args.seed, record=args.record)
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
    if args.record:
        print(f"recorded {args.record}; open it with: scate-view {args.record}")
    return 0


def _check_record(path: str) -> str | None:
    """Why ``--record path`` cannot work (before the episode runs), or ``None``."""
    if not path.endswith(".rrd"):
        return f"--record needs a .rrd path, got {path!r}"
    try:
        require_rerun()
    except DependencyNotInstalled as exc:
        return f"--record: {exc}"
    return None


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
