"""Display colours of the recording: semantic classes and the colour ramps of height, score,
cost and wheel force."""

from __future__ import annotations

import numpy as np

from scate_gym.semantics import SemanticClass

__all__ = [
    "CLASS_COLORS",
    "COST_RAMP",
    "FORCE_RAMP",
    "HEIGHT_RAMP",
    "SCORE_RAMP",
    "Ramp",
    "normalise",
    "ramp",
]

Ramp = tuple[np.ndarray, np.ndarray]
"""A colour ramp: ``(S,)`` increasing positions and ``(S, 3)`` RGB stops."""

CLASS_COLORS: dict[int, tuple[int, int, int]] = {
    SemanticClass.GROUND: (139, 115, 85),
    SemanticClass.TRAIL: (222, 196, 140),
    SemanticClass.ROUGH: (110, 80, 50),
    SemanticClass.BUMP: (230, 140, 40),
    SemanticClass.POTHOLE: (120, 80, 160),
    SemanticClass.SLOPE: (190, 190, 70),
    SemanticClass.TREE: (20, 100, 30),
    SemanticClass.BUSH: (80, 170, 60),
    SemanticClass.PILLAR: (150, 110, 80),
    SemanticClass.ROCK: (128, 128, 128),
}
"""Display colour of each :class:`~scate_gym.semantics.SemanticClass`."""

HEIGHT_RAMP: Ramp = (
    np.linspace(0.0, 1.0, 5),
    np.array([(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)]),
)
"""Normalised height in [0, 1], low purple to high yellow."""
SCORE_RAMP: Ramp = (
    np.array([0.0, 0.5, 1.0]),
    np.array([(215, 48, 39), (254, 224, 139), (26, 152, 80)]),
)
"""Score in [0, 1]: 0 red, 1 green (normal/traversable)."""
COST_RAMP: Ramp = (SCORE_RAMP[0], SCORE_RAMP[1][::-1])
"""Normalised cost in [0, 1]: low green, high red."""
FORCE_RAMP: Ramp = (
    np.array([0.0, 1.0, 1.75, 2.5]),
    np.array([(49, 54, 149), (26, 152, 80), (254, 224, 139), (215, 48, 39)]),
)
"""Wheel vertical force in units of the static wheel load."""


def ramp(values: np.ndarray, scale: Ramp) -> np.ndarray:
    """``(N,)`` values -> ``(N, 3)`` uint8 RGB, linear between the ramp's stops, clamped; NaN
    takes the first stop's colour."""
    positions, stops = scale
    v = np.nan_to_num(np.asarray(values, dtype=np.float64), nan=float(positions[0]))
    rgb = [np.interp(v, positions, stops[:, c].astype(np.float64)) for c in range(3)]
    return np.stack(rgb, axis=-1).round().astype(np.uint8)


def normalise(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``(values - lo) / (hi - lo)``; zeros when ``hi <= lo``."""
    span = hi - lo
    return (values - lo) / span if span > 0 else np.zeros_like(values)
