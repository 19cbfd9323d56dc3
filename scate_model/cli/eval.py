"""``scate-eval``: Table I (AUROC, per-class TPR) and regression figures on an eval dataset.

    scate-eval --ckpt scate_model/checkpoints/suv/*.pt --data data/eval/suv --out results/

Each checkpoint is evaluated on the ``--data`` folder collected by its own vehicle (matched by
the vehicle name in the dataset manifest). Writes ``table_I.md``, ``table_I.csv``,
``results.json`` and one ``<vehicle>_<method>.png`` per checkpoint (eval cloud coloured by the
classification and by the predicted force, the paper's fig. 6 (b) and (c)). Several checkpoints
of one vehicle and method (seeds, recipes) each get their own row, named by the checkpoint, and
their own figure (``_2``, ``_3``, ... in the order given).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import asdict
from pathlib import Path


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="scate-eval", description=__doc__.split("\n\n")[0])
    p.add_argument("--ckpt", nargs="+", required=True, help="checkpoint files")
    p.add_argument(
        "--data", nargs="+", required=True, help="eval dataset folders (one per vehicle)"
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import torch

    from scate_gym.collect.dataset import DatasetError
    from scate_gym.io import atomic_write_json
    from scate_gym.provenance import run_header
    from scate_model.learn.checkpoint import CheckpointError
    from scate_model.learn.data import DataError, TrainingData
    from scate_model.learn.evaluate import evaluate, figure_names, plot_cloud, write_table
    from scate_model.learn.predictor import Predictor

    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        datasets = {}
        for folder in args.data:
            d = TrainingData(folder)
            if d.vehicle_name in datasets:
                raise DataError(f"two eval datasets for vehicle {d.vehicle_name!r}")
            datasets[d.vehicle_name] = d
        predictors = [Predictor.from_checkpoint(c, device=args.device) for c in args.ckpt]
    except (ValueError, DatasetError, DataError, CheckpointError) as exc:
        print(f"scate-eval: {exc}", file=sys.stderr)
        return 2
    missing = sorted({p.vehicle for p in predictors} - set(datasets))
    if missing:
        print(
            f"scate-eval: no --data folder for vehicle(s) {missing}; got {sorted(datasets)}",
            file=sys.stderr,
        )
        return 2
    out = Path(args.out)
    results = []
    for path, pred in zip(args.ckpt, predictors, strict=True):
        result, cloud = evaluate(pred, datasets[pred.vehicle], progress=not args.quiet)
        result.checkpoint = str(path)
        results.append(result)
        print(
            f"{pred.vehicle:12s} {pred.method:10s} AUROC {result.auroc:.4f}  mean TPR "
            f"{result.mean_tpr:.4f} (traversable {result.tpr_traversable:.3f}, non-traversable "
            f"{result.tpr_non_traversable:.3f})  reg NLL {result.reg_nll:.3f}  "
            f"MAE {result.reg_mae_rel:.3f}"
            f"  1-sigma coverage {result.reg_coverage_1sigma:.3f}"
        )
        if not args.no_figures:
            name = figure_names(results)[-1]  # _2, _3, ... for a repeated vehicle and method
            plot_cloud(cloud, out / name, f"{pred.method} on {pred.vehicle} ({path})")
    command = "scate-eval " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))
    write_table(results, out, command=command)
    header = run_header(argv, packages=("torch", "numpy"))
    payload = {**header, "command": command, "results": [asdict(r) for r in results]}
    atomic_write_json(out / "results.json", payload)
    print(f"wrote {out / 'table_I.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
