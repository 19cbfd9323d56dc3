"""``scate-train``: train one traversability model on a PU dataset.

    scate-train --data data/train/suv --method scate --out scate_model/checkpoints/suv/scate.pt

Writes the checkpoint to ``--out`` (weights and metadata only) and its run folder next to it
(``--work``, default ``<out>.run/``): ``last.pt`` (resumable: rerun the same command after an
interruption and it continues), ``losses.csv`` and ``losses.png``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from scate_model.config import METHODS, TrainConfig, load_train_config


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="scate-train", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="scate-collect dataset folder")
    p.add_argument("--method", required=True, choices=METHODS)
    p.add_argument("--out", required=True, help="checkpoint file to write (.pt)")
    p.add_argument("--config", help="training config TOML (default: built-in defaults)")
    p.add_argument("--work", help="run folder (default: <out>.run)")
    p.add_argument("--steps", type=int, help="override the config's steps")
    p.add_argument("--seed", type=int, help="override the config's seed")
    p.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    p.add_argument("--threads", type=int, help="torch CPU threads (default: torch's choice)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import torch

    from scate_gym.collect.dataset import DatasetError
    from scate_model.checkpoint import CheckpointError
    from scate_model.data import DataError, TrainingData
    from scate_model.train import train

    out = Path(args.out)
    if out.suffix != ".pt":
        print(f"scate-train: --out must name a .pt file, got {out}", file=sys.stderr)
        return 2
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("scate-train: --device cuda asked, but torch sees no CUDA device", file=sys.stderr)
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        overrides = {"method": args.method, "steps": args.steps, "seed": args.seed}
        if args.config:
            config = load_train_config(args.config, **overrides)
        else:
            config = TrainConfig(**{k: v for k, v in overrides.items() if v is not None})
        data = TrainingData(args.data, config.regression_target)
    except (ValueError, DatasetError, DataError) as exc:
        print(f"scate-train: {exc}", file=sys.stderr)
        return 2
    work = Path(args.work) if args.work else out.with_suffix(".run")
    print(
        f"{config.method} on {data.vehicle_name}: {data.num_points} points, "
        f"{data.num_positive} positive, {len(data.tiles)} tiles; run folder {work}"
    )
    start = time.perf_counter()
    try:
        train(
            config,
            data,
            generator=torch.Generator().manual_seed(config.seed),
            out_dir=work,
            device=args.device,
            progress=not args.quiet,
        )
    except (CheckpointError, DataError) as exc:
        print(f"scate-train: {exc}", file=sys.stderr)
        return 2
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    shutil.copyfile(work / "model.pt", tmp)
    tmp.replace(out)
    print(
        f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB) in {time.perf_counter() - start:.0f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
