"""Seed table: Table I figures of every training seed next to its label-free restart objective.

Reads ``scate-eval`` output folders (their ``results.json``) and prints one Markdown row per
evaluated checkpoint: vehicle, method, seed, steps, final objective (what ``scate-train
--restarts`` minimises, :func:`scate_model.train.final_objective`; ScaTE only), AUROC, mean TPR
and its two rates. With ``--json FILE`` the rows are also written as JSON.

    python benchmarks/model_seeds.py EVAL_DIR [EVAL_DIR ...] [--json FILE]

The seed and steps come from the checkpoint's config. The objective comes from the
``losses.csv`` next to the checkpoint (a seed run's ``<work>/seed<S>/model.pt``), or from the
``restarts`` record in the checkpoint's metadata (a checkpoint written by ``--restarts``); a
checkpoint with neither gets none.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from scate_gym.collect.dataset import atomic_write_bytes
from scate_model.checkpoint import load_checkpoint
from scate_model.train import final_objective


def rows(eval_dirs: list[Path]) -> list[dict]:
    """One dict per evaluated checkpoint (see the module docstring)."""
    out = []
    for folder in eval_dirs:
        payload = json.loads((folder / "results.json").read_text())
        for r in payload["results"]:
            ckpt = Path(r["checkpoint"])
            checkpoint = load_checkpoint(ckpt)
            losses = ckpt.parent / "losses.csv"
            objective = None
            restarts = checkpoint.meta.get("restarts")
            if checkpoint.method == "scate" and losses.exists():
                objective = final_objective(losses)
            elif restarts is not None:
                objective = restarts["objective"].get(str(checkpoint.config.seed))
            out.append(
                {
                    "vehicle": r["vehicle"],
                    "method": r["method"],
                    "seed": checkpoint.config.seed,
                    "steps": checkpoint.config.steps,
                    "class_prior": (
                        checkpoint.config.class_prior if checkpoint.method == "nnpu" else None
                    ),
                    "objective": objective,
                    "auroc": r["auroc"],
                    "mean_tpr": r["mean_tpr"],
                    "tpr_traversable": r["tpr_traversable"],
                    "tpr_non_traversable": r["tpr_non_traversable"],
                    "checkpoint": str(ckpt),
                    "eval": str(folder),
                }
            )
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("eval_dirs", nargs="+", type=Path, help="scate-eval --out folders")
    p.add_argument("--json", type=Path)
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    table = rows(args.eval_dirs)
    print("| vehicle | method | seed | steps | objective | AUROC | mean TPR | trav. | non-trav. |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in table:
        obj = "" if r["objective"] is None else f"{r['objective']:.4f}"
        method = r["method"]
        if r["class_prior"] not in (None, 0.5):
            method += f" (prior {r['class_prior']})"
        print(
            f"| {r['vehicle']} | {method} | {r['seed']} | {r['steps']} | {obj} | "
            f"{r['auroc']:.4f} | {r['mean_tpr']:.4f} | {r['tpr_traversable']:.3f} | "
            f"{r['tpr_non_traversable']:.3f} |"
        )
    if args.json:
        atomic_write_bytes(args.json, (json.dumps(table, indent=2) + "\n").encode())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
