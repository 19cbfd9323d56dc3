"""Model speed: inference on a 65k-point cloud (neighbour search included) and training time.

Run (with the package installed)::

    python benchmarks/perf/model.py [--data data/train/suv] [--points 65536] [--repeats 5] \
        [--train-steps 20] [--config scate] [--restarts 2] \
        [--compile] [--one-pass] [--json FILE]

- ``inference``: ``Predictor.features`` + ``score`` on a cloud of ``--points`` points cut from
  the dataset (the nearest points to a driven-path sample, at the map's 0.1 m voxels), split
  into the KD-tree index building (``neighbours_s``) and the network's forward pass
  (``forward_s``), at 1 and at 2 torch threads; the target is 0.1 s in total (10 Hz). The
  ratio ``2 threads / 1 thread`` is the peer comparison made in the same run. The eager
  forward works through each LFA block in cache-sized chunks of points
  (``scate_model.learn.randlanet.CHUNK_ELEMENTS``); ``--one-pass`` also times it in one pass over
  the whole cloud (as training runs it), and
  ``chunked / one-pass`` at 2 threads is that peer ratio. With
  ``--compile`` the same is timed with the backbone under ``torch.compile``
  (``Predictor(compile=True)``), and ``compiled / eager`` at 2 threads is the peer ratio; the
  first, untimed forward pass (``first_forward_s``) is where it compiles.
- ``training``: seconds per optimiser step of the config (batch of crops, neighbour indices,
  forward, backward; both views when the config has two) over ``--train-steps`` steps after 2
  untimed ones, and that times the config's ``steps`` times ``--restarts`` (the seeds
  ``scate-train --restarts`` trains): the training time of one model (target: at most 20
  minutes per model on two cores). ``--train-steps 0`` skips it.

- ``forward_gflop``: the floating-point work of the matrix products (linear layers) in one
  forward pass and score of the cloud, counted by ``torch.utils.flop_counter`` (elementwise
  ops such as LayerNorm, softmax and the gathers are not counted), and ``gemm_gflops``, the
  throughput of a 2048 x 2048 float32 matrix product measured in the same run at 1 and 2
  threads. ``forward_matmul_bound_s`` is their ratio at 2 threads: the time the forward's
  matrix products alone would take at this machine's large-GEMM throughput: a lower bound on
  the forward pass as the network computes it, whatever the layout or kernel (its products
  are narrow, 4 to 256 channels, and run below that rate). The header's
  ``cpu_microarchitecture`` says which CPU it was.

Other processes slow every figure; the load average before and after is reported.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scate_gym.io import atomic_write_json
from scate_gym.provenance import run_header
from scate_model.learn import randlanet
from scate_model.learn.config import TrainConfig, load_train_config
from scate_model.learn.data import TrainingData
from scate_model.learn.neighbours import collate, levels_for
from scate_model.learn.predictor import Predictor
from scate_model.learn.train import build_model, compute_losses, draw_crops, training_batch


def _cloud(data: TrainingData, n: int, rng: np.random.Generator) -> np.ndarray:
    from scipy.spatial import cKDTree

    tile = max(data.tiles, key=lambda t: len(t.points))
    centre = tile.track_xy[rng.integers(len(tile.track_xy))]
    _, idx = cKDTree(tile.points[:, :2]).query(centre, k=min(n, len(tile.points)))
    return tile.points[np.sort(idx)]


@contextlib.contextmanager
def _one_pass(enabled: bool = True) -> Iterator[None]:
    """Every LFA block in a single chunk while inside (``enabled``), as training runs it."""
    chunk = randlanet.CHUNK_ELEMENTS
    if enabled:
        randlanet.CHUNK_ELEMENTS = 1 << 62
    try:
        yield
    finally:
        randlanet.CHUNK_ELEMENTS = chunk


def bench_inference(
    pred: Predictor, cloud: np.ndarray, repeats: int, threads: int, one_pass: bool = False
) -> dict:
    torch.set_num_threads(threads)
    with _one_pass(one_pass):
        row = _time_inference(pred, cloud, repeats, threads)
    return {**row, "chunked": not one_pass and not pred.compiled}


def _time_inference(pred: Predictor, cloud: np.ndarray, repeats: int, threads: int) -> dict:
    m = pred.config.model
    nb, fw = [], []
    first_s = 0.0
    for r in range(repeats + 1):
        t0 = time.perf_counter()
        levels = levels_for(cloud, m, rng=np.random.default_rng(r), workers=threads)
        batch = collate([levels])
        t1 = time.perf_counter()
        with torch.no_grad():
            x = pred.backbone(batch)[0]
            pred.net.score(x)
        t2 = time.perf_counter()
        if r:  # first pass untimed (allocator warm-up; compilation when compiled)
            nb.append(t1 - t0)
            fw.append(t2 - t1)
        else:
            first_s = t2 - t1
    total = [a + b for a, b in zip(nb, fw, strict=True)]
    return {
        "threads": threads,
        "compiled": pred.compiled,
        "neighbours_s": statistics.median(nb),
        "forward_s": statistics.median(fw),
        "total_s": statistics.median(total),
        "hz": 1.0 / statistics.median(total),
        "first_forward_s": first_s,
    }


def forward_gflop(pred: Predictor, cloud: np.ndarray) -> float:
    """GFLOP of the matrix products in one forward pass and score of ``cloud`` (one pass, as
    ``torch.utils.flop_counter.FlopCounterMode`` counts them: 2 per multiply-add)."""
    from torch.utils.flop_counter import FlopCounterMode

    levels = collate([levels_for(cloud, pred.config.model, rng=np.random.default_rng(0))])
    # chunks do the same work as one pass; one pass counts it once
    with _one_pass(), torch.no_grad(), FlopCounterMode(display=False) as counter:
        pred.net.score(pred.net.features(levels)[0])
    return counter.get_total_flops() / 1e9


def gemm_gflops(threads: int, n: int = 2048, repeats: int = 10) -> float:
    """Measured float32 GFLOP/s of an ``n x n`` matrix product on ``threads`` torch threads."""
    torch.set_num_threads(threads)
    gen = torch.Generator().manual_seed(0)
    a, b = torch.randn(n, n, generator=gen), torch.randn(n, n, generator=gen)
    for _ in range(2):
        a @ b
    t0 = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * n**3 * repeats / (time.perf_counter() - t0) / 1e9


def bench_training(
    config: TrainConfig, data: TrainingData, steps: int, threads: int, restarts: int = 1
) -> dict:
    torch.set_num_threads(threads)
    net = build_model(config, data.num_wheels, seed=0)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    rng = np.random.default_rng(0)
    times = []
    for step in range(steps + 2):
        t0 = time.perf_counter()
        batch = training_batch(draw_crops(data, config, rng), config, rng)
        losses = compute_losses(net, config, batch, step)
        opt.zero_grad()
        losses["total"].backward()
        opt.step()
        if step >= 2:
            times.append(time.perf_counter() - t0)
    per_step = statistics.median(times)
    return {
        "threads": threads,
        "method": config.method,
        "s_per_step": per_step,
        "config_steps": config.steps,
        "restarts": restarts,
        "train_time_min": restarts * per_step * config.steps / 60.0,
    }


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="data/train/suv")
    p.add_argument("--config", default=None, help="training config TOML (default: defaults)")
    p.add_argument("--points", type=int, default=65536)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--train-steps", type=int, default=20, help="0: no training figures")
    p.add_argument(
        "--compile",
        action="store_true",
        help="also time the backbone under torch.compile (Predictor(compile=True))",
    )
    p.add_argument(
        "--one-pass",
        action="store_true",
        help="also time the eager forward with each LFA block in one pass (no chunks)",
    )
    p.add_argument("--restarts", type=int, default=1, help="scate-train --restarts of the model")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    config = load_train_config(args.config) if args.config else TrainConfig()
    data = TrainingData(args.data, config.regression_target)
    load_before = os.getloadavg()
    net = build_model(config, data.num_wheels, seed=0)
    from scate_model.learn.checkpoint import Checkpoint

    meta = {
        "vehicle": data.manifest["vehicle"],
        "num_wheels": data.num_wheels,
        "static_wheel_load_n": data.static_wheel_load_n,
        "top_speed_mps": data.top_speed_mps,
        "voxel_m": data.voxel_m,
    }
    checkpoint = Checkpoint(config, meta, net.state_dict())
    cloud = _cloud(data, args.points, np.random.default_rng(0))
    preds = [Predictor(checkpoint)]
    if args.compile:
        preds.append(Predictor(checkpoint, compile=True))
    inference = [bench_inference(p, cloud, args.repeats, t) for p in preds for t in (1, 2)]
    if args.one_pass:
        inference += [bench_inference(preds[0], cloud, args.repeats, t, True) for t in (1, 2)]
    total = {(r["compiled"], r["chunked"], r["threads"]): r["total_s"] for r in inference}
    gflop = forward_gflop(preds[0], cloud)
    gemm = {t: gemm_gflops(t) for t in (1, 2)}
    training = []
    if args.train_steps > 0:
        training = [
            bench_training(config, data, args.train_steps, t, args.restarts) for t in (1, 2)
        ]
    load_after = os.getloadavg()
    result = {
        **run_header(argv, packages=("torch", "scipy")),
        "dataset": str(args.data),
        "points": len(cloud),
        "params": sum(p.numel() for p in net.parameters()),
        "inference": inference,
        "inference_ratio_2_over_1_thread": total[(False, True, 2)] / total[(False, True, 1)],
        "inference_ratio_compiled_over_eager_2_threads": (
            total[(True, False, 2)] / total[(False, True, 2)] if args.compile else None
        ),
        "inference_ratio_chunked_over_one_pass_2_threads": (
            total[(False, True, 2)] / total[(False, False, 2)] if args.one_pass else None
        ),
        "inference_target_s": 0.1,
        "forward_gflop": gflop,
        "gemm_gflops": {str(t): v for t, v in gemm.items()},
        "forward_matmul_bound_s": gflop / gemm[2],
        "training": training,
        "training_target_min": 20.0,
        "load_average_before": load_before,
        "load_average_after": load_after,
    }
    print(f"model: {result['params']} parameters, cloud of {len(cloud)} points")
    print(
        "backbone  threads  neighbours [s]  forward [s]  total [s]   Hz   first forward [s]"
        "   (target 0.1 s, 10 Hz)"
    )
    for r in inference:
        kind = "compiled" if r["compiled"] else ("eager" if r["chunked"] else "one-pass")
        print(
            f"{kind:>8s}  {r['threads']:7d}  {r['neighbours_s']:14.3f}  {r['forward_s']:11.3f}  "
            f"{r['total_s']:9.3f}  {r['hz']:4.1f}  {r['first_forward_s']:17.1f}"
        )
    print(
        f"forward: {gflop:.2f} GFLOP in matrix products; this machine's GEMM "
        f"{gemm[1]:.1f} / {gemm[2]:.1f} GFLOP/s at 1 / 2 threads, so at least "
        f"{gflop / gemm[2]:.3f} s for the products alone at 2 threads"
    )
    for key in ("compiled_over_eager", "chunked_over_one_pass"):
        ratio = result[f"inference_ratio_{key}_2_threads"]
        if ratio is not None:
            print(f"total time at 2 threads, {key.replace('_', ' ')}: {ratio:.3f}")
    if training:
        print(
            f"threads  s/step   one model, {args.restarts} restart(s) [min]"
            "   (target 20 min per model)"
        )
    for r in training:
        print(f"{r['threads']:7d}  {r['s_per_step']:6.3f}   {r['train_time_min']:15.1f}")
    print(f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f}")
    if args.json:
        atomic_write_json(args.json, result)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
