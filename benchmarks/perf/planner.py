"""Planner speed: our Smooth MPPI against ``pytorch_mppi.SMPPI`` on the same dynamics and cost,
and the perception-plus-control loop of :class:`scate_model.nav.agents.SMPPIAgent` on the env.

Run (with the package and ``pytorch-mppi`` installed)::

    python benchmarks/perf/planner.py [--samples 1024] [--horizon 30] [--repeats 7] \
        [--threads 2] [--vehicles compact_car,offroad_6x6] [--loop-steps 30] \
        [--scene scenario_1] [--lidar hdl32] [--head shipped|standin] [--json FILE]

Per vehicle, one control command = sample ``K x T`` sequences, roll them out through
:class:`~scate_model.nav.dynamics.VehicleDynamics`, and price them with
:class:`~scate_model.nav.costs.NavigationCost` (policy ``scate``: Uncertainty from the map, the
wheel-force head evaluated **once** for all ``K x T x W`` wheel contacts with each rollout's
speed and heading over the cached cell features, goal terms). The head's first layer is split
(``W [x; s] = W_x x + W_s s``): its feature half runs once per map cell the rollouts touch,
the state half per row (``Predictor.wheel_force_cells``). ``--head shipped`` (default) is the
shipped ``scate`` checkpoint of the vehicle (``d = 32`` features per cell, one two-layer head
per wheel with 32 hidden units); ``--head standin`` a wider stand-in with a random head
(``d = 48``, hidden 64, input ``d + 3``: feature, speed, cos/sin heading; output mean and log
std), evaluated the same way. The map (64 m, 0.25 m cells) is filled from a synthetic rough
terrain scan through the head's own encoder.

- ``ours``: :class:`scate_model.nav.smppi.SMPPI`.
- ``pytorch_mppi``: ``pytorch_mppi.SMPPI`` with the same dynamics, the same cost (as its
  ``terminal_state_cost`` over the whole trajectory, so the head also runs once per command),
  the same noise, bounds, temperature and smoothness weight; its noise is drawn from a
  ``torch.Generator`` too (``_sample_noise`` overridden) so the two do the same random work.

Both run in the same process, interleaved per repeat; figures are medians. Besides the rate, it
reports each controller's largest sampled step ``|u_t - u_{t-1}|`` over its bound
(``rate_max * dt``; <= 1 means the derivative bound holds) and our time split (sample,
rollout, cost, of which the head).

``loop``: ``SMPPIAgent`` (the same predictor, its default perception: every 5th step, on the
fused map of its last 8 scans; ``planner.json`` was measured when it was every 2nd step on
single scans) driving the env
with the chosen LiDAR: agent time per step (perception steps and control-only steps apart) and
the env step time, giving the perception-plus-control rate (agent only) and the whole loop rate
(agent + simulation).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import scate_gym
from scate_gym.io import atomic_write_json
from scate_gym.lidar import LIDAR_PRESETS
from scate_gym.provenance import run_header
from scate_gym.vehicle import load_vehicle
from scate_model.learn.predictor import Predictor
from scate_model.learn.shipped import require_checkpoint
from scate_model.nav.agents import SMPPIAgent
from scate_model.nav.costmap import CostMap
from scate_model.nav.costs import ForceStability, NavigationCost
from scate_model.nav.dynamics import VehicleDynamics
from scate_model.nav.smppi import SMPPI, SMPPIConfig

FEATURE_DIM = 48
HIDDEN = 64
SEED = 2024
DEFAULT_VEHICLES = ("compact_car", "offroad_6x6")


class MLPPredictor:
    """Stand-in :class:`~scate_model.nav.costmap.TraversabilityPredictor` with a realistic head.

    ``encode``: a fixed random two-layer MLP on (z, z^2, local offsets) -> ``d`` features and a
    sigmoid score. ``wheel_force``: one two-layer MLP per wheel on ``[feature, speed, cos
    heading, sin heading]`` -> mean ``F_s (1 + softplus)`` and std ``F_s * exp(log std)`` [N].
    """

    def __init__(self, vehicle: str, feature_dim: int = FEATURE_DIM, seed: int = SEED) -> None:
        spec = load_vehicle(vehicle)
        self.vehicle = spec.name
        self.num_wheels = spec.num_wheels
        self.feature_dim = feature_dim
        self.static_n = spec.static_wheel_load_n
        gen = torch.Generator().manual_seed(seed)

        def linear(n_in: int, n_out: int) -> tuple[torch.Tensor, torch.Tensor]:
            w = torch.randn(n_out, n_in, generator=gen) / math.sqrt(n_in)
            return w, torch.zeros(n_out)

        self.enc1 = linear(4, HIDDEN)
        self.enc2 = linear(HIDDEN, feature_dim)
        self.cls = linear(feature_dim, 1)
        self.heads = [
            (linear(feature_dim + 3, HIDDEN), linear(HIDDEN, 2)) for _ in range(self.num_wheels)
        ]

    def encode(self, points_world: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        p = torch.as_tensor(np.asarray(points_world, dtype=np.float32))
        local = p - p.mean(dim=0)
        x = torch.stack([local[:, 2], local[:, 2].square(), local[:, 0] * 0.01, local[:, 1] * 0.01])
        h = torch.relu(torch.addmm(self.enc1[1], x.T, self.enc1[0].T))
        feats = torch.tanh(torch.addmm(self.enc2[1], h, self.enc2[0].T))
        score = torch.sigmoid(torch.addmm(self.cls[1], feats, self.cls[0].T)[:, 0] + 2.0)
        return feats, score

    def wheel_force(
        self,
        features: torch.Tensor,
        speed_mps: torch.Tensor,
        heading_rad: torch.Tensor,
        wheel: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Every row its own cell: :meth:`wheel_force_cells` with ``rows = 0..M-1``."""
        return self.wheel_force_cells(
            features, torch.arange(len(features)), speed_mps, heading_rad, wheel
        )

    def wheel_force_cells(
        self,
        cell_features: torch.Tensor,
        rows: torch.Tensor,
        speed_mps: torch.Tensor,
        heading_rad: torch.Tensor,
        wheel: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``wheel_force(cell_features[rows], ...)`` with the first layer's feature half once
        per cell, as the learned predictor does."""
        d = self.feature_dim
        s = torch.stack([speed_mps, torch.cos(heading_rad), torch.sin(heading_rad)], dim=1)
        mean = torch.empty(len(rows))
        std = torch.empty(len(rows))
        for w, ((w1, b1), (w2, b2)) in enumerate(self.heads):
            sel = wheel == w
            per_cell = torch.addmm(b1, cell_features, w1[:, :d].T)
            h = per_cell.index_select(0, rows[sel]).addmm_(s[sel], w1[:, d:].T).relu_()
            out = torch.addmm(b2, h, w2.T)
            mean[sel] = self.static_n * (1.0 + torch.nn.functional.softplus(out[:, 0]))
            std[sel] = self.static_n * torch.exp(out[:, 1].clamp(-5, 2)) * 0.1
        return mean, std


def rough_scan(centre: tuple[float, float], size_m: float, seed: int = SEED) -> np.ndarray:
    """(N, 3) float32 world points of a synthetic rough terrain around ``centre`` [m]."""
    rng = np.random.default_rng(seed)
    n = 120_000
    xy = rng.uniform(-0.5 * size_m, 0.5 * size_m, (n, 2)) + np.asarray(centre)
    z = 0.3 * np.sin(0.4 * xy[:, 0]) * np.cos(0.3 * xy[:, 1]) + rng.normal(0.0, 0.02, n)
    return np.column_stack([xy, z]).astype(np.float32)


class GeneratorSMPPI:
    """``pytorch_mppi.SMPPI`` whose noise comes from a ``torch.Generator`` (built lazily)."""

    @staticmethod
    def make(generator: torch.Generator, *args: Any, **kwargs: Any) -> Any:
        from pytorch_mppi import SMPPI as TorchSMPPI

        class _SMPPI(TorchSMPPI):
            def _sample_noise(self, shape):  # same draws as ours: diagonal sigma
                z = torch.randn(*shape, self.nu, generator=generator, dtype=self.dtype)
                return z * self._noise_sigma_sqrt_diag + self.noise_mu

        return _SMPPI(*args, **kwargs)


class TimedHead:
    """Wraps a predictor, timing ``wheel_force`` and ``wheel_force_cells``."""

    def __init__(self, predictor: Any) -> None:
        self.inner = predictor
        self.vehicle = predictor.vehicle
        self.num_wheels = predictor.num_wheels
        self.feature_dim = predictor.feature_dim
        self.seconds = 0.0

    def encode(self, points_world: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        return self.inner.encode(points_world)

    def wheel_force(self, *args):
        t0 = time.perf_counter()
        out = self.inner.wheel_force(*args)
        self.seconds += time.perf_counter() - t0
        return out

    def wheel_force_cells(self, *args):
        t0 = time.perf_counter()
        out = self.inner.wheel_force_cells(*args)
        self.seconds += time.perf_counter() - t0
        return out


def make_predictor(vehicle: str, head: str) -> Any:
    """The shipped ``scate`` checkpoint's :class:`~scate_model.learn.predictor.Predictor`
    (``head = "shipped"``) or the :class:`MLPPredictor` stand-in (``"standin"``)."""
    if head == "shipped":
        return Predictor.from_checkpoint(require_checkpoint(vehicle, "scate"), vehicle=vehicle)
    return MLPPredictor(vehicle)


def head_dims(predictor: Any) -> dict[str, int]:
    """Feature size and hidden width of the predictor's regression head."""
    if isinstance(predictor, Predictor):
        return {
            "feature_dim": predictor.feature_dim,
            "head_hidden": predictor.config.model.head_hidden,
        }
    return {"feature_dim": predictor.feature_dim, "head_hidden": HIDDEN}


def bench_controllers(
    vehicle: str, samples: int, horizon: int, repeats: int, head_kind: str = "shipped"
) -> dict[str, Any]:
    """Command rate of ours and pytorch_mppi's SMPPI (interleaved repeats), smoothness, split."""
    dyn = VehicleDynamics(vehicle)
    predictor = make_predictor(vehicle, head_kind)
    head = TimedHead(predictor)
    cm = CostMap({"size_m": 64.0, "cell_size_m": 0.25}, feature_dim=head.feature_dim)
    cm.integrate(head, rough_scan((0.0, 0.0), 64.0))
    cost = NavigationCost(dyn, cm, ForceStability(head, dyn.spec, "roll_pitch"), "scate")
    cost.set_goal((30.0, 5.0))
    cfg = SMPPIConfig(num_samples=samples, horizon=horizon)
    state = torch.tensor([0.0, 0.0, 0.1, 3.0, 0.0])
    ours = SMPPI(
        dyn,
        cost,
        dyn.nx,
        dyn.action_min,
        dyn.action_max,
        dyn.action_rate_max,
        cfg,
        generator=torch.Generator().manual_seed(SEED),
    )
    theirs = GeneratorSMPPI.make(
        torch.Generator().manual_seed(SEED),
        dyn,
        lambda s, u: torch.zeros(s.shape[0]),
        dyn.nx,
        torch.diag(torch.tensor(cfg.noise_sigma).square()),
        num_samples=samples,
        horizon=horizon,
        lambda_=cfg.temperature,
        u_min=-dyn.action_rate_max,
        u_max=dyn.action_rate_max,
        action_min=dyn.action_min,
        action_max=dyn.action_max,
        w_action_seq_cost=cfg.smoothness_weight,
        delta_t=cfg.dt_s,
        terminal_state_cost=lambda states, actions: cost(states[0], actions[0]),
    )
    bound = dyn.action_rate_max * cfg.dt_s
    times: dict[str, list[float]] = {"ours": [], "pytorch_mppi": []}
    step_ratio: dict[str, float] = {"ours": 0.0, "pytorch_mppi": 0.0}
    split: dict[str, list[float]] = {"sample": [], "rollout": [], "cost": [], "head": []}
    with torch.inference_mode():
        ours.command(state)
        theirs.command(state)
        for _ in range(repeats):
            t0 = time.perf_counter()
            prev = ours.u_prev.clone()
            ours.command(state)
            times["ours"].append(time.perf_counter() - t0)
            first = prev.expand(samples, 1, dyn.nu)
            steps = torch.diff(ours.actions, dim=1, prepend=first).abs() / bound
            step_ratio["ours"] = max(step_ratio["ours"], float(steps.max()))
            t0 = time.perf_counter()
            theirs.command(state)
            times["pytorch_mppi"].append(time.perf_counter() - t0)
            acts = theirs.perturbed_action
            steps = torch.diff(acts, dim=1).abs() / bound
            step_ratio["pytorch_mppi"] = max(step_ratio["pytorch_mppi"], float(steps.max()))
            # our split, measured apart
            t0 = time.perf_counter()
            actions, _ = ours.sample()
            t1 = time.perf_counter()
            states = ours.rollout(state, actions)
            t2 = time.perf_counter()
            head.seconds = 0.0
            cost(states, actions)
            t3 = time.perf_counter()
            split["sample"].append(t1 - t0)
            split["rollout"].append(t2 - t1)
            split["cost"].append(t3 - t2)
            split["head"].append(head.seconds)
    med = {k: statistics.median(v) for k, v in times.items()}
    ratios = [b / a for a, b in zip(times["ours"], times["pytorch_mppi"], strict=True)]
    return {
        "ours_hz": 1.0 / med["ours"],
        "pytorch_mppi_hz": 1.0 / med["pytorch_mppi"],
        "speed_ratio_ours_over_pytorch_mppi": statistics.median(ratios),
        "max_step_over_bound": step_ratio,
        "ours_split_ms": {k: 1000 * statistics.median(v) for k, v in split.items()},
        "head_rows_per_command": samples * horizon * dyn.spec.num_wheels,
        "head": {"kind": head_kind, **head_dims(predictor)},
        "command_s_per_repeat": times,
    }


def bench_loop(
    vehicle: str,
    scene: str,
    lidar: str,
    steps: int,
    samples: int,
    horizon: int,
    head_kind: str = "shipped",
):
    """SMPPIAgent + env: agent time per step (perception / control-only) and env step time."""
    env = gym.make("ScaTE-OffRoad-v0", vehicle=vehicle, scene=scene, lidar=lidar)
    agent = SMPPIAgent(
        vehicle,
        predictor=make_predictor(vehicle, head_kind),
        smppi={"num_samples": samples, "horizon": horizon},
        seed=SEED,
    )
    perceive: list[float] = []
    control: list[float] = []
    env_s: list[float] = []
    outcome = "running"
    try:
        obs, info = env.reset(seed=SEED)
        agent.reset()
        with torch.inference_mode():
            for i in range(steps):
                t0 = time.perf_counter()
                action = agent.act(obs, info)
                (perceive if i % agent.perception_every == 0 else control).append(
                    time.perf_counter() - t0
                )
                t0 = time.perf_counter()
                obs, _, terminated, truncated, info = env.step(action)
                env_s.append(time.perf_counter() - t0)
                if terminated or truncated:
                    outcome = str(info["outcome"])
                    break
    finally:
        env.close()
    agent_mean = (sum(perceive) + sum(control)) / max(len(perceive) + len(control), 1)
    env_mean = statistics.mean(env_s)
    return {
        "steps": len(env_s),
        "outcome": outcome,
        "agent_perception_step_ms": 1000 * statistics.median(perceive[1:] or perceive),
        "agent_control_step_ms": 1000 * statistics.median(control) if control else None,
        "env_step_ms": 1000 * statistics.median(env_s),
        "agent_hz": 1.0 / agent_mean,
        "loop_hz": 1.0 / (agent_mean + env_mean),
    }


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=1024, help="K, sampled sequences")
    parser.add_argument("--horizon", type=int, default=30, help="T, steps per sequence")
    parser.add_argument("--repeats", type=int, default=7, help="timed commands per controller")
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    parser.add_argument(
        "--vehicles", default=",".join(DEFAULT_VEHICLES), help="comma-separated vehicle names"
    )
    parser.add_argument("--loop-steps", type=int, default=30, help="env steps of the loop run")
    parser.add_argument("--scene", default="scenario_1", help="scene of the loop run")
    parser.add_argument("--lidar", default="hdl32", help=f"one of {sorted(LIDAR_PRESETS)}")
    parser.add_argument(
        "--head",
        choices=("shipped", "standin"),
        default="shipped",
        help="regression head: the shipped scate checkpoint's, or the d=48 / hidden-64 stand-in",
    )
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this file")
    args = parser.parse_args(argv)
    for key in ("samples", "horizon", "repeats", "threads"):
        if getattr(args, key) < 1:
            parser.error(f"--{key} must be >= 1, got {getattr(args, key)}")
    if args.loop_steps < 0:
        parser.error(f"--loop-steps must be >= 0, got {args.loop_steps}")
    if args.lidar not in LIDAR_PRESETS:
        parser.error(f"unknown --lidar {args.lidar!r}; valid presets are {sorted(LIDAR_PRESETS)}")
    args.vehicles = [v.strip() for v in args.vehicles.split(",") if v.strip()]
    for v in args.vehicles:
        try:
            load_vehicle(v)
        except ValueError as e:
            parser.error(f"--vehicles: {e}")
    try:
        import pytorch_mppi  # noqa: F401
    except ImportError:
        parser.error("pytorch_mppi is missing: pip install pytorch-mppi")
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    load_before = os.getloadavg()
    results: dict[str, Any] = {}
    for v in args.vehicles:
        sys.stderr.write(f"controllers {v} ...\n")
        results[v] = {
            "controllers": bench_controllers(v, args.samples, args.horizon, args.repeats, args.head)
        }
        if args.loop_steps:
            sys.stderr.write(f"loop {v} on {args.scene} ...\n")
            results[v]["loop"] = bench_loop(
                v, args.scene, args.lidar, args.loop_steps, args.samples, args.horizon, args.head
            )
    load_after = os.getloadavg()
    print(
        f"\nScaTE-Gym {scate_gym.__version__}: SMPPI K={args.samples} x T={args.horizon}, "
        f"{args.threads} torch threads, {args.repeats} repeats (medians); 1-min load average "
        f"{load_before[0]:.2f} before, {load_after[0]:.2f} after (other processes share the CPU "
        "when it exceeds 0)"
    )
    header = ("vehicle", "ours Hz", "pytorch_mppi Hz", "ours/theirs", "step/bound ours",
              "step/bound theirs", "head ms", "cost ms", "rollout ms")  # fmt: skip
    rows = []
    for v, r in results.items():
        c = r["controllers"]
        rows.append(
            (
                v,
                f"{c['ours_hz']:.1f}",
                f"{c['pytorch_mppi_hz']:.1f}",
                f"{c['speed_ratio_ours_over_pytorch_mppi']:.2f}",
                f"{c['max_step_over_bound']['ours']:.2f}",
                f"{c['max_step_over_bound']['pytorch_mppi']:.2f}",
                f"{c['ours_split_ms']['head']:.1f}",
                f"{c['ours_split_ms']['cost']:.1f}",
                f"{c['ours_split_ms']['rollout']:.1f}",
            )
        )
    print(_table(header, rows))
    print("step/bound: largest sampled |u_t - u_(t-1)| over rate_max * dt (<= 1: bound holds)")
    if args.loop_steps:
        header = ("vehicle", "agent Hz", "loop Hz", "perceive ms", "control ms", "env ms",
                  "steps", "outcome")  # fmt: skip
        rows = []
        for v, r in results.items():
            lp = r["loop"]
            ctl = lp["agent_control_step_ms"]
            rows.append(
                (
                    v,
                    f"{lp['agent_hz']:.1f}",
                    f"{lp['loop_hz']:.1f}",
                    f"{lp['agent_perception_step_ms']:.1f}",
                    "-" if ctl is None else f"{ctl:.1f}",
                    f"{lp['env_step_ms']:.1f}",
                    str(lp["steps"]),
                    lp["outcome"],
                )
            )
        print(f"\nperception + control loop on {args.scene}, LiDAR {args.lidar}")
        print(_table(header, rows))
    if args.json is not None:
        data = {
            **run_header(argv, packages=("torch", "pytorch-mppi", "pybullet")),
            "config": {
                "samples": args.samples,
                "horizon": args.horizon,
                "repeats": args.repeats,
                "threads": args.threads,
                "vehicles": args.vehicles,
                "head": args.head,
                "loop_steps": args.loop_steps,
                "scene": args.scene,
                "lidar": args.lidar,
                "seed": SEED,
                "load_average_before_after": [load_before[0], load_after[0]],
            },
            "results": results,
        }
        atomic_write_json(args.json, data)
        print(f"wrote {args.json}")
    return 0


def _table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]

    def line(cells: tuple[str, ...]) -> str:
        first, *rest = zip(cells, widths, strict=True)
        return "  ".join([first[0].ljust(first[1]), *(c.rjust(w) for c, w in rest)])

    return "\n".join([line(header), "  ".join("-" * w for w in widths), *map(line, rows)])


if __name__ == "__main__":
    sys.exit(main())
