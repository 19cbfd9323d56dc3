"""``scate-drive``: run one seeded episode and print its outcome and metrics.

Example::

    scate-drive --vehicle compact_car --scene scenario_1 --seed 0 [--record episode.rrd]
    scate-drive --vehicle compact_car --scene scenario_1 --policy scate [--checkpoint PATH]

Without ``--policy`` or ``--agent`` the driver is the perception-free pure pursuit to the goal.
``--policy`` picks a navigator of :mod:`scate_model.nav.agents` (Smooth MPPI on a cost map):
``scate``, ``no_classification``, ``no_regression``, ``wheel_impact`` (learned, from
``--checkpoint``, default the shipped ``scate_model/checkpoints/<vehicle>/scate.pt``),
``oracle`` (ground-truth classes and heights), ``geometric`` (slope and roughness of the LiDAR
height map), or ``pure_pursuit``; with ``--policy`` the run also writes a PNG of the path over the
terrain with the final cost map (``--png``). ``--contact-share`` sets the learned policies' map
threshold (default ``auto``: the vehicle's own 1 % contact score; ``none``: the paper's 0.5),
and the threshold used is printed. ``scate_model`` (and so torch) is imported only for those
policies. Besides the metrics it prints the fraction of the path length over BUMP cells.

``--record`` writes the episode to a Rerun file (needs the ``viz`` extra); open it with
``scate-view episode.rrd``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.error import DependencyNotInstalled

import scate_gym  # noqa: F401 - registers the environments
from scate_gym.episode import load_agent, run_episode, run_episode_log
from scate_gym.methods import METHODS, checkpoint_methods, get_method
from scate_gym.metrics import bump_fraction, summarize
from scate_gym.recording import require_rerun
from scate_gym.semantics import SemanticClass
from scate_gym.vehicle import VehicleSpec, load_vehicle

__all__ = [
    "LEARNED_POLICIES",
    "POLICIES",
    "load_agent",
    "main",
    "make_policy_agent",
    "run_episode",
    "run_episode_log",
]

LEARNED_POLICIES: tuple[str, ...] = checkpoint_methods("scate")
"""The methods of :data:`scate_gym.methods.METHODS` that read the shipped ``scate`` checkpoint:
ScaTE and its ablations, one per cost policy of ``scate_model.nav.costs.POLICIES``."""

POLICIES: tuple[str, ...] = tuple(METHODS)
"""What ``--policy`` accepts: every registered method."""

_CHECKPOINT_METHODS = tuple(name for name, spec in METHODS.items() if spec.checkpoint is not None)
"""The methods that read a shipped checkpoint: ``--checkpoint`` and ``--contact-share`` apply."""
_LEARNED_LIST = ", ".join(_CHECKPOINT_METHODS)

DEFAULT_AGENT = "scate_gym.agents:PurePursuitAgent"
"""The driver without ``--agent`` or ``--policy`` (``--policy pure_pursuit``)."""

_MODEL_HINT = (
    "it needs the scate_model package and torch: install them with "
    "'pip install -c constraints.txt .' from the repository (or 'pip install scate-gym')"
)


def make_policy_agent(
    policy: str,
    vehicle: VehicleSpec,
    *,
    checkpoint: str | Path | None = None,
    seed: int = 0,
    smppi: dict[str, Any] | None = None,
    contact_share: float | str | None = "auto",
) -> Any:
    """The agent of ``--policy`` for ``vehicle``, built from its registry entry
    (:data:`scate_gym.methods.METHODS`); ``scate_model`` is imported only for the methods
    whose agent lives there.

    Args:
        policy: one of :data:`POLICIES`.
        checkpoint: the learned policies' checkpoint (default: the shipped ``scate`` one of
            ``vehicle``, :func:`scate_model.learn.shipped.default_checkpoint`).
        seed: seed of the controller's generator.
        smppi: fields of ``scate_model.nav.smppi.SMPPIConfig`` (e.g. ``num_samples``, ``horizon``).
        contact_share: the learned policies' map threshold (``SMPPIAgent``'s
            ``contact_share``: ``"auto"``, a share in (0, 1), or ``None`` for the paper's 0.5).

    Raises:
        ValueError: unknown policy; a checkpoint for another vehicle, or unreadable.
        FileNotFoundError: the checkpoint does not exist (the message says how to make it).
        ImportError: ``scate_model`` or torch cannot be imported (the message says how to
            install them).
    """
    spec = get_method(policy)
    kwargs: dict[str, Any] = {"seed": seed, **spec.kwargs}
    if spec.smppi and smppi:
        kwargs["smppi"] = dict(smppi)
    if spec.checkpoint is not None:
        try:
            from scate_model.learn.shipped import require_checkpoint
        except ImportError as exc:
            raise ImportError(
                f"--policy {policy}: cannot import scate_model ({exc}); {_MODEL_HINT}"
            ) from exc
        kwargs["checkpoint"] = require_checkpoint(vehicle.name, spec.checkpoint, checkpoint)
        kwargs["contact_share"] = contact_share
    try:
        return load_agent(spec.agent, vehicle, **kwargs)
    except ImportError as exc:
        raise ImportError(f"--policy {policy}: {exc}; {_MODEL_HINT}") from exc
    except ValueError as exc:  # load_agent's "cannot load agent": an ImportError beneath
        if isinstance(exc.__cause__, ImportError):
            raise ImportError(f"--policy {policy}: {exc}; {_MODEL_HINT}") from exc
        raise


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="scate-drive", description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", default="compact_car", help="vehicle name or TOML path")
    ap.add_argument("--scene", default="scenario_1", help="scene name or TOML path")
    ap.add_argument("--seed", type=int, default=0, help="episode seed")
    driver = ap.add_mutually_exclusive_group()
    driver.add_argument(
        "--agent",
        default=None,
        help="agent as 'module:Class' (default: straight to the goal, no perception)",
    )
    driver.add_argument(
        "--policy",
        choices=POLICIES,
        help="a registered method (scate_gym.methods.METHODS): the SMPPI navigators scate, "
        "no_classification, no_regression, wheel_impact, svdd, soft_svdd, nnpu (learned), "
        "oracle, geometric; pure_pursuit (the default driver); rl_ppo, rl_ppo_scate; writes a PNG",
    )
    ap.add_argument(
        "--checkpoint",
        metavar="PATH",
        help="checkpoint of the learned policies (default: the shipped "
        "scate_model/checkpoints/<vehicle>/scate.pt)",
    )
    ap.add_argument(
        "--png",
        metavar="PATH",
        help="PNG of the path over the terrain and cost map (default with --policy: "
        "outputs/<vehicle>_<scene>_<policy>_seed<seed>.png)",
    )
    ap.add_argument(
        "--max-steps", type=int, metavar="N", help="stop after N control steps (default: none)"
    )
    ap.add_argument("--samples", type=int, metavar="K", help="SMPPI samples (default 1024)")
    ap.add_argument("--horizon", type=int, metavar="T", help="SMPPI horizon steps (default 30)")
    ap.add_argument("--lidar", default="hdl32", help="LiDAR preset, or 'none'")
    ap.add_argument(
        "--contact-share",
        metavar="S",
        help="learned policies: the map threshold is the score that this share of the "
        "vehicle's own training contacts reach (default 'auto': 0.99 where the checkpoint "
        "stores its quantiles); 'none': the paper's fixed 0.5",
    )
    ap.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")
    ap.add_argument(
        "--record",
        metavar="PATH.rrd",
        help='also record the episode to a Rerun file (needs pip install "scate-gym[viz]")',
    )
    return ap


def _check_args(args: argparse.Namespace) -> str | None:
    """Why the options cannot work together (before anything is built), or ``None``."""
    smppi = args.policy is not None and METHODS[args.policy].smppi
    learned = args.policy in _CHECKPOINT_METHODS
    if args.checkpoint is not None and not learned:
        return f"--checkpoint is for the learned methods only ({_LEARNED_LIST})"
    for flag, value in (("--samples", args.samples), ("--horizon", args.horizon)):
        if value is not None and not smppi:
            return f"{flag} is for the SMPPI policies only (--policy scate, oracle, ...)"
        if value is not None and value < 1:
            return f"{flag} must be >= 1, got {value}"
    if args.contact_share is not None:
        if not learned:
            return f"--contact-share is for the learned methods only ({_LEARNED_LIST})"
        if _contact_share(args.contact_share) is _BAD:
            return (
                "--contact-share must be 'auto', 'none' or a number in (0, 1), got "
                f"{args.contact_share!r}"
            )
    if args.max_steps is not None and args.max_steps < 1:
        return f"--max-steps must be >= 1, got {args.max_steps}"
    if smppi and args.lidar == "none":
        return f"--policy {args.policy} perceives with the LiDAR: drop --lidar none"
    if args.png is not None and not args.png.lower().endswith(".png"):
        return f"--png needs a .png path, got {args.png!r}"
    if args.record is not None:
        return _check_record(args.record)
    return None


_BAD = object()


def _contact_share(text: str | None) -> Any:
    """``--contact-share`` as ``SMPPIAgent`` takes it, or ``_BAD``."""
    if text is None or text == "auto":
        return "auto"
    if text == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        return _BAD
    return value if 0.0 < value < 1.0 else _BAD


def _scene_name(scene: str) -> str:
    return Path(scene).stem if scene.endswith(".toml") else scene


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    lidar = None if args.lidar == "none" else args.lidar
    error = _check_args(args)
    if error:
        print(f"scate-drive: error: {error}", file=sys.stderr)
        return 2
    smppi = {
        k: v for k, v in (("num_samples", args.samples), ("horizon", args.horizon)) if v is not None
    }
    try:
        vehicle = load_vehicle(args.vehicle)
        if args.policy is not None:
            agent = make_policy_agent(
                args.policy,
                vehicle,
                checkpoint=args.checkpoint,
                seed=args.seed,
                smppi=smppi,
                contact_share=_contact_share(args.contact_share),
            )
        else:
            agent = load_agent(args.agent or DEFAULT_AGENT, vehicle)
        env = gym.make("ScaTE-OffRoad-v0", vehicle=args.vehicle, scene=args.scene, lidar=lidar)
    except (ValueError, FileNotFoundError, ImportError) as exc:
        print(f"scate-drive: error: {exc}", file=sys.stderr)
        return 2
    try:
        log = run_episode_log(env, agent, args.seed, record=args.record, max_steps=args.max_steps)
        terrain = env.unwrapped.terrain
    finally:
        env.close()
    metrics = summarize(log)
    positions = np.asarray(log.positions_m)
    results = {**metrics.as_dict(), "bump_fraction": bump_fraction(terrain, positions)}
    driver = f"policy={args.policy}" if args.policy else f"agent={args.agent or DEFAULT_AGENT}"
    if args.policy in _CHECKPOINT_METHODS:
        driver += f" checkpoint={getattr(agent, 'checkpoint', args.checkpoint)}"
        costmap = getattr(agent, "costmap", None)
        if costmap is not None:
            driver += f" threshold={costmap.config.traversable_threshold:.3f}"
    print(f"vehicle={vehicle.name} scene={args.scene} seed={args.seed} {driver}")
    width = max(len(k) for k in results)
    for key, value in results.items():
        shown = f"{value:.3f}" if isinstance(value, float) else str(value)
        print(f"  {key:<{width}}  {shown}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    png = args.png
    if png is None and args.policy is not None:
        name = f"{vehicle.name}_{_scene_name(args.scene)}_{args.policy}_seed{args.seed}.png"
        png = str(Path("outputs") / name)
    if png is not None:
        try:
            from scate_model.nav.plots import drive_png  # matplotlib only, no torch
        except ImportError as exc:
            print(f"scate-drive: error: cannot write {png}: {exc}", file=sys.stderr)
            return 1

        drive_png(
            png,
            terrain,
            positions,
            getattr(agent, "costmap", None),
            title=f"{vehicle.name} on {terrain.name}, seed {args.seed}, {driver}: "
            f"{metrics.outcome}",
            bump_mask=terrain.class_at(positions[:, 0], positions[:, 1]) == int(SemanticClass.BUMP),
        )
        print(f"wrote {png}")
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
