"""``scate-eval``: Table I (AUROC, per-class TPR) and regression figures on eval datasets.

    scate-eval --ckpt scate_model/checkpoints/suv/*.pt --data data/eval/suv --out results/
    scate-eval --group runs/suv/scate_s0.pt runs/suv/scate_s1.pt runs/suv/scate_s2.pt \\
        --data data/eval/suv data/test_random/suv --out results/

Each checkpoint is evaluated on every ``--data`` folder collected by its own vehicle (matched by
the vehicle name in the dataset manifest): the fixed ``eval`` scene, a split of ``random``
terrains, or both, each a section of the tables. Besides the semantic answer (terrain
traversable, obstacles not, the same for every vehicle) each checkpoint is scored against its
own vehicle's ground truth (:mod:`scate_gym.ground_truth` on the terrain each point was
collected on, rebuilt from the dataset's manifest; ``--no-truth`` skips it), and per semantic
class the share of points its map and its ground truth call traversable is reported. A dataset
of several terrains is scored pooled and per terrain.

``--group CKPT...`` pools training draws (seeds) of one vehicle and method into one row: mean,
min-max and the number of draws (their metadata must name the same vehicle, method and training
config but the seed). Checkpoints of ``--ckpt`` each get their own row, named by the checkpoint
where a vehicle has several of one method, and their own figure (``_2``, ``_3``, ... in the
order given).

Writes ``table_I.md``, ``table_I.csv``, ``table_I_draws.csv``, ``table_I_terrains.csv``
(datasets of several terrains; :mod:`scate_model.learn.table`), ``results.json`` (with each
checkpoint's sha256) and one ``<vehicle>_<method>.png`` per checkpoint and dataset (the eval
cloud coloured by the classification and by the predicted force, the paper's fig. 6 (b) and
(c); for a dataset of several terrains, its first terrain).
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import shlex
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="scate-eval", description=__doc__.split("\n\n")[0])
    p.add_argument("--ckpt", nargs="+", default=[], help="checkpoint files, a row each")
    p.add_argument(
        "--group",
        nargs="+",
        action="append",
        default=[],
        metavar="CKPT",
        help="training draws of one vehicle and method, pooled into one row (repeatable)",
    )
    p.add_argument(
        "--data", nargs="+", required=True, help="eval dataset folders (one or more per vehicle)"
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--threshold", type=float, default=0.5, help="score >= this is traversable (0.5)"
    )
    p.add_argument(
        "--no-truth", action="store_true", help="skip the per-vehicle ground-truth figures"
    )
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true")
    return p


def check_draws(paths: list[str], predictors: list[Any]) -> None:
    """Raise ``ValueError`` unless the checkpoints of one ``--group`` are distinct draws of one
    vehicle, method and training config (the seed aside), naming what differs."""
    from scate_gym.provenance import sha256_file

    first, p0 = paths[0], predictors[0]
    digests: dict[str, str] = {}
    for path, pred in zip(paths, predictors, strict=True):
        if (pred.vehicle, pred.method) != (p0.vehicle, p0.method):
            raise ValueError(
                f"--group mixes {p0.vehicle} {p0.method} ({first}) and {pred.vehicle} "
                f"{pred.method} ({path}); a group holds training draws of one vehicle and method"
            )
        ours = {k: v for k, v in dataclasses.asdict(pred.config).items() if k != "seed"}
        theirs = {k: v for k, v in dataclasses.asdict(p0.config).items() if k != "seed"}
        if ours != theirs:
            keys = sorted(k for k in ours if ours[k] != theirs.get(k))
            raise ValueError(
                f"--group: {path} was trained with another config than {first} (differs in "
                f"{keys}); a group holds draws of one recipe that differ in the seed only"
            )
        digest = sha256_file(path)
        if digest in digests:
            raise ValueError(
                f"--group: {path} and {digests[digest]} are the same checkpoint; each draw "
                "counts once"
            )
        digests[digest] = path


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9+-]+", "_", text).strip("_")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import numpy as np
    import torch

    from scate_gym.collect.dataset import DatasetError
    from scate_gym.collect.terrains import TerrainMismatchError
    from scate_gym.io import atomic_write_json
    from scate_gym.provenance import run_header, sha256_file
    from scate_model.learn.checkpoint import CheckpointError
    from scate_model.learn.data import DataError, TrainingData
    from scate_model.learn.evaluate import TerrainTruth, dataset_label, evaluate, plot_cloud
    from scate_model.learn.predictor import Predictor
    from scate_model.learn.table import figure_names, table_rows, write_table

    if args.threads:
        torch.set_num_threads(args.threads)
    entries = [(path, -1) for path in args.ckpt]
    entries += [(path, g) for g, paths in enumerate(args.group) for path in paths]
    try:
        if not entries:
            raise ValueError("give checkpoints: --ckpt CKPT... and/or --group CKPT...")
        datasets: dict[str, list[Any]] = {}
        for folder in args.data:
            d = TrainingData(folder)
            label = dataset_label(d.manifest)
            same = [
                o for o in datasets.get(d.vehicle_name, []) if dataset_label(o.manifest) == label
            ]
            if same:
                raise DataError(
                    f"two eval datasets of vehicle {d.vehicle_name!r} on {label!r}: "
                    f"{same[0].folder} and {folder}"
                )
            datasets.setdefault(d.vehicle_name, []).append(d)
        predictors = [Predictor.from_checkpoint(c, device=args.device) for c, _ in entries]
        for g, paths in enumerate(args.group):
            check_draws(
                paths, [p for p, (_, gg) in zip(predictors, entries, strict=True) if gg == g]
            )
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
    truths: dict[str, Any] = {}
    if not args.no_truth:
        for data in (d for ds in datasets.values() for d in ds):
            try:
                truths[str(data.folder)] = TerrainTruth(data.manifest)
            except (ValueError, ImportError) as exc:
                print(f"scate-eval: {data.folder}: no per-vehicle ground truth: {exc}")
    out = Path(args.out)
    several = len({dataset_label(d.manifest) for ds in datasets.values() for d in ds}) > 1
    results = []
    try:
        for (path, group), pred in zip(entries, predictors, strict=True):
            for data in datasets[pred.vehicle]:
                result, cloud = evaluate(
                    pred,
                    data,
                    truth=truths.get(str(data.folder)),
                    threshold=args.threshold,
                    progress=not args.quiet,
                )
                result.checkpoint, result.group = str(path), group
                results.append(result)
                print(
                    f"{pred.vehicle:12s} {pred.method:10s} {result.scene:24s} AUROC "
                    f"{result.auroc:.4f}  mean TPR {result.mean_tpr:.4f} (traversable "
                    f"{result.tpr_traversable:.3f}, non-traversable "
                    f"{result.tpr_non_traversable:.3f})  own truth: AUROC {result.auroc_gt:.4f}"
                    f"  mean TPR {result.mean_tpr_gt:.4f}  reg NLL {result.reg_nll:.3f}  "
                    f"MAE {result.reg_mae_rel:.3f}"
                    f"  1-sigma coverage {result.reg_coverage_1sigma:.3f}"
                )
                if not args.no_figures:
                    # _2, _3, ... for a repeated vehicle and method on this dataset
                    name = figure_names([r for r in results if r.scene == result.scene])[-1]
                    if several:
                        name = name.replace(".png", f"_{_slug(result.scene)}.png")
                    if cloud.terrain_seed is not None and len(result.terrain_seeds) > 1:
                        keep = cloud.terrain_seed == result.terrain_seeds[0]
                        cloud = dataclasses.replace(
                            cloud,
                            **{
                                k: getattr(cloud, k)[keep]
                                for k in ("xyz", "semantic", "score", "force_rel")
                            },
                        )
                    title = f"{pred.method} on {pred.vehicle}, {result.scene} ({path})"
                    plot_cloud(cloud, out / name, title)
        rows = table_rows(results)
    except (ValueError, TerrainMismatchError) as exc:
        print(f"scate-eval: {exc}", file=sys.stderr)
        return 2
    command = "scate-eval " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))
    write_table(results, out, command=command)
    header = run_header(argv, packages=("torch", "numpy"))
    payload = {
        **header,
        "command": command,
        "checkpoint_sha256": {str(p): sha256_file(p) for p, _ in entries},
        "results": [asdict(r) for r in results],
        "rows": [
            {
                "scene": row.scene,
                "vehicle": row.vehicle,
                "method": row.method,
                "label": row.label,
                "checkpoints": [r.checkpoint for r in row.results],
                "figures": {
                    m: row.figure(m) for m in ("auroc", "mean_tpr", "auroc_gt", "mean_tpr_gt")
                },
            }
            for row in rows
        ],
    }
    atomic_write_json(out / "results.json", _finite(payload, np))
    print(f"wrote {out / 'table_I.md'}")
    return 0


def _finite(value: Any, np: Any) -> Any:
    """NaN to None, recursively, so ``results.json`` is strict JSON."""
    if isinstance(value, dict):
        return {k: _finite(v, np) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v, np) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


if __name__ == "__main__":
    raise SystemExit(main())
