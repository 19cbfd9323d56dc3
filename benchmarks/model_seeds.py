"""Seed table: Table I figures of every training seed next to its label-free restart objective.

Reads ``scate-eval`` output folders (their ``results.json``) and prints one Markdown row per
evaluated checkpoint: vehicle, method, seed, training data (the first 8 hex digits of the
manifest hash the checkpoint stores), steps, final objective (what ``scate-train
--restarts`` minimises, :func:`scate_model.learn.train.final_objective`; ScaTE only), AUROC, mean TPR
and its two rates. With ``--json FILE`` the rows are also written as JSON. ``--summary`` adds
a table of every (vehicle, method) over its seeds: the mean, smallest and largest AUROC and
mean TPR, and, per vehicle, whether the means are in the paper's order (ScaTE > nnPU > both
SVDDs). A checkpoint evaluated twice counts once: the same weights (a seed run's
``model.pt`` and the ``--restarts`` checkpoint that kept it, or one file in two folders).

    python benchmarks/model_seeds.py EVAL_DIR [EVAL_DIR ...] [--json FILE] [--summary]

The seed and steps come from the checkpoint's config. The objective comes from the
``losses.csv`` of the checkpoint's run (next to a seed run's ``<work>/seed<S>/model.pt``, or
in ``<work>/`` for ``--out <work>.pt --work <work>``), or from the
``restarts`` record in the checkpoint's metadata (a checkpoint written by ``--restarts``); a
checkpoint with neither gets none.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

from scate_gym.collect.dataset import atomic_write_bytes
from scate_model.learn.checkpoint import load_checkpoint
from scate_model.learn.train import final_objective


def weights_hash(state: dict) -> str:
    """sha256 over a ``state_dict``'s tensors (names, shapes and bytes, in key order)."""
    h = hashlib.sha256()
    for name in sorted(state):
        t = state[name].detach().cpu().contiguous()
        h.update(f"{name}:{tuple(t.shape)}:{t.dtype}".encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def rows(eval_dirs: list[Path]) -> list[dict]:
    """One dict per evaluated checkpoint (see the module docstring)."""
    out = []
    for folder in eval_dirs:
        payload = json.loads((folder / "results.json").read_text())
        for r in payload["results"]:
            ckpt = Path(r["checkpoint"])
            checkpoint = load_checkpoint(ckpt)
            # a seed run's work folder: <work>/model.pt, or <work>.pt written with --out
            found = [
                f
                for f in (ckpt.parent / "losses.csv", ckpt.with_suffix("") / "losses.csv")
                if f.exists()
            ]
            objective = None
            restarts = checkpoint.meta.get("restarts")
            if checkpoint.method == "scate" and found:
                objective = final_objective(found[0])
            elif restarts is not None:
                objective = restarts["objective"].get(str(checkpoint.config.seed))
            out.append(
                {
                    "vehicle": r["vehicle"],
                    "method": r["method"],
                    "seed": checkpoint.config.seed,
                    "data_sha256": checkpoint.meta["dataset"]["manifest_sha256"],
                    "steps": checkpoint.config.steps,
                    "class_prior": (
                        checkpoint.config.class_prior if checkpoint.method == "nnpu" else None
                    ),
                    "objective": objective,
                    "auroc": r["auroc"],
                    "mean_tpr": r["mean_tpr"],
                    "tpr_traversable": r["tpr_traversable"],
                    "tpr_non_traversable": r["tpr_non_traversable"],
                    "weights_sha256": weights_hash(checkpoint.model),
                    "checkpoint": str(ckpt),
                    "eval": str(folder),
                }
            )
    return out


def summary(table: list[dict]) -> list[dict]:
    """Per (vehicle, method): the seeds of its runs, mean / min / max AUROC and mean TPR (see the
    docstring); two runs of one seed on different data are two runs."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in table:
        groups.setdefault((r["vehicle"], r["method"]), []).append(r)
    out = []
    for (vehicle, method), runs in sorted(groups.items()):
        au = [r["auroc"] for r in runs]
        tpr = [r["mean_tpr"] for r in runs]
        out.append(
            {
                "vehicle": vehicle,
                "method": method,
                "seeds": sorted(r["seed"] for r in runs),
                "auroc_mean": sum(au) / len(au),
                "auroc_min": min(au),
                "auroc_max": max(au),
                "mean_tpr_mean": sum(tpr) / len(tpr),
                "mean_tpr_min": min(tpr),
                "mean_tpr_max": max(tpr),
            }
        )
    return out


def in_paper_order(rows_of_vehicle: list[dict], key: str) -> bool | None:
    """Whether the seed means of ``key`` are ScaTE > nnPU > max(SVDD, soft SVDD); None when a
    method is missing."""
    mean = {r["method"]: r[key] for r in rows_of_vehicle}
    if not {"scate", "nnpu", "svdd", "soft_svdd"} <= mean.keys():
        return None
    return mean["scate"] > mean["nnpu"] > max(mean["svdd"], mean["soft_svdd"])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("eval_dirs", nargs="+", type=Path, help="scate-eval --out folders")
    p.add_argument("--json", type=Path)
    p.add_argument("--summary", action="store_true", help="also the per-method seed summary")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    table = list({r["weights_sha256"]: r for r in rows(args.eval_dirs)}.values())
    print(
        "| vehicle | method | seed | data | steps | objective | AUROC | mean TPR | trav. | "
        "non-trav. |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in table:
        obj = "" if r["objective"] is None else f"{r['objective']:.4f}"
        method = r["method"]
        if r["class_prior"] not in (None, 0.5):
            method += f" (prior {r['class_prior']})"
        print(
            f"| {r['vehicle']} | {method} | {r['seed']} | {r['data_sha256'][:8]} | "
            f"{r['steps']} | {obj} | "
            f"{r['auroc']:.4f} | {r['mean_tpr']:.4f} | {r['tpr_traversable']:.3f} | "
            f"{r['tpr_non_traversable']:.3f} |"
        )
    summed = summary(table) if args.summary else []
    if summed:
        print()
        print("| vehicle | method | seeds | AUROC mean (min-max) | mean TPR mean (min-max) |")
        print("| --- | --- | --- | --- | --- |")
        for r in summed:
            print(
                f"| {r['vehicle']} | {r['method']} | {', '.join(map(str, r['seeds']))} | "
                f"{r['auroc_mean']:.4f} ({r['auroc_min']:.4f}-{r['auroc_max']:.4f}) | "
                f"{r['mean_tpr_mean']:.4f} ({r['mean_tpr_min']:.4f}-{r['mean_tpr_max']:.4f}) |"
            )
        print()
        for vehicle in sorted({r["vehicle"] for r in summed}):
            of = [r for r in summed if r["vehicle"] == vehicle]
            order = {k: in_paper_order(of, k) for k in ("auroc_mean", "mean_tpr_mean")}
            print(
                f"- {vehicle}: paper order of the means: AUROC {order['auroc_mean']}, "
                f"mean TPR {order['mean_tpr_mean']}"
            )
    if args.json:
        payload = {"rows": table, "summary": summed} if args.summary else table
        atomic_write_bytes(args.json, (json.dumps(payload, indent=2) + "\n").encode())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
