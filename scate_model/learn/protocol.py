"""The protocol a traversability model implements for the navigation stage.

:class:`~scate_model.learn.predictor.Predictor` (the shipped RandLA-Net checkpoints) implements
it; a model of your own only needs these three attributes and two methods to be driven by the
SMPPI navigator (``docs/bring_your_own_method.md``).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import torch

__all__ = ["TraversabilityPredictor"]


@runtime_checkable
class TraversabilityPredictor(Protocol):
    """What the cost map and the navigation cost need from a traversability model.

    Wheel order (``wheel`` index, ``num_wheels``) is that of
    :class:`scate_gym.vehicle.VehicleSpec`: axle by axle from the front, left wheel before right
    wheel (``[axle0_left, axle0_right, axle1_left, axle1_right, ...]``; the 6x6 has 6).
    """

    vehicle: str
    """Name of the vehicle the model was trained for (e.g. ``"suv"``)."""
    feature_dim: int
    """d, the size of a point feature."""
    num_wheels: int
    """W, the vehicle's wheel count, in :class:`VehicleSpec` wheel order."""

    def encode(self, points_world: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """points (N, 3) float32 world frame [m] -> features (N, d) float32, normal score (N,)
        float32 in [0, 1] (>= 0.5 traversable)."""
        ...

    def wheel_force(
        self,
        features: torch.Tensor,
        speed_mps: torch.Tensor,
        heading_rad: torch.Tensor,
        wheel: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """features (M, d), speed (M,) [m/s], heading (M,) world-frame yaw [rad], wheel (M,)
        int64 index -> mean (M,), std (M,) of that wheel's peak vertical force [N].

        A predictor may also offer ``wheel_force_cells(cell_features (U, d), rows (M,),
        speed, heading, wheel)``, the same as ``wheel_force(cell_features[rows], ...)`` but
        free to share work between rows of one cell (the learned predictor computes its first
        layer's feature half once per cell); :class:`~scate_model.nav.costs.ForceStability` uses
        it when present."""
        ...
