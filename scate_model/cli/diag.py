"""``scate-diag``: diagnostics of a trained model and of the navigator, on labelled data.

    scate-diag class-scores CKPT DATA [--scene eval]      # scores per class (by height, slope)
    scate-diag thresholds CKPT DATA [--train-data TRAIN]  # label-free threshold rules, their TPR
    scate-diag pu-auc TRAIN_DATA CKPT [CKPT ...]          # label-free PU-AUC next to the true AUROC
    scate-diag crop-prior DATA [DATA ...] [--config nnpu] # terrain share of unlabeled crop points
    scate-diag seeds EVAL_DIR [EVAL_DIR ...] [--summary]  # Table I per training seed
    scate-diag cost-terms SUITE KEY [--steps 40]          # replay a benchmark episode's costs
    scate-diag costmap-classes VEHICLE [--scene scenario_1] [--steps 60]  # cost map per class

Each reads the simulator's semantic classes, which training never reads: the figures
describe a checkpoint, a dataset or an episode; they are not results (Table I is
``scate-eval``'s, the closed loop ``scate-bench``'s). Each prints Markdown tables and, with
``--json FILE``, writes its figures as JSON. The logic lives in
:mod:`scate_model.learn.diagnose` and :mod:`scate_model.nav.diagnose`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["main"]


def _f(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    lines += [
        "| " + " | ".join(_f(c) if not isinstance(c, str) else c for c in r) + " |" for r in rows
    ]
    return "\n".join(lines)


def _binned(table: dict[str, Any]) -> str:
    rows = [
        [
            name,
            *(f"{c['points']}, {c['share_traversable']:.2f}" if c["points"] else "" for c in cells),
        ]
        for name, cells in table["rows"].items()
    ]
    return _table(["class", *table["bins"]], rows)


# --------------------------------------------------------------------------- subcommands
def _class_scores(args: argparse.Namespace) -> tuple[Any, str]:
    from scate_model.learn.data import TrainingData
    from scate_model.learn.diagnose import class_scores
    from scate_model.learn.predictor import Predictor

    r = class_scores(
        Predictor.from_checkpoint(args.ckpt),
        TrainingData(args.data),
        args.percentiles,
        scene=args.scene,
        slope_step_m=args.step_m,
    )
    pct = [f"p{q:g}" for q in r["percentile_levels"]]
    rows = [[name, c["points"], *c["percentiles"]] for name, c in r["classes"].items()]
    text = [
        f"{r['vehicle']} {r['method']} on {args.data}: AUROC {r['auroc']:.4f}\n",
        _table(["class", "points", *pct], rows),
        f"\nmean TPR at 0.5: {r['mean_tpr']:.4f}",
        f"best on this data (reads the labels): {r['best']['mean_tpr']:.4f} at "
        f"{r['best']['threshold']:.3f}",
    ]
    if "obstacle_heights" in r:
        oh = r["obstacle_heights"]
        text += [
            "\nobstacle points scored traversable, by height above the ground [m] "
            "(count, share):\n",
            _binned(oh),
        ]
        if oh["missed"]:
            text.append(
                f"\n{oh['missed']} obstacle points scored traversable, {oh['low_share']:.3f} of "
                "them less than 0.3 m above the ground"
            )
        ts = r["terrain_slopes"]
        text += [
            f"\nterrain points scored traversable, by ground slope over +-{ts['step_m']} m [deg] "
            "(count, share):\n",
            _binned(ts),
        ]
    return r, "\n".join(text)


def _thresholds(args: argparse.Namespace) -> tuple[Any, str]:
    from scate_model.learn.data import TrainingData
    from scate_model.learn.diagnose import threshold_rules
    from scate_model.learn.predictor import Predictor

    r = threshold_rules(
        Predictor.from_checkpoint(args.ckpt),
        TrainingData(args.data),
        train_data=TrainingData(args.train_data) if args.train_data else None,
        tiles=args.tiles,
        shares=args.shares,
    )
    rows = [
        [
            x["rule"],
            f"{x['threshold']:.4f}",
            x["tpr_traversable"],
            x["tpr_non_traversable"],
            f"{x['mean_tpr']:.4f}",
        ]
        for x in r["rules"]
    ]
    rows.append(
        [
            "best on this data (reads the labels)",
            f"{r['best']['threshold']:.3f}",
            None,
            None,
            f"{r['best']['mean_tpr']:.4f}",
        ]
    )
    head = f"{r['vehicle']} {r['method']} on {args.data}: AUROC {r['auroc']:.4f}"
    if r["training_tiles"]:
        t = r["training_tiles"]
        head += f"; Otsu on tiles {t['tiles']} of {args.train_data}, {t['points']} points"
    if not r["stored_quantiles"]:
        head += "; the checkpoint stores no positive-score quantiles (no contact-share rules)"
    header = ["rule", "threshold", "terrain TPR", "obstacle TPR", "mean TPR"]
    return r, head + "\n\n" + _table(header, rows)


def _pu_auc(args: argparse.Namespace) -> tuple[Any, str]:
    from scate_model.learn.data import TrainingData
    from scate_model.learn.diagnose import pu_auc
    from scate_model.learn.predictor import Predictor

    data = TrainingData(args.train_data)
    rows = []
    for path in args.ckpt:
        rows.append(
            {"checkpoint": str(path), **pu_auc(Predictor.from_checkpoint(path), data, args.tiles)}
        )
    table = _table(
        ["checkpoint", "method", "points", "PU-AUC", "train PN-AUC", "positive share"],
        [
            [
                r["checkpoint"],
                r["method"],
                r["points"],
                r["pu_auc"],
                r["train_pn_auc"],
                f"{r['positive_share']:.4f}",
            ]
            for r in rows
        ],
    )
    return rows, table


def _crop_prior(args: argparse.Namespace) -> tuple[Any, str]:
    from scate_model.learn.config import load_train_config
    from scate_model.learn.data import TrainingData
    from scate_model.learn.diagnose import crop_prior

    config = load_train_config(args.config)
    rows = []
    for folder in args.data:
        r = crop_prior(TrainingData(folder, config.regression_target), config, args.batches)
        rows.append({"data": str(folder), **r})
    table = _table(
        ["data", "terrain share of unlabeled crop points", "labelled share of crop points"],
        [[r["data"], r["terrain_share_of_unlabeled"], f"{r['labelled_share']:.4f}"] for r in rows],
    )
    return rows, f"class_prior of config {args.config}: {config.class_prior}\n\n{table}"


def _seeds(args: argparse.Namespace) -> tuple[Any, str]:
    from scate_model.learn.diagnose import seed_rows, seed_summary

    rows = seed_rows(args.eval_dirs)
    out = []
    for r in rows:
        method = r["method"]
        if r["class_prior"] not in (None, 0.5):
            method += f" (prior {r['class_prior']})"
        out.append(
            [
                r["vehicle"],
                method,
                r["seed"],
                (r["data_sha256"] or "")[:8],
                r["steps"],
                None if r["objective"] is None else f"{r['objective']:.4f}",
                f"{r['auroc']:.4f}",
                f"{r['mean_tpr']:.4f}",
                r["tpr_traversable"],
                r["tpr_non_traversable"],
            ]
        )
    header = [
        "vehicle",
        "method",
        "seed",
        "data",
        "steps",
        "objective",
        "AUROC",
        "mean TPR",
        "trav.",
        "non-trav.",
    ]
    text = [_table(header, out)]
    if not args.summary:
        return rows, text[0]
    summed = seed_summary(rows)
    text.append("")
    text.append(
        _table(
            ["vehicle", "method", "seeds", "AUROC mean (min-max)", "mean TPR mean (min-max)"],
            [
                [
                    s["vehicle"],
                    s["method"],
                    ", ".join(map(str, s["seeds"])),
                    f"{s['auroc_mean']:.4f} ({s['auroc_min']:.4f}-{s['auroc_max']:.4f})",
                    f"{s['mean_tpr_mean']:.4f} ({s['mean_tpr_min']:.4f}-{s['mean_tpr_max']:.4f})",
                ]
                for s in summed
            ],
        )
    )
    text.append("")
    for vehicle in sorted({s["vehicle"] for s in summed}):
        order = next(s["paper_order"] for s in summed if s["vehicle"] == vehicle)
        text.append(
            f"- {vehicle}: paper order of the means (ScaTE > nnPU > SVDDs): AUROC "
            f"{order['auroc_mean']}, mean TPR {order['mean_tpr_mean']}"
        )
    return {"rows": rows, "summary": summed}, "\n".join(text)


def _cost_terms(args: argparse.Namespace) -> tuple[Any, str]:
    from scate_model.nav.diagnose import cost_terms, suite_episode

    env, agent, seed, options = suite_episode(args.suite, args.key)
    try:
        r = cost_terms(env, agent, seed=seed, steps=args.steps, options=options, every=args.every)
    finally:
        env.close()
    names = sorted({k for p in r["plans"] for k in p["costs"]})
    plans = _table(
        ["step", "steer", "throttle", "speed m/s", *names],
        [
            [p["step"], *p["action"], p["speed_mps"], *(p["costs"].get(k) for k in names)]
            for p in r["plans"]
        ],
    )
    terms = sorted({k for x in r["rollouts"] for k in x["terms"]})
    parts = sorted({k for x in r["rollouts"] for k in x["uncertainty_parts"]})
    rollouts = _table(
        ["rollout", "ahead m", "final speed m/s", *terms, "total", *(f"U: {k}" for k in parts)],
        [
            [
                x["rollout"],
                x["ahead_m"],
                x["final_speed_mps"],
                *(x["terms"][k] for k in terms),
                x["total"],
                *(x["uncertainty_parts"][k] for k in parts),
            ]
            for x in r["rollouts"]
        ],
    )
    head = f"{args.suite} {args.key}: {r['steps']} steps, outcome {r['outcome']}"
    foot = "(U: the Uncertainty summands before alpha1)"
    return (
        r,
        f"{head}\n\n{plans}\n\nlast plan's rollouts, farthest and least far ahead:\n\n"
        f"{rollouts}\n{foot}",
    )


def _costmap_classes(args: argparse.Namespace) -> tuple[Any, str]:
    import gymnasium as gym

    import scate_gym  # noqa: F401 - registers the env
    from scate_model.nav.agents import SMPPIAgent
    from scate_model.nav.diagnose import costmap_classes

    costmap = json.loads(args.costmap) if args.costmap else None
    share: float | str | None = args.contact_share
    if share == "none":
        share = None
    elif share != "auto":
        share = float(share)
    agent = SMPPIAgent.for_vehicle(
        args.vehicle, seed=args.seed, costmap=costmap, contact_share=share
    )
    env = gym.make("ScaTE-OffRoad-v0", vehicle=args.vehicle, scene=args.scene)
    try:
        r = costmap_classes(env, agent, seed=args.seed, steps=args.steps)
    finally:
        env.close()
    levels = list(next(iter(r["classes"].values()))["query_below"]) if r["classes"] else []
    text = [
        f"{args.vehicle} {args.scene} seed {args.seed}: at x = {r['position_m'][0]:.1f} m, "
        f"y = {r['position_m'][1]:.1f} m; threshold {r['threshold']:.3f}; "
        f"{r['known_cells']} known cells\n",
        _table(
            [
                "class",
                "cells",
                "raw q10",
                "raw q50",
                "query q10",
                "query q50",
                *(f"query < {x}" for x in levels),
            ],
            [
                [
                    name,
                    c["cells"],
                    *c["raw_q10_q50"],
                    *c["query_q10_q50"],
                    *c["query_below"].values(),
                ]
                for name, c in r["classes"].items()
            ],
        ),
        "\npredicted front-left peak force / static load at 4 m/s:\n",
        _table(["class", "q50", "q90"], [[k, v["q50"], v["q90"]] for k, v in r["force"].items()]),
    ]
    if r["bump_heights"]:
        text += [
            "\nbump cells by height above the ground:\n",
            _table(
                ["height m", "cells", "raw < thr", "query < thr", "force q50"],
                [
                    [
                        f"{b['range_m'][0]:.1f}-{b['range_m'][1]:.1f}",
                        b["cells"],
                        b["raw_below"],
                        b["query_below"],
                        b["force_q50"],
                    ]
                    for b in r["bump_heights"]
                ],
            ),
        ]
    return r, "\n".join(text)


# --------------------------------------------------------------------------- parser
def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="scate-diag", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    def add(name: str, func: Callable[[argparse.Namespace], tuple[Any, str]], help_: str):
        p = sub.add_parser(name, help=help_, description=help_)
        p.set_defaults(func=func)
        p.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
        p.add_argument("--threads", type=_positive_int, default=1, help="torch CPU threads (1)")
        return p

    p = add("class-scores", _class_scores, "a checkpoint's score percentiles per semantic class")
    p.add_argument("ckpt", help="checkpoint (.pt)")
    p.add_argument("data", help="labelled dataset (eval or val, the checkpoint's vehicle)")
    p.add_argument("--percentiles", type=float, nargs="+", default=[5, 25, 50, 75, 95])
    p.add_argument(
        "--scene", help="scene DATA was collected on: adds the rates by height and by slope"
    )
    p.add_argument("--step-m", type=float, default=0.15, help="half the slope baseline [m]")

    p = add("thresholds", _thresholds, "label-free traversable thresholds and their TPRs")
    p.add_argument("ckpt", help="checkpoint (.pt)")
    p.add_argument("data", help="labelled dataset the rules are scored on (eval or val)")
    p.add_argument("--train-data", help="the checkpoint's training dataset: adds the Otsu rules")
    p.add_argument("--tiles", type=_positive_int, default=8, help="training tiles for Otsu (8)")
    p.add_argument(
        "--shares",
        type=float,
        nargs="+",
        default=[0.99, 0.95, 0.9, 0.8],
        help="contact shares (SMPPIAgent(contact_share=...)) to score",
    )

    p = add("pu-auc", _pu_auc, "label-free PU-AUC next to the true AUROC on training tiles")
    p.add_argument("train_data", help="the checkpoints' training dataset")
    p.add_argument("ckpt", nargs="+", help="checkpoints (.pt)")
    p.add_argument("--tiles", type=_positive_int, default=8, help="tiles drawn (8)")

    p = add("crop-prior", _crop_prior, "share of terrain among unlabeled training-crop points")
    p.add_argument("data", nargs="+", help="training datasets")
    p.add_argument("--config", default="nnpu", help="training config: shipped name or TOML (nnpu)")
    p.add_argument("--batches", type=_positive_int, default=40, help="batches drawn (40)")

    p = add("seeds", _seeds, "Table I of every training seed next to its restart objective")
    p.add_argument("eval_dirs", nargs="+", type=Path, help="scate-eval --out folders")
    p.add_argument("--summary", action="store_true", help="also the per-method seed summary")

    p = add("cost-terms", _cost_terms, "replay a benchmark episode and print its cost terms")
    p.add_argument("suite", help="suite name or TOML")
    p.add_argument("key", help="job key vehicle/scene/method/seed, e.g. suv/scenario_1/scate/0")
    p.add_argument("--steps", type=_positive_int, default=40, help="control steps (40)")
    p.add_argument("--every", type=_positive_int, default=3, help="report every N-th step (3)")

    p = add("costmap-classes", _costmap_classes, "how the ScaTE cost map reads each true class")
    p.add_argument("vehicle", help="vehicle name (its shipped ScaTE checkpoint is used)")
    p.add_argument("--scene", default="scenario_1", help="scene (scenario_1)")
    p.add_argument("--seed", type=int, default=0, help="reset and controller seed (0)")
    p.add_argument("--steps", type=_positive_int, default=60, help="control steps (60)")
    p.add_argument("--costmap", help="CostMapConfig fields as JSON")
    p.add_argument(
        "--contact-share",
        default="auto",
        help="share of the vehicle's contacts the threshold is calibrated on, 'auto' or 'none' "
        "(the paper's 0.5)",
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import torch

    from scate_gym.io import atomic_write_json

    threads = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    try:
        payload, text = args.func(args)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"scate-diag {args.command}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        torch.set_num_threads(threads)
    print(text)
    if args.json is not None:
        atomic_write_json(args.json, payload)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
