"""Cost-to-go to the goal over the cost map: the SMPPI goal term that sees round obstacles.

A 3 s MPPI horizon cannot see past a wall of non-traversable cells: with the straight-line
distance as its goal term the controller stops in front of it (a local minimum; measured on
``scenario_1``, where the compact car stopped in front of the bumps in 2 of 3 seeds). The goal
term is therefore the shortest-path distance from each cell to the goal over the map's 8-connected
grid (Dijkstra, :func:`scipy.sparse.csgraph.dijkstra`), recomputed after every cost-map update.

- A cell that is known and non-traversable (score below the threshold) is impassable; a cell
  within ``inflate_m`` of one costs ``inflate_weight`` per metre (gaps narrower than the vehicle
  are expensive, not closed); an unseen cell costs ``unknown_weight`` per metre; any other costs
  1 per metre. An edge costs its length times the mean weight of its two cells.
- The goal is a virtual source: joined to the cells within the goal radius when the goal lies
  in the window, else to the window's border cells with their straight-line distance to the
  goal (so the term stays a distance in metres that falls towards the goal).
- Cells that cannot reach the goal (inside an obstacle, or enclosed) are ``inf``; the cost
  charges them the straight-line distance plus :attr:`NavCostConfig.ctg_unreachable_m`.

Shapes: ``(n, n)`` grids in the cost map's layout (row = y, column = x, cell ``(i, j)`` centred
at ``origin + cell * (j, i)``), distances in metres.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

__all__ = ["CostToGo"]

_EPS_M = 1e-9
"""Weight of a zero-length source edge (csgraph drops explicit zeros)."""


class CostToGo:
    """Shortest-path distance to a goal over an ``n x n`` grid of ``cell_size_m`` cells.

    Args:
        n: cells per side.
        cell_size_m: cell side [m].
        inflate_m: radius around impassable cells that costs ``inflate_weight`` [m]; 0: none.
        inflate_weight: per-metre weight of the inflated cells (>= 1).
        unknown_weight: per-metre weight of unseen cells (>= 1; 1 is optimistic exploration).
        open_speckle: remove blocked regions smaller than 2 x 2 cells first (see
            :meth:`weights`).
    """

    def __init__(
        self,
        n: int,
        cell_size_m: float,
        *,
        inflate_m: float = 0.0,
        inflate_weight: float = 4.0,
        unknown_weight: float = 1.0,
        open_speckle: bool = True,
    ) -> None:
        if n < 2:
            raise ValueError(f"n must be >= 2, got {n}")
        for key, value, low in (
            ("cell_size_m", cell_size_m, 0.0),
            ("inflate_m", inflate_m, 0.0),
            ("inflate_weight", inflate_weight, 1.0),
            ("unknown_weight", unknown_weight, 1.0),
        ):
            if not (math.isfinite(value) and value >= low) or (key == "cell_size_m" and value == 0):
                raise ValueError(f"{key} must be a finite number >= {low}, got {value!r}")
        self.n = int(n)
        self.cell_size_m = float(cell_size_m)
        self.inflate_weight = float(inflate_weight)
        self.unknown_weight = float(unknown_weight)
        self.open_speckle = bool(open_speckle)
        r = math.ceil(inflate_m / cell_size_m)
        yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
        self._disk = (xx * xx + yy * yy) * cell_size_m**2 <= inflate_m**2 + 1e-12
        self._inflate = inflate_m > 0 and r > 0
        idx = np.arange(n * n).reshape(n, n)
        u, v, length = [], [], []
        for di, dj, ell in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2)), (1, -1, math.sqrt(2))):
            j0, j1 = max(0, -dj), n - max(0, dj)
            u.append(idx[0 : n - di, j0:j1].ravel())
            v.append(idx[di:n, j0 + dj : j1 + dj].ravel())
            length.append(np.full(u[-1].size, ell * cell_size_m))
        self._u = np.concatenate(u)
        self._v = np.concatenate(v)
        self._length = np.concatenate(length)
        border = np.zeros((n, n), dtype=bool)
        border[0, :] = border[-1, :] = border[:, 0] = border[:, -1] = True
        self._border = np.flatnonzero(border)

    def weights(self, blocked: np.ndarray, known: np.ndarray) -> np.ndarray:
        """Per-cell weight ``(n, n)``: ``inf`` blocked, ``inflate_weight`` near blocked,
        ``unknown_weight`` unseen, 1 otherwise.

        Blocked cells are first opened with a 2 x 2 structuring element: a lone blocked cell
        (a classifier's false alarm on open ground) does not reroute the path, while every
        obstacle of the scenes (0.3 m or more across, seen by several LiDAR points) survives.
        The Uncertainty term still charges every blocked cell."""
        if self.open_speckle and blocked.any():
            blocked = ndimage.binary_opening(blocked, structure=np.ones((2, 2), dtype=bool))
        w = np.where(known, 1.0, self.unknown_weight)
        if self._inflate and blocked.any():
            near = ndimage.binary_dilation(blocked, structure=self._disk)
            w = np.where(near, np.maximum(w, self.inflate_weight), w)
        return np.where(blocked, np.inf, w)

    def compute(
        self,
        blocked: np.ndarray,
        known: np.ndarray,
        origin_m: np.ndarray | tuple[float, float],
        goal_xy_m: np.ndarray | tuple[float, float],
        goal_radius_m: float = 0.0,
    ) -> np.ndarray:
        """Distance to the goal from every cell ``(n, n)`` [m]; ``inf`` where unreachable.

        Args:
            blocked: ``(n, n)`` bool, impassable cells.
            known: ``(n, n)`` bool, seen cells.
            origin_m: world (x, y) of cell ``(0, 0)``'s centre [m].
            goal_xy_m: world goal (x, y) [m].
            goal_radius_m: cells within this of the goal count as reached [m].

        Raises:
            ValueError: grids of another shape, or a non-finite goal or origin.
        """
        n = self.n
        blocked = np.asarray(blocked, dtype=bool)
        known = np.asarray(known, dtype=bool)
        if blocked.shape != (n, n) or known.shape != (n, n):
            raise ValueError(f"blocked and known must be ({n}, {n}), got {blocked.shape}")
        ox, oy = (float(v) for v in origin_m)
        gx, gy = (float(v) for v in goal_xy_m)
        if not all(math.isfinite(v) for v in (ox, oy, gx, gy)):
            raise ValueError("origin_m and goal_xy_m must be finite")
        w = self.weights(blocked, known).ravel()
        edge_w = 0.5 * (w[self._u] + w[self._v]) * self._length
        ok = np.isfinite(edge_w)
        c = self.cell_size_m
        xs = ox + c * np.arange(n)
        ys = oy + c * np.arange(n)
        inside = (
            xs[0] - 0.5 * c <= gx <= xs[-1] + 0.5 * c and ys[0] - 0.5 * c <= gy <= ys[-1] + 0.5 * c
        )
        cx, cy = np.meshgrid(xs, ys)
        euclid = np.hypot(cx - gx, cy - gy).ravel()
        if inside:
            near = np.flatnonzero(euclid <= max(goal_radius_m, 0.75 * c))
            src_cells = near
            src_w = np.maximum(euclid[near] - goal_radius_m, 0.0)
        else:
            src_cells = self._border
            src_w = np.maximum(euclid[src_cells] - goal_radius_m, 0.0)
        keep = np.isfinite(w[src_cells])
        src_cells, src_w = src_cells[keep], src_w[keep] + _EPS_M
        source = n * n
        rows = np.concatenate([self._u[ok], np.full(src_cells.size, source)])
        cols = np.concatenate([self._v[ok], src_cells])
        vals = np.concatenate([edge_w[ok], src_w])
        graph = coo_matrix((vals, (rows, cols)), shape=(n * n + 1, n * n + 1)).tocsr()
        dist = dijkstra(graph, directed=False, indices=source)
        return dist[: n * n].reshape(n, n)
