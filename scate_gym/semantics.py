"""Semantic classes of terrain cells and obstacles.

Classes are carried by every terrain cell, every obstacle and every LiDAR return so that
*evaluation* can score traversability predictions. They are never a training label: the ScaTE
method learns from wheel forces alone.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["NO_HIT", "OBSTACLE_CLASSES", "TRAVERSABLE_CLASSES", "SemanticClass"]


class SemanticClass(IntEnum):
    """Semantic class ids (``int8`` in arrays)."""

    GROUND = 0
    """Rolling base terrain."""
    TRAIL = 1
    """Smoothed driving trail (straight or curved)."""
    ROUGH = 2
    """Randomly patterned rough patch."""
    BUMP = 3
    """Large bump (dome, ridge, mound)."""
    POTHOLE = 4
    """Depression in the ground."""
    SLOPE = 5
    """Inclined ramp or hillside."""
    TREE = 6
    """Tree trunk and crown (non-traversable)."""
    BUSH = 7
    """Bush or shrub (non-traversable)."""
    PILLAR = 8
    """Wooden pillar or post (non-traversable)."""
    ROCK = 9
    """Rock (non-traversable)."""


NO_HIT: int = -1
"""Class id of a LiDAR ray that hit nothing within range."""

TRAVERSABLE_CLASSES: frozenset[int] = frozenset(
    int(c) for c in SemanticClass if c <= SemanticClass.SLOPE
)
"""Terrain classes (height-field cells)."""

OBSTACLE_CLASSES: frozenset[int] = frozenset(
    int(c) for c in SemanticClass if c >= SemanticClass.TREE
)
"""Classes of non-traversable collision bodies."""
