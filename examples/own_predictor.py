"""A traversability model of your own behind the predictor protocol, driven by the SMPPI navigator.

:class:`LocalPlanePredictor` is a hand-made model, not a learned one: it fits a plane to each
LiDAR point's neighbourhood (the points within ``radius_m`` of it in x-y, found with scipy's
``cKDTree``) and reads three numbers off the fit, the point's *features*:

- ``slope_deg``: the plane's inclination [deg];
- ``step_m``: the largest distance of a neighbour from the plane, measured vertically [m];
- ``roughness_m``: the root-mean-square of those distances [m].

A point is traversable (normal score >= 0.5) when its slope is below ``max_slope_deg`` and its
step below ``max_step_m``; by default half the vehicle's static tipping angle and the smaller of
its ground clearance and half its wheel radius, the limits of
:class:`scate_model.nav.agents.GeometricAgent`. The score is
``clip(1 - 0.5 * max(slope / max_slope, step / max_step), 0, 1)``, so a wall, a tree trunk
or a step taller than the limit scores below 0.5, flat ground 1.

Its wheel-force model is as simple: a wheel on a cell carries its static load, scaled up by
the cell's roughness and by speed (``static * (1 + roughness / max_step * (1 + |v| / 5 m/s))``),
with a standard deviation of a third of the excess plus 5 % of the static load. Heading is
ignored. It knows nothing a vehicle learned from its own wheels; it is here to show the
interface, and as a geometric baseline of your own to start from.

Run one episode (``--max-steps`` cuts it short; without it the env's time limit ends it)::

    python examples/own_predictor.py --vehicle compact_car --scene scenario_1
    python examples/own_predictor.py --vehicle suv --scene scenario_1 --max-steps 20 \\
        --lidar tiny --samples 128

See ``docs/bring_your_own_method.md``.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

import numpy as np
import torch
from scipy.spatial import cKDTree

from scate_gym.vehicle import VehicleSpec, load_vehicle
from scate_model.nav.agents import SMPPIAgent

__all__ = ["LocalPlanePredictor", "OwnSMPPIAgent", "main"]

SPEED_REF_MPS = 5.0
"""Speed at which the roughness term of the wheel force doubles [m/s]."""


class LocalPlanePredictor:
    """Traversability from a plane fitted to each point's neighbourhood (module docstring).

    Implements :class:`scate_model.learn.protocol.TraversabilityPredictor`.

    Args:
        spec: the vehicle; its name, wheel count, static wheel load and limits are used.
        radius_m: neighbourhood radius in x-y [m].
        max_neighbours: at most this many nearest points per neighbourhood.
        max_slope_deg: steepest traversable plane [deg]; default half the static tipping angle.
        max_step_m: tallest traversable step [m]; default min(ground clearance, wheel radius / 2).

    Raises:
        ValueError: a radius, limit or neighbour count that is not positive.
    """

    feature_dim: int = 3
    """d: (slope_deg, step_m, roughness_m) per point."""

    def __init__(
        self,
        spec: VehicleSpec,
        *,
        radius_m: float = 0.35,
        max_neighbours: int = 16,
        max_slope_deg: float | None = None,
        max_step_m: float | None = None,
    ) -> None:
        self.vehicle = spec.name
        self.num_wheels = spec.num_wheels
        self.static_load_n = spec.static_wheel_load_n
        self.radius_m = float(radius_m)
        self.max_neighbours = int(max_neighbours)
        self.max_slope_deg = (
            0.5 * spec.static_tipping_angle_deg if max_slope_deg is None else float(max_slope_deg)
        )
        self.max_step_m = (
            min(spec.ground_clearance_m, 0.5 * spec.wheel_radius_m)
            if max_step_m is None
            else float(max_step_m)
        )
        for key in ("radius_m", "max_slope_deg", "max_step_m"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be a positive number, got {value!r}")
        if self.max_neighbours < 3:
            raise ValueError(f"max_neighbours must be >= 3 (a plane), got {self.max_neighbours}")

    def geometry(self, points_world: np.ndarray) -> np.ndarray:
        """``(N, 3)`` float64 (slope_deg, step_m, roughness_m) of ``points_world`` ``(N, 3)``
        [m], world frame, z up. A point with fewer than three neighbours reads as flat."""
        pts = np.asarray(points_world, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.isfinite(pts).all():
            raise ValueError(f"points_world must be finite (N, 3) [m], got shape {pts.shape}")
        n = len(pts)
        if n == 0:
            return np.zeros((0, 3))
        k = min(self.max_neighbours, n)
        _, idx = cKDTree(pts[:, :2]).query(pts[:, :2], k=k, distance_upper_bound=self.radius_m)
        idx = idx.reshape(n, k)
        valid = idx < n  # missing neighbours come back as index n
        nb = pts[np.where(valid, idx, 0)] - pts[:, None, :]  # (N, k, 3) relative to the point
        w = valid.astype(np.float64)
        dx, dy, dz = nb[..., 0] * w, nb[..., 1] * w, nb[..., 2] * w
        # weighted least squares z = a x + b y + c, one 3 x 3 system per point
        design = np.stack([dx, dy, w], axis=-1)  # (N, k, 3)
        normal = np.einsum("nki,nkj->nij", design, design) + 1e-9 * np.eye(3)
        coef = np.linalg.solve(normal, np.einsum("nki,nk->ni", design, dz)[..., None])[..., 0]
        resid = (dz - np.einsum("nki,ni->nk", design, coef)) * w
        count = w.sum(axis=1)
        slope = np.degrees(np.arctan(np.hypot(coef[:, 0], coef[:, 1])))
        step = np.abs(resid).max(axis=1)
        rough = np.sqrt((resid**2).sum(axis=1) / np.maximum(count, 1.0))
        flat = count < 3
        return np.where(flat[:, None], 0.0, np.stack([slope, step, rough], axis=1))

    def score(self, geometry: np.ndarray) -> np.ndarray:
        """Normal score ``(N,)`` in [0, 1] of :meth:`geometry` rows (>= 0.5 traversable)."""
        ratio = np.maximum(geometry[:, 0] / self.max_slope_deg, geometry[:, 1] / self.max_step_m)
        return np.clip(1.0 - 0.5 * ratio, 0.0, 1.0)

    def encode(self, points_world: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """points ``(N, 3)`` world frame [m] -> features ``(N, 3)`` float32 (slope_deg, step_m,
        roughness_m) and normal score ``(N,)`` float32 in [0, 1] (>= 0.5 traversable)."""
        geometry = self.geometry(points_world)
        features = torch.as_tensor(geometry, dtype=torch.float32)
        return features, torch.as_tensor(self.score(geometry), dtype=torch.float32)

    def wheel_force(
        self,
        features: torch.Tensor,
        speed_mps: torch.Tensor,
        heading_rad: torch.Tensor,
        wheel: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """features ``(M, 3)``, speed ``(M,)`` [m/s], heading ``(M,)`` [rad] (unused), wheel
        ``(M,)`` int64 (unused: every wheel alike) -> mean ``(M,)``, std ``(M,)`` of the wheel's
        peak vertical force [N] (module docstring)."""
        if features.ndim != 2 or features.shape[1] != self.feature_dim:
            raise ValueError(
                f"features must be (M, {self.feature_dim}), got {tuple(features.shape)}"
            )
        rough = features[:, 2].clamp_min(0.0) / self.max_step_m
        excess = rough * (1.0 + speed_mps.abs().to(features.dtype) / SPEED_REF_MPS)
        mean = self.static_load_n * (1.0 + excess)
        std = self.static_load_n * (excess / 3.0 + 0.05)
        return mean, std


class OwnSMPPIAgent(SMPPIAgent):
    """The ScaTE navigator (:class:`SMPPIAgent`: cost map, Smooth MPPI, the ScaTE cost) on a
    :class:`LocalPlanePredictor` instead of a checkpoint.

    The runner builds it with ``OwnSMPPIAgent.for_vehicle(vehicle, seed=..., **kwargs)``:
    ``radius_m``, ``max_slope_deg`` and ``max_step_m`` go to the predictor, everything else
    (``policy``, ``smppi``, ``costmap``, ``cost``, ``perception_every``, ``seed``) to
    :class:`SMPPIAgent`.
    """

    @classmethod
    def for_vehicle(  # type: ignore[override]
        cls,
        vehicle: VehicleSpec | str,
        policy: str = "scate",
        *,
        radius_m: float = 0.35,
        max_slope_deg: float | None = None,
        max_step_m: float | None = None,
        **kwargs: Any,
    ) -> OwnSMPPIAgent:
        """The navigator for ``vehicle`` (a spec or a shipped name) with its own predictor."""
        spec = load_vehicle(vehicle) if isinstance(vehicle, str) else vehicle
        predictor = LocalPlanePredictor(
            spec, radius_m=radius_m, max_slope_deg=max_slope_deg, max_step_m=max_step_m
        )
        return cls(spec, policy=policy, predictor=predictor, **kwargs)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="own_predictor.py",
        description="Drive one episode with SMPPIAgent(predictor=LocalPlanePredictor(...)).",
    )
    ap.add_argument("--vehicle", default="compact_car", help="vehicle name or TOML path")
    ap.add_argument("--scene", default="scenario_1", help="scene name or TOML path")
    ap.add_argument("--seed", type=int, default=0, help="episode and controller seed")
    ap.add_argument(
        "--max-steps", type=int, default=None, help="stop after this many control steps"
    )
    ap.add_argument("--lidar", default="hdl32", help="LiDAR preset (hdl32, vlp16, tiny)")
    ap.add_argument("--samples", type=int, default=1024, help="SMPPI samples per command")
    ap.add_argument("--horizon", type=int, default=30, help="SMPPI horizon [control steps]")
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run one episode and print its outcome and metrics; 0 on a finished run, 2 on bad input."""
    import gymnasium as gym

    import scate_gym  # noqa: F401 - registers ScaTE-OffRoad-v0
    from scate_gym.episode import run_episode

    args = _parser().parse_args(argv)
    if args.max_steps is not None and args.max_steps < 1:
        print(
            f"own_predictor.py: error: --max-steps must be >= 1, got {args.max_steps}",
            file=sys.stderr,
        )
        return 2
    try:
        spec = load_vehicle(args.vehicle)
        agent = OwnSMPPIAgent.for_vehicle(
            spec,
            seed=args.seed,
            smppi={"num_samples": args.samples, "horizon": args.horizon},
        )
        env = gym.make("ScaTE-OffRoad-v0", vehicle=args.vehicle, scene=args.scene, lidar=args.lidar)
    except (ValueError, FileNotFoundError) as exc:
        print(f"own_predictor.py: error: {exc}", file=sys.stderr)
        return 2
    try:
        metrics = run_episode(env, agent, args.seed, max_steps=args.max_steps)
    finally:
        env.close()
    print(f"vehicle={spec.name} scene={args.scene} seed={args.seed} agent=OwnSMPPIAgent")
    results = metrics.as_dict()
    width = max(len(k) for k in results)
    for key, value in results.items():
        shown = f"{value:.3f}" if isinstance(value, float) else str(value)
        print(f"  {key:<{width}}  {shown}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
