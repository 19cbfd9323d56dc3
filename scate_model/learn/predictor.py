"""``Predictor``: a trained checkpoint applied to point clouds (eval and online cost maps).

``encode(points)`` runs the backbone once over a whole cloud and returns per-point features and
normal scores; ``wheel_force(features, speed, heading, wheel)`` evaluates the cheap per-wheel
regression head for any number of (feature, state) pairs, which is what a sampling controller
needs. The online input (raw LiDAR returns, dense near the sensor) is first thinned to the
training map's voxel size, so the network sees the density it was trained on; every input
point gets the features of its voxel.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from scate_gym.collect.mapping import voxel_downsample
from scate_model.learn.checkpoint import Checkpoint, load_checkpoint
from scate_model.learn.model import ScaTENet
from scate_model.learn.neighbours import collate, levels_for
from scate_model.learn.protocol import TraversabilityPredictor
from scate_model.learn.randlanet import Levels

__all__ = ["PredictionError", "Predictor", "TraversabilityPredictor", "voxel_downsample"]


class PredictionError(ValueError):
    """The model was given a cloud it cannot process, or produced non-finite values."""


class Predictor:
    """Inference with one checkpoint (see the module docstring).

    Attributes:
        vehicle: the vehicle name the checkpoint was trained for.
        method: its classification method.
        feature_dim: d.
        num_wheels: W, in the vehicle spec's wheel order (axle 0 left, axle 0 right, axle 1 ...).
        static_wheel_load_n: the force unit of the regression head [N].
    """

    def __init__(
        self, checkpoint: Checkpoint, *, device: str = "cpu", seed: int = 0, compile: bool = False
    ) -> None:
        """Wrap ``checkpoint`` for inference.

        Args:
            checkpoint: the trained model.
            device: torch device of the network.
            seed: draws the backbone's random sub-sampling (the same cloud gives the same
                output).
            compile: run the backbone through ``torch.compile`` (inductor, dynamic point
                counts). The first cloud then waits for the compile (67-137 s measured on
                two cores under load; torch caches it across processes). The values equal
                the eager ones to float rounding; the speed-up is measured by
                ``benchmarks/perf/model.py --compile``. On CPU it needs a C++ compiler.
        """
        self.checkpoint = checkpoint
        self.config = checkpoint.config
        self.meta = checkpoint.meta
        self.vehicle: str = checkpoint.vehicle
        self.method: str = checkpoint.method
        self.num_wheels: int = int(self.meta["num_wheels"])
        self.feature_dim: int = self.config.model.feature_dim
        self.static_wheel_load_n = float(self.meta["static_wheel_load_n"])
        self.top_speed_mps = float(self.meta["top_speed_mps"])
        self.voxel_m = float(self.meta["voxel_m"])
        self.device = torch.device(device)
        self.seed = seed
        self.net = ScaTENet(self.config.model, self.num_wheels, self.method)
        self.net.load_state_dict(checkpoint.model)
        self.net.to(self.device).eval()
        self.compiled = compile
        self._backbone = (
            torch.compile(self.net.features, dynamic=True) if compile else self.net.features
        )

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        *,
        vehicle: str | None = None,
        method: str | None = None,
        device: str = "cpu",
        compile: bool = False,
    ) -> Predictor:
        """Load ``path`` safely; ``vehicle``/``method`` are checked when given
        (:class:`~scate_model.learn.checkpoint.CheckpointError` names the mismatch)."""
        checkpoint = load_checkpoint(path, vehicle=vehicle, method=method)
        return cls(checkpoint, device=device, compile=compile)

    @property
    def min_points(self) -> int:
        return self.config.model.min_points

    def positive_score_quantile(self, fraction: float) -> float:
        """The normal score below which ``fraction`` (in [0, 1]) of the training positives lie
        (linear between the 1 % levels stored by :mod:`scate_model.learn.calibrate`).

        Raises:
            PredictionError: ``fraction`` outside [0, 1], or a checkpoint without stored
                quantiles (the message gives the command that adds them).
        """
        if not 0.0 <= fraction <= 1.0:
            raise PredictionError(f"fraction must be in [0, 1], got {fraction!r}")
        q = self.meta.get("positive_score_quantiles")
        if q is None:
            raise PredictionError(
                f"this {self.method} checkpoint of {self.vehicle} has no positive score "
                "quantiles; add them with: python -m scate_model.learn.calibrate --data "
                f"data/train/{self.vehicle} CKPT"
            )
        levels = np.linspace(0.0, 1.0, len(q))
        return float(np.interp(fraction, levels, np.asarray(q, dtype=np.float64)))

    @torch.no_grad()
    def features(self, points: np.ndarray) -> torch.Tensor:
        """(N, d) features of a cloud (N, 3) [m] at the training density, in one pass.

        The random sub-sampling is drawn from ``seed``, so the same cloud gives the same
        features.

        Raises:
            PredictionError: fewer points than the network needs, NaN/inf points.
        """
        try:
            levels = levels_for(
                np.asarray(points, dtype=np.float32),
                self.config.model,
                rng=np.random.default_rng(self.seed),
                workers=-1,
            )
        except ValueError as exc:
            raise PredictionError(str(exc)) from exc
        x = self.backbone(collate([levels]).to(self.device))[0]
        if not torch.isfinite(x).all():
            raise PredictionError("the backbone produced non-finite features")
        return x

    @torch.no_grad()
    def backbone(self, levels: Levels) -> torch.Tensor:
        """(B, N, d) features of prepared :class:`~scate_model.learn.randlanet.Levels` (on the
        predictor's device): the network alone, compiled when the predictor was made with
        ``compile=True``."""
        return self._backbone(levels)

    @torch.no_grad()
    def score(self, features: torch.Tensor) -> torch.Tensor:
        """(N,) normal score in [0, 1] (traversable at >= 0.5) of features (N, d)."""
        return self.net.score(features.to(self.device))

    def encode(self, points_world: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Features (N, d) and normal scores (N,) of raw points (N, 3) [m], thinned to the
        training voxel size first (each point gets its voxel's values)."""
        pts = np.asarray(points_world, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise PredictionError(f"points must have shape (N, 3), got {pts.shape}")
        if not np.isfinite(pts).all():
            raise PredictionError("points contain NaN or inf")
        centroids, inverse = voxel_downsample(pts, self.voxel_m)
        x = self.features(centroids - centroids.mean(axis=0))
        s = self.score(x)
        index = torch.from_numpy(inverse).to(self.device)
        return x[index], s[index]

    def _state(self, speed_mps: torch.Tensor, heading_rad: torch.Tensor, dtype) -> torch.Tensor:
        """(M, 3) head input: speed over the top speed, cos and sin of the heading."""
        return torch.stack(
            [speed_mps / self.top_speed_mps, torch.cos(heading_rad), torch.sin(heading_rad)],
            dim=-1,
        ).to(dtype)

    def _per_wheel(self, wheel: torch.Tensor, n_rows: int, dtype, device, regress):
        """Mean and std (M,) [N] filled wheel by wheel: ``regress(rows, w)`` gets a slice
        (wheel-major blocks, the controller's layout) or a boolean mask of the rows of wheel
        ``w``."""
        bad = (wheel < 0) | (wheel >= self.num_wheels)
        if bad.any():
            raise PredictionError(f"wheel indices must be in 0..{self.num_wheels - 1}")
        mean = torch.empty(n_rows, dtype=dtype, device=device)
        std = torch.empty_like(mean)
        counts = torch.bincount(wheel, minlength=self.num_wheels)
        if len(wheel) < 2 or bool((wheel[1:] >= wheel[:-1]).all()):
            # wheel-major blocks: slices, no masked copies
            start = 0
            for w, n in enumerate(counts.tolist()):
                if n:
                    rows = slice(start, start + n)
                    mean[rows], std[rows] = regress(rows, w)
                    start += n
        else:
            for w in range(self.num_wheels):
                if counts[w]:
                    sel = wheel == w
                    mean[sel], std[sel] = regress(sel, w)
        return mean * self.static_wheel_load_n, std * self.static_wheel_load_n

    @torch.no_grad()
    def wheel_force(
        self,
        features: torch.Tensor,
        speed_mps: torch.Tensor,
        heading_rad: torch.Tensor,
        wheel: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and std (M,) of the peak vertical force [N] of wheel ``wheel[i]`` on the point
        with ``features[i]`` (M, d), at speed (M,) [m/s] and heading (M,) [rad] in the cloud's
        frame (the world frame for :meth:`encode`). All on the predictor's device."""
        state = self._state(speed_mps, heading_rad, features.dtype)
        return self._per_wheel(
            wheel,
            len(features),
            features.dtype,
            features.device,
            lambda rows, w: self.net.regress(features[rows], state[rows], w),
        )

    @torch.no_grad()
    def wheel_force_cells(
        self,
        cell_features: torch.Tensor,
        rows: torch.Tensor,
        speed_mps: torch.Tensor,
        heading_rad: torch.Tensor,
        wheel: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`wheel_force` of ``cell_features[rows]`` without gathering them: ``cell_features
        (U, d)`` the distinct features (the map cells the rollouts touch), ``rows (M,)`` int64
        into them, the rest as :meth:`wheel_force`. The head's feature half is computed once per
        cell and wheel (:meth:`~scate_model.learn.model.ScaTENet.regress_cells`), so the cost per
        row does not grow with ``d``."""
        state = self._state(speed_mps, heading_rad, cell_features.dtype)
        return self._per_wheel(
            wheel,
            len(rows),
            cell_features.dtype,
            cell_features.device,
            lambda sel, w: self.net.regress_cells(cell_features, rows[sel], state[sel], w),
        )
