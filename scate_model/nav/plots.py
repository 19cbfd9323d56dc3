"""A PNG of one driven episode: the path over the terrain with the agent's cost map.

``scate-drive --policy ...`` calls :func:`drive_png` after the episode. Matplotlib's object API
with the Agg canvas (no pyplot state, no display needed); the file is written atomically.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from scate_gym.io import atomic_write
from scate_gym.semantics import SemanticClass
from scate_gym.terrain import Terrain

__all__ = ["drive_png"]

_OBSTACLE_COLOURS = {
    int(SemanticClass.TREE): "#1b5e20",
    int(SemanticClass.BUSH): "#7cb342",
    int(SemanticClass.PILLAR): "#6d4c41",
    int(SemanticClass.ROCK): "#616161",
}


def drive_png(
    path: str | Path,
    terrain: Terrain,
    positions_m: np.ndarray | Sequence[Sequence[float]],
    costmap: Mapping[str, Any] | Any | None = None,
    *,
    title: str | None = None,
    bump_mask: np.ndarray | None = None,
    dpi: int = 120,
) -> Path:
    """Write a PNG of the path over the terrain, with the cost map drawn under the path.

    Args:
        path: output file (``.png``); its folder is created.
        terrain: the episode's terrain (heights shaded, obstacles drawn as discs, start, goal).
        positions_m: ``(N, 2 | 3)`` world positions of the vehicle over the episode [m].
        costmap: the agent's cost map: a :class:`~scate_model.nav.costmap.CostMap`, or its
            ``debug()`` mapping (``values (H, W)``, ``origin_m``, ``cell_size_m``; NaN =
            unknown, not drawn); drawn red (score 0, non-traversable) to green (1).
        title: figure title.
        bump_mask: optional ``(N,)`` bool, path samples to mark (e.g. over bump cells).
        dpi: resolution.

    Returns:
        The path written.

    Raises:
        ValueError: ``positions_m`` is not ``(N, 2 | 3)`` or not finite, or ``path`` is not a
            ``.png``.
    """
    out = Path(path)
    if out.suffix.lower() != ".png":
        raise ValueError(f"drive_png writes a .png file, got {str(out)!r}")
    pos = np.asarray(positions_m, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3) or len(pos) == 0:
        raise ValueError(f"positions_m must have shape (N, 2 | 3) with N >= 1, got {pos.shape}")
    if not np.isfinite(pos).all():
        raise ValueError("positions_m must be finite")
    if costmap is not None and not isinstance(costmap, Mapping):
        costmap = costmap.debug()

    x0, x1, y0, y1 = terrain.extent()
    width = 10.0
    height = max(3.0, min(12.0, width * (y1 - y0) / max(x1 - x0, 1e-6)))
    fig = Figure(figsize=(width, height + 0.8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(
        terrain.heights_m,
        origin="lower",
        extent=(x0, x1, y0, y1),
        cmap="gist_earth",
        interpolation="nearest",
    )
    if costmap is not None:
        values = np.asarray(costmap["values"], dtype=np.float64)
        c = float(costmap["cell_size_m"])
        ox, oy = (float(v) for v in costmap["origin_m"])
        h, w = values.shape
        ax.imshow(
            np.ma.masked_invalid(values),
            origin="lower",
            extent=(ox - 0.5 * c, ox + (w - 0.5) * c, oy - 0.5 * c, oy + (h - 0.5) * c),
            cmap=ListedColormap(["#d32f2f", "#fbc02d", "#43a047"]),
            vmin=0.0,
            vmax=1.0,
            alpha=0.45,
            interpolation="nearest",
        )
    for ob in terrain.obstacles:
        colour = _OBSTACLE_COLOURS.get(int(ob.semantic_class), "black")
        ax.add_patch(
            Circle(ob.position_m[:2], ob.footprint_radius_m, color=colour, alpha=0.9, lw=0)
        )
    ax.plot(pos[:, 0], pos[:, 1], color="#0d47a1", lw=2.0, label="path")
    if bump_mask is not None:
        mask = np.asarray(bump_mask, dtype=bool).reshape(-1)
        if mask.shape[0] != len(pos):
            raise ValueError(f"bump_mask has {mask.shape[0]} entries, positions_m has {len(pos)}")
        ax.plot(pos[mask, 0], pos[mask, 1], ".", color="#e65100", ms=4, label="over bumps")
    start, goal = terrain.start, terrain.goal
    ax.plot(start.x_m, start.y_m, "o", color="white", mec="black", ms=8, label="start")
    ax.add_patch(Circle((goal.x_m, goal.y_m), terrain.goal_radius_m, fill=False, ec="white", lw=2))
    ax.plot(goal.x_m, goal.y_m, "*", color="white", mec="black", ms=12, label="goal")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper right", fontsize=8, framealpha=0.7)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
