"""``scate-rl``: train an RL baseline on ``ScaTE-OffRoad-v0`` and evaluate saved policies.

Examples::

    scate-rl train --algo ppo --vehicle suv --scenes random --steps 500000 --out runs/ppo_suv
    scate-rl eval --policy runs/ppo_suv --vehicle suv --scenes random,scenario_1 --episodes 20
    scate-rl ship runs/ppo_suv --method rl_ppo

``train`` resumes an interrupted run when given the same arguments (``--steps`` may grow) and
holds the lock of ``--out`` while it writes (:mod:`scate_gym.lock`): a second ``train`` into the
same folder exits 2 at once, naming the holder's pid and command. ``--config`` takes a TOML
file or a shipped config (``rl_ppo``, ``rl_ppo_scate``). ``ship`` copies a finished run into
the shipped policies, ``scate_model/policies/<method>/<vehicle>/`` (:func:`ship_policy`).
"""

from __future__ import annotations

import argparse
import re
import shlex
import shutil
import sys
from pathlib import Path
from typing import Any

from gymnasium.error import DependencyNotInstalled

from scate_model.learn.config import shipped_config_names, shipped_config_path

__all__ = ["CONFIG_DIR", "SHIPPED_FILES", "main", "ship_policy"]

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
"""The shipped RL training configs, ``<name>.toml`` (package data), for ``--config NAME``."""

_INSTALL = 'pip install "scate-gym[rl]"'


def _require_sb3() -> None:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError as exc:
        raise DependencyNotInstalled(f"scate-rl needs stable-baselines3: {_INSTALL}") from exc


SHIPPED_FILES = ("manifest.json", "policy.zip", "train.csv", "eval.csv", "learning_curve.png")
"""What :func:`ship_policy` copies from a run folder (those present; ``policy.zip`` and
``manifest.json`` must be); the resumable ``checkpoints/`` stay in the run folder."""


def ship_policy(run: str | Path, method: str, root: str | Path | None = None) -> Path:
    """Copy the finished ``scate-rl train`` run folder ``run`` into ``root/<method>/<vehicle>/``
    (``root`` default: :data:`scate_model.rl.agent.DEFAULT_POLICY_ROOT`, the shipped policies)
    and return that folder. The copy holds :data:`SHIPPED_FILES`, its ``policy.zip`` without
    optimizer moments (:func:`scate_model.rl.train.slim_policy`), and is loaded once as an
    :class:`~scate_model.rl.agent.RLAgent` (as the benchmark loads it: weights as plain tensors,
    no untrusted extra-channel factory) before it replaces a folder already there: a copy that
    does not load leaves the shipped policy as it was.

    Raises:
        ValueError: ``method`` is not a plain name, or ``run`` is not a finished run (its
            manifest's status is not ``done`` or it has no ``policy.zip``).
        scate_model.rl.agent.PolicyNotFoundError: ``run`` has no manifest.
    """
    from scate_gym.vehicle import load_vehicle
    from scate_model.rl.agent import DEFAULT_POLICY_ROOT, POLICY_FILE, RLAgent, read_manifest
    from scate_model.rl.train import slim_policy

    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", method):
        raise ValueError(
            f"--method must be a plain policy name (letters, digits, _ . -), got {method!r}"
        )
    run = Path(run)
    manifest = read_manifest(run)
    if manifest.get("status") != "done" or not (run / POLICY_FILE).is_file():
        raise ValueError(
            f"{run} is not a finished run (status {manifest.get('status')!r}, "
            f"{POLICY_FILE} {'present' if (run / POLICY_FILE).is_file() else 'missing'}): "
            "rerun its 'scate-rl train' command to finish it"
        )
    vehicle = manifest["vehicle"]["name"]
    dest = Path(root if root is not None else DEFAULT_POLICY_ROOT) / method / vehicle
    dest.parent.mkdir(parents=True, exist_ok=True)
    staging = dest.with_name(f".{vehicle}.ship")
    old = dest.with_name(f".{vehicle}.old")
    for leftover in (staging, old):
        shutil.rmtree(leftover, ignore_errors=True)
    staging.mkdir()
    try:
        for name in SHIPPED_FILES:
            if (run / name).is_file():
                shutil.copy2(run / name, staging / name)
        slim_policy(staging)
        # it loads: the manifest, the observation layout and the model agree
        RLAgent(staging, vehicle=load_vehicle(vehicle))
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if dest.exists():
        dest.rename(old)
    staging.rename(dest)
    shutil.rmtree(old, ignore_errors=True)
    return dest


def _scenes(text: str) -> list[str]:
    scenes = [s.strip() for s in text.split(",") if s.strip()]
    if not scenes:
        raise argparse.ArgumentTypeError("give at least one scene, comma-separated")
    return scenes


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="scate-rl", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    tr = sub.add_parser("train", help="train (or resume) a PPO / SAC policy")
    tr.add_argument("--algo", choices=("ppo", "sac"), default=None, help="default: ppo")
    tr.add_argument("--vehicle", required=True, help="vehicle name or TOML path")
    tr.add_argument(
        "--scenes", type=_scenes, default=None, help="comma-separated scenes (default: random)"
    )
    tr.add_argument("--steps", type=int, default=None, help="total env steps (or from --config)")
    tr.add_argument("--out", type=Path, required=True, help="run folder (resumed if it exists)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument(
        "--n-envs",
        type=int,
        default=None,
        help="parallel envs (default: --config's, else CPU count)",
    )
    tr.add_argument("--lidar", default=None, help="LiDAR preset (default hdl32)")
    tr.add_argument("--eval-every", type=int, default=None, help="env steps between evaluations")
    tr.add_argument("--eval-episodes", type=int, default=None, help="episodes per scene and eval")
    tr.add_argument("--checkpoint-every", type=int, default=None, help="env steps between saves")
    tr.add_argument(
        "--update-threads",
        type=int,
        default=None,
        help="torch threads of the PPO updates (default: one per core; 1 on a shared machine)",
    )
    tr.add_argument(
        "--config",
        default=None,
        help="TrainConfig fields: a TOML file or a shipped config "
        f"{list(shipped_config_names(CONFIG_DIR))} (flags given here override it)",
    )
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")

    ev = sub.add_parser("eval", help="success / rollover / collision rates of a saved policy")
    ev.add_argument("--policy", type=Path, required=True, help="policy folder")
    ev.add_argument("--vehicle", required=True, help="vehicle name or TOML path")
    ev.add_argument("--scenes", type=_scenes, default=["random"], help="comma-separated scenes")
    ev.add_argument("--episodes", type=int, default=10, help="episodes per scene")
    ev.add_argument("--seed", type=int, default=0, help="reset seed of the first episode")
    ev.add_argument("--split", choices=("test", "train"), default="test")
    ev.add_argument("--lidar", default=None, help="LiDAR preset (default: the policy's)")
    ev.add_argument(
        "--time-limit-s", type=float, default=None, help="episode time limit (default: the env's)"
    )
    ev.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    ev.add_argument(
        "--trust-factory",
        action="store_true",
        help="run the extra-channel factory the policy's manifest names even if it is not one "
        "this package ships (only for a policy folder you trust)",
    )
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")

    sh = sub.add_parser("ship", help="copy a finished run into the shipped policies")
    sh.add_argument("run", type=Path, help="finished 'scate-rl train' run folder")
    sh.add_argument("--method", required=True, help="policy name, e.g. rl_ppo or rl_ppo_scate")
    sh.add_argument(
        "--root",
        type=Path,
        default=None,
        help="policy root to write into (default: the package's scate_model/policies)",
    )
    return ap


def _train(args: argparse.Namespace) -> int:
    from scate_gym.config import load_toml
    from scate_gym.lock import folder_lock
    from scate_model.rl.train import make_train_config, train

    data: dict[str, Any] = {}
    if args.config is not None:
        data = load_toml(shipped_config_path(args.config, CONFIG_DIR, what="RL training"))
    flags = {
        "algo": args.algo,
        "vehicle": args.vehicle,
        "scenes": args.scenes,
        "steps": args.steps,
        "n_envs": args.n_envs,
        "lidar": args.lidar,
        "eval_every_steps": args.eval_every,
        "eval_episodes": args.eval_episodes,
        "checkpoint_every_steps": args.checkpoint_every,
        "update_threads": args.update_threads,
    }
    config = make_train_config(data, **{k: v for k, v in flags.items() if v is not None})
    if args.steps is None and "steps" not in data:
        raise ValueError("give --steps N (total env steps) or steps = N in the --config file")
    with folder_lock(args.out, command=args.command_line):
        path = train(
            config,
            seed=args.seed,
            out=args.out,
            progress=not args.no_progress,
            log=lambda line: print(line, file=sys.stderr, flush=True),
        )
    print(f"wrote {path}; learning curve {args.out / 'learning_curve.png'}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from scate_gym.progress import progress_bar
    from scate_gym.vehicle import load_vehicle
    from scate_model.rl.agent import RLAgent
    from scate_model.rl.train import evaluate

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    vehicle = load_vehicle(args.vehicle)
    agent = RLAgent(args.policy, vehicle=vehicle, trust_factory=args.trust_factory)
    lidar = args.lidar or agent.manifest["config"]["lidar"]
    bar = progress_bar(
        args.episodes * len(args.scenes), "eval", "episode", enabled=not args.no_progress
    )
    try:
        results = evaluate(
            agent,
            vehicle=args.vehicle,
            scenes=args.scenes,
            episodes=args.episodes,
            lidar=lidar,
            seed=args.seed,
            split=args.split,
            env_kwargs={"time_limit_s": args.time_limit_s},
            progress=bar.update,
        )
    finally:
        bar.close()
    print(f"policy={args.policy} vehicle={vehicle.name} split={args.split} lidar={lidar}")
    header = ("scene", "episodes", "success", "rollover", "collision", "return", "t_goal s")
    rows = [
        (
            r.scene,
            str(r.episodes),
            f"{r.success_rate:.2f}",
            f"{r.rollover_rate:.2f}",
            f"{r.collision_rate:.2f}",
            f"{r.mean_return:.1f}",
            "-" if r.mean_time_to_goal_s is None else f"{r.mean_time_to_goal_s:.1f}",
        )
        for r in results
    ]
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(header)]
    for row in (header, tuple("-" * w for w in widths), *rows):
        print(
            "  ".join(
                c.rjust(w) if i else c.ljust(w)
                for i, (c, w) in enumerate(zip(row, widths, strict=True))
            )
        )
    if args.json is not None:
        from scate_gym.io import atomic_write_json
        from scate_gym.provenance import run_header, sha256_file
        from scate_model.rl.agent import policy_file

        atomic_write_json(
            args.json,
            {
                **run_header(packages=("stable-baselines3", "torch", "pybullet")),
                "policy": str(args.policy),
                "policy_sha256": sha256_file(policy_file(args.policy)),
                "vehicle": vehicle.name,
                "split": args.split,
                "lidar": lidar,
                "seed": args.seed,
                "time_limit_s": args.time_limit_s,
                "results": [r.as_dict() for r in results],
            },
        )
        print(f"wrote {args.json}")
    return 0


def _ship(args: argparse.Namespace) -> int:
    dest = ship_policy(args.run, args.method, root=args.root)
    size = sum(f.stat().st_size for f in dest.iterdir())
    print(f"shipped {dest} ({size / 1e6:.2f} MB)")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    args.command_line = "scate-rl " + shlex.join(argv)
    commands = {"train": _train, "eval": _eval, "ship": _ship}
    try:
        _require_sb3()
        return commands[args.command](args)
    except (ValueError, FileNotFoundError, DependencyNotInstalled) as exc:
        print(f"scate-rl {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
