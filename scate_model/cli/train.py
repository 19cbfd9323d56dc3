"""``scate-train``: train one traversability model on a PU dataset.

    scate-train --data data/train/suv --method scate --out scate_model/checkpoints/suv/scate.pt

Writes the checkpoint to ``--out`` (weights and metadata only) and its run folder next to it
(``--work``, default ``<out>.run/``): ``last.pt`` (resumable: rerun the same command after an
interruption and it continues), ``losses.csv`` and ``losses.png``. The run holds the lock of
``--work`` until the checkpoint is written (:mod:`scate_gym.lock`): a second run into the same
folder exits 2 at once, naming the holder's pid and command.

With ``--restarts N`` it trains seeds ``seed .. seed + N - 1`` (each in ``<work>/seed<S>/``,
each resumable) and keeps the run whose classification objective (``cls``: SVDD + clustering
CE for scate, the non-negative PU risk for nnpu, the method's own loss otherwise), averaged
over the last 50 steps, is lowest: a restart rule that reads no label, as k-means keeps the
restart of lowest inertia. (The SVDDs' objective is lowest for a collapsed network, so the
shipped SVDD configs train one seed.) The choice
and every seed's objective go to ``<work>/restarts.json`` and the checkpoint's metadata.

With ``--jobs J`` the seeds train in up to J processes at once, the ``--threads`` (default:
torch's count) split among them: on two cores, ``--restarts 2 --jobs 2`` trains both seeds side
by side on one thread each instead of one after the other on two. A seed trains in its worker
as it would in the main process on the same thread count: ``--threads 2 --jobs 2`` keeps
bitwise the checkpoint of ``--threads 1`` without ``--jobs``
(tests/scate_model/test_end_to_end.py). Whether it is faster depends on the machine
(benchmarks/results/model/README.md, Speed, gives the figures and the command): where one
process scales badly over many threads, side by side processes can use them better. A worker
process that dies (out of memory, ``kill -9``, a crash in native code) costs only its seed: the
other seeds train to their end, the command names the dead seed and exits 1, and rerunning it
trains that seed on from its last ``last.pt``.
"""

from __future__ import annotations

import argparse
import contextlib
import shlex
import shutil
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from scate_gym.io import atomic_write, atomic_write_json
from scate_gym.lock import folder_lock
from scate_model.learn.config import METHODS, TrainConfig, load_train_config, shipped_config_names

if TYPE_CHECKING:
    from scate_model.learn.checkpoint import Checkpoint
    from scate_model.learn.data import TrainingData


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="scate-train", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="scate-collect dataset folder")
    p.add_argument("--method", required=True, choices=METHODS)
    p.add_argument("--out", required=True, help="checkpoint file to write (.pt)")
    p.add_argument(
        "--config",
        help=f"training config: a TOML file or a shipped recipe {list(shipped_config_names())} "
        "(default: the shipped recipe of --method)",
    )
    p.add_argument("--work", help="run folder (default: <out>.run)")
    p.add_argument("--steps", type=int, help="override the config's steps")
    p.add_argument("--seed", type=int, help="override the config's seed")
    p.add_argument(
        "--restarts",
        type=int,
        default=1,
        help="train this many seeds from --seed on and keep the lowest final objective (1)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="train up to this many of the --restarts seeds at once, in separate processes (1)",
    )
    p.add_argument(
        "--terrains",
        type=int,
        help="train on the dataset's first N terrains only (collection order; default: all)",
    )
    p.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    p.add_argument(
        "--threads",
        type=int,
        help="torch CPU threads in all, split among the --jobs (default: torch's choice)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _run_dir(work: Path, restarts: int, seed: int) -> Path:
    """Where seed ``seed``'s run goes: ``work`` itself for one run, else ``work/seed<S>``."""
    return work if restarts == 1 else work / f"seed{seed}"


def _train_run(
    config: TrainConfig, data: TrainingData, run_dir: Path, device: str, progress: bool
) -> Checkpoint:
    """:func:`scate_model.learn.train.train` of ``config`` with the generator seeded by its seed,
    into ``run_dir`` (resumed, or only reloaded when it has finished)."""
    import torch

    from scate_model.learn.train import train

    generator = torch.Generator().manual_seed(config.seed)
    return train(
        config, data, generator=generator, out_dir=run_dir, device=device, progress=progress
    )


class SeedsDied(RuntimeError):
    """Worker processes of ``--jobs`` died (out of memory, a kill, a crash in native code);
    the other seeds finished."""


def _train_seed(task: tuple[str, TrainConfig, Path, str, int, int | None]) -> None:
    """One ``--jobs`` worker process: :func:`_train_run` on ``threads`` torch threads.

    ``task``: ``(data_dir, config, run_dir, device, threads, terrains)``.
    """
    import torch

    from scate_model.learn.data import TrainingData

    data_dir, config, run_dir, device, threads, terrains = task
    torch.set_num_threads(threads)
    data = TrainingData(data_dir, config.regression_target, terrains)
    _train_run(config, data, run_dir, device, progress=False)


def _train_in_processes(
    args: argparse.Namespace, config: TrainConfig, work: Path, threads: int
) -> None:
    """Train the seeds of ``--restarts`` in ``--jobs`` spawned processes (not forked: torch's
    OpenMP threads do not survive a fork), ``threads // jobs`` torch threads each.

    Every seed runs to its end whatever happens to the others (:mod:`scate_gym.workers`).

    Raises:
        SeedsDied: naming each seed whose worker died (its run folder keeps its last save).
        Exception: the first error a seed raised (e.g. ``CheckpointError``), once all ended.
    """
    from scate_gym.workers import run_in_processes

    jobs = min(args.jobs, args.restarts)
    per_job = max(1, threads // jobs)
    seeds = list(range(config.seed, config.seed + args.restarts))
    print(f"  seeds {seeds} in {jobs} processes of {per_job} thread(s)")
    tasks = [
        (
            args.data,
            config.replace(seed=s),
            _run_dir(work, args.restarts, s),
            args.device,
            per_job,
            args.terrains,
        )
        for s in seeds
    ]
    errors: dict[int, BaseException] = {}
    died: dict[int, str] = {}
    for result in run_in_processes(_train_seed, tasks, jobs, attempts=1):
        if result.error is not None:
            errors[seeds[result.index]] = result.error
        elif result.death is not None:
            died[seeds[result.index]] = str(result.death)
    if died:
        lines = [f"seed {s}: {cause}" for s, cause in sorted(died.items())]
        raise SeedsDied(
            "; ".join(lines) + "; the other seeds finished: rerun the same command to resume"
        )
    if errors:
        raise errors[min(errors)]


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import torch

    out = Path(args.out)
    if out.suffix != ".pt":
        print(f"scate-train: --out must name a .pt file, got {out}", file=sys.stderr)
        return 2
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("scate-train: --device cuda asked, but torch sees no CUDA device", file=sys.stderr)
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    work = Path(args.work) if args.work else out.with_suffix(".run")
    command = "scate-train " + shlex.join(sys.argv[1:] if argv is None else argv)
    with contextlib.ExitStack() as stack:
        try:  # held until the checkpoint is written; a second run into ``work`` stops here
            stack.enter_context(folder_lock(work, command=command))
        except ValueError as exc:  # FolderLockedError, or ``work`` is a file
            print(f"scate-train: {exc}", file=sys.stderr)
            return 2
        return _train_into(args, out, work)


def _train_into(args: argparse.Namespace, out: Path, work: Path) -> int:
    """The body of :func:`main` once the run folder ``work`` is locked: train into it, write
    the checkpoint ``out``; the exit status."""
    import torch

    from scate_gym.collect.dataset import DatasetError
    from scate_model.learn.checkpoint import CheckpointError
    from scate_model.learn.data import DataError, TrainingData, check_trainable

    try:
        overrides = {"method": args.method, "steps": args.steps, "seed": args.seed}
        config = load_train_config(args.config or args.method, **overrides)
        data = TrainingData(args.data, config.regression_target, args.terrains)
        check_trainable(data.manifest, args.data)
    except (ValueError, FileNotFoundError, DatasetError, DataError) as exc:
        print(f"scate-train: {exc}", file=sys.stderr)
        return 2
    if args.restarts < 1:
        print(f"scate-train: --restarts must be >= 1, got {args.restarts}", file=sys.stderr)
        return 2
    if args.jobs < 1:
        print(f"scate-train: --jobs must be >= 1, got {args.jobs}", file=sys.stderr)
        return 2
    print(
        f"{config.method} on {data.vehicle_name}: {data.num_points} points, "
        f"{data.num_positive} positive, {len(data.tiles)} tiles of "
        f"{len(data.terrain_seeds)} terrain(s); run folder {work}"
    )
    start = time.perf_counter()
    runs = []
    parallel = args.jobs > 1 and args.restarts > 1
    try:
        if parallel:
            _train_in_processes(args, config, work, args.threads or torch.get_num_threads())
        # with --jobs every seed has finished: _train_run then only reloads its run
        for seed in range(config.seed, config.seed + args.restarts):
            run_dir = _run_dir(work, args.restarts, seed)
            progress = not args.quiet and not parallel
            checkpoint = _train_run(config.replace(seed=seed), data, run_dir, args.device, progress)
            runs.append((seed, run_dir, checkpoint))
    except (CheckpointError, DataError) as exc:
        print(f"scate-train: {exc}", file=sys.stderr)
        return 2
    except SeedsDied as exc:
        print(f"scate-train: {exc}", file=sys.stderr)
        return 1
    model = work / "model.pt"
    if args.restarts > 1:
        from scate_model.learn.checkpoint import save_checkpoint
        from scate_model.learn.train import final_objective

        window = 50
        scores = [final_objective(run_dir / "losses.csv", window) for _, run_dir, _ in runs]
        best = min(range(len(runs)), key=lambda i: scores[i])
        seed, _, checkpoint = runs[best]
        record = {
            "rule": f"lowest mean cls (classification objective) over the last {window} steps",
            "objective": {str(r[0]): round(v, 6) for r, v in zip(runs, scores, strict=True)},
            "selected_seed": seed,
        }
        for s_, v in record["objective"].items():
            print(f"  seed {s_}: final objective {v:.4f}")
        print(f"  kept seed {seed}")
        checkpoint.meta["restarts"] = record
        atomic_write_json(work / "restarts.json", record)
        save_checkpoint(model, checkpoint)
    atomic_write(out, lambda tmp: shutil.copyfile(model, tmp))
    print(
        f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB) in {time.perf_counter() - start:.0f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
