"""The 2.5D ego-local cost map: LiDAR scans through a traversability predictor into a grid.

**Predictor protocol.** Anything with the attributes and methods of
:class:`TraversabilityPredictor` feeds the map: the learned ScaTE model
(``scate_model.learn.predictor.Predictor``), the ground-truth oracle and the geometric baseline of
:mod:`scate_model.nav.agents`, and the fakes of the tests and benchmarks.

**Grid.** A square window of ``size_m`` with ``cell_size_m`` cells, axis-aligned with the world
frame. Arrays are ``(n, n)`` indexed ``[row, col]``, row ``i`` along world +y, column ``j``
along world +x; ``origin_m`` is the world (x, y) of the centre of cell ``[0, 0]`` (the layout
:mod:`scate_gym.recording` draws). When the vehicle moves more than ``recentre_m`` from the
window's centre, the window scrolls by a whole number of cells: cells that stay inside keep what
was seen, cells that leave are forgotten, cells that enter are unseen.

**Layers** (raw, per cell, from the latest scan that hit the cell; earlier scans are kept where
the latest did not look):

- ``seen`` ``(n, n)`` bool; ``count`` points in the cell;
- ``height_mean_m``, ``height_min_m``, ``height_max_m``, ``height_std_m`` world z [m];
- ``score`` normal score in [0, 1] (>= ``traversable_threshold`` traversable): mean (or min,
  ``score_reduce``) of the points' scores; with ``score_fusion = "mean"`` a running mean over
  scans instead (``score_weight`` holds the points behind it);
- ``features`` ``(n, n, d)`` mean of the points' features, the cache over which a controller
  evaluates the predictor's ``wheel_force`` head for any state.

**Query layers** (what :meth:`CostMap.lookup` reads), rebuilt after every update: unseen cells
within ``fill_radius_cells`` of seen ones take the masked mean height and features and the
lowest score of their seen neighbours (a LiDAR's rings leave gaps a wheel would not notice);
with ``min_obstacle_cells = k > 1``, non-traversable cells outside any ``k x k``
non-traversable block are raised to the threshold (lone false alarms); then every score is
lowered to the lowest score within ``inflate_m`` (non-traversable cells grow by about the gap
between a wheel and the body's side). ``known`` marks cells that are seen or
filled. Queries outside the window or on unknown cells return ``known = False``, score 0,
height 0 and zero features: never NaN. Non-finite predictor outputs count as score 0 with zero
features (a defined, non-traversable cell), and are counted in ``num_nonfinite``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, ClassVar, Literal, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage

from scate_gym.config import (
    Bound,
    at_least,
    between,
    check_bounds,
    from_dict,
    non_negative,
    positive,
)
from scate_model.learn.protocol import TraversabilityPredictor

__all__ = ["CostMap", "CostMapConfig", "MapLookup"]


@dataclass(frozen=True)
class CostMapConfig:
    """Grid geometry and fusion parameters."""

    size_m: float = 64.0
    """Side of the square window [m]."""
    cell_size_m: float = 0.25
    """Cell side [m]."""
    recentre_m: float = 8.0
    """Scroll when the vehicle is farther than this from the window centre, per axis [m]."""
    fill_radius_cells: int = 1
    """Unseen cells within this many cells (Chebyshev) of seen ones are filled; 0: never."""
    inflate_m: float = 0.25
    """Radius over which low scores spread in the query layers [m]; 0: none."""
    traversable_threshold: float = 0.5
    """A score at or above this is traversable."""
    score_reduce: Literal["mean", "min"] = "mean"
    """How the points' scores in one cell combine."""
    score_fusion: Literal["latest", "mean"] = "latest"
    """How a cell's score combines over scans: ``latest`` replaces it with the newest scan's;
    ``mean`` keeps a running mean over every point the cell has received, each scan weighted
    by its point count and the past capped at ``fusion_max_points`` (so that a cell still
    follows new evidence). Heights always come from the newest scan."""
    fusion_max_points: int = 64
    """Cap of the past's weight in ``mean`` fusion [points]."""
    min_obstacle_cells: int = 1
    """Non-traversable cells that do not belong to a ``k x k`` block of non-traversable cells
    (a morphological opening, ``k = min_obstacle_cells``) are read as traversable (their score
    raised to ``traversable_threshold``) in the query layers, before inflation: lone false
    alarms of a learned classifier, smaller than any obstacle the vehicle must avoid at 0.25 m
    cells (a 0.5 m trunk spans 2 x 2). 1: off."""

    BOUNDS: ClassVar[dict[str, Bound]] = {
        "size_m": positive(),
        "cell_size_m": positive(),
        "recentre_m": positive(),
        "fill_radius_cells": non_negative(),
        "inflate_m": non_negative(),
        "traversable_threshold": between(0.0, 1.0, lo_open=True),
        "fusion_max_points": at_least(1),
        "min_obstacle_cells": at_least(1),
    }
    """Accepted values of each numeric field (:func:`scate_gym.config.check_bounds`)."""

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)
        if self.size_m < 4 * self.cell_size_m:
            raise ValueError(f"size_m ({self.size_m}) must hold at least 4 cells")
        if self.score_reduce not in ("mean", "min"):
            raise ValueError(f"score_reduce must be 'mean' or 'min', got {self.score_reduce!r}")
        if self.score_fusion not in ("latest", "mean"):
            raise ValueError(f"score_fusion must be 'latest' or 'mean', got {self.score_fusion!r}")

    @property
    def cells(self) -> int:
        """n, cells per side."""
        return round(self.size_m / self.cell_size_m)


class MapLookup(NamedTuple):
    """Query-layer values at world positions of shape ``S``; never NaN."""

    index: torch.Tensor
    """S int64 flat cell index (row * n + col), 0 where outside (use ``inside``)."""
    inside: torch.Tensor
    """S bool: inside the window."""
    known: torch.Tensor
    """S bool: inside and seen or filled."""
    score: torch.Tensor
    """S float normal score in [0, 1]; 0 where not known."""
    height_m: torch.Tensor
    """S float mean height [m]; 0 where not known."""


class CostMap:
    """2.5D ego-local grid (see the module docstring).

    Args:
        config: a :class:`CostMapConfig` or a mapping of its fields.
        feature_dim: d, size of the cached per-cell features (0: no features).
        dtype: float dtype of the layers.
    """

    def __init__(
        self,
        config: CostMapConfig | dict | None = None,
        feature_dim: int = 0,
        *,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        if isinstance(config, dict):
            config = from_dict(CostMapConfig, config, where="CostMapConfig")
        self.config = config or CostMapConfig()
        if feature_dim < 0:
            raise ValueError(f"feature_dim must be >= 0, got {feature_dim}")
        self.feature_dim = int(feature_dim)
        self.dtype = dtype
        self.n = self.config.cells
        self.cell_size_m = self.config.cell_size_m
        self.num_nonfinite = 0
        """Predictor outputs (points) that were not finite, since the last reset."""
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, centre_xy: tuple[float, float] | np.ndarray = (0.0, 0.0)) -> None:
        """Forget everything; centre the window on world ``centre_xy`` [m]."""
        n, d, dt = self.n, self.feature_dim, self.dtype
        self.origin_m = self._origin_for(centre_xy)
        self.seen = torch.zeros(n, n, dtype=torch.bool)
        self.count = torch.zeros(n, n, dtype=torch.int64)
        self.height_mean_m = torch.zeros(n, n, dtype=dt)
        self.height_min_m = torch.zeros(n, n, dtype=dt)
        self.height_max_m = torch.zeros(n, n, dtype=dt)
        self.height_std_m = torch.zeros(n, n, dtype=dt)
        self.score = torch.zeros(n, n, dtype=dt)
        self.score_weight = torch.zeros(n, n, dtype=dt)
        """(n, n) points behind each fused score (``score_fusion = "mean"``)."""
        self.features = torch.zeros(n, n, d, dtype=dt)
        self.num_nonfinite = 0
        self.refresh()

    def _origin_for(self, centre_xy: Any) -> np.ndarray:
        cx, cy = (float(v) for v in np.asarray(centre_xy, dtype=np.float64).reshape(2))
        if not (math.isfinite(cx) and math.isfinite(cy)):
            raise ValueError(f"map centre must be finite, got {(cx, cy)}")
        c, half = self.cell_size_m, 0.5 * (self.n - 1) * self.cell_size_m
        return np.array([round((cx - half) / c) * c, round((cy - half) / c) * c])

    @property
    def centre_m(self) -> np.ndarray:
        """(2,) world (x, y) of the window centre [m]."""
        return self.origin_m + 0.5 * (self.n - 1) * self.cell_size_m

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the window's outer cell edges [m]."""
        c = self.cell_size_m
        x0, y0 = self.origin_m - 0.5 * c
        return (x0, x0 + self.n * c, y0, y0 + self.n * c)

    def recentre(self, xy: tuple[float, float] | np.ndarray) -> bool:
        """Scroll the window if world ``xy`` [m] is more than ``recentre_m`` from its centre;
        returns whether it scrolled. Cells that stay inside keep their content."""
        xy = np.asarray(xy, dtype=np.float64).reshape(2)
        if not np.isfinite(xy).all():
            raise ValueError(f"vehicle position must be finite, got {xy.tolist()}")
        if np.all(np.abs(xy - self.centre_m) <= self.config.recentre_m):
            return False
        new_origin = self._origin_for(xy)
        shift = np.rint((new_origin - self.origin_m) / self.cell_size_m).astype(np.int64)
        dx, dy = int(shift[0]), int(shift[1])
        self.origin_m = new_origin
        for name, fill in (
            ("seen", False),
            ("count", 0),
            ("height_mean_m", 0.0),
            ("height_min_m", 0.0),
            ("height_max_m", 0.0),
            ("height_std_m", 0.0),
            ("score", 0.0),
            ("score_weight", 0.0),
            ("features", 0.0),
        ):
            setattr(self, name, _shifted(getattr(self, name), dy, dx, fill))
        self.refresh()
        return True

    # ------------------------------------------------------------------ updates
    def integrate(
        self,
        predictor: TraversabilityPredictor,
        points_world: np.ndarray,
        mask: np.ndarray | None = None,
        vehicle_xy: tuple[float, float] | np.ndarray | None = None,
    ) -> int:
        """Recentre on ``vehicle_xy`` (if given), run ``predictor.encode`` on the valid points
        ``(N, 3)`` world frame [m] (rows where ``mask`` is set, all by default) that fall
        inside the window, and insert them. Returns the number of cells updated.

        Raises:
            ValueError: ``points_world`` is not ``(N, 3)``, or the predictor's output has the
                wrong shape or feature size.
        """
        if vehicle_xy is not None:
            self.recentre(vehicle_xy)
        pts = self._valid_points(points_world, mask)
        if len(pts) == 0:
            return 0
        features, scores = predictor.encode(pts)
        features = torch.as_tensor(features, dtype=self.dtype)
        scores = torch.as_tensor(scores, dtype=self.dtype)
        if scores.shape != (len(pts),) or features.shape != (len(pts), self.feature_dim):
            raise ValueError(
                f"predictor.encode returned features {tuple(features.shape)} and scores "
                f"{tuple(scores.shape)} for {len(pts)} points; expected ({len(pts)}, "
                f"{self.feature_dim}) and ({len(pts)},)"
            )
        return self.insert(pts, features, scores)

    def _valid_points(self, points_world: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
        pts = np.asarray(points_world, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points_world must have shape (N, 3), got {pts.shape}")
        keep = np.isfinite(pts).all(axis=1)
        if mask is not None:
            m = np.asarray(mask).reshape(-1)
            if m.shape[0] != pts.shape[0]:
                raise ValueError(f"mask has {m.shape[0]} rows, points_world has {pts.shape[0]}")
            keep &= m.astype(bool)
        x0, x1, y0, y1 = self.extent_m
        keep &= (pts[:, 0] >= x0) & (pts[:, 0] < x1) & (pts[:, 1] >= y0) & (pts[:, 1] < y1)
        return np.ascontiguousarray(pts[keep])

    def insert(
        self,
        points_world: np.ndarray | torch.Tensor,
        features: torch.Tensor | None,
        scores: torch.Tensor,
    ) -> int:
        """Write per-point ``features (N, d)`` and ``scores (N,)`` of world ``points (N, 3)``
        [m] into their cells (points outside the window are dropped; each cell hit replaces
        what it held). Returns the number of cells updated."""
        pts = torch.as_tensor(np.asarray(points_world, dtype=np.float32)).to(self.dtype)
        scores = torch.as_tensor(scores, dtype=self.dtype).reshape(-1)
        if features is None:
            features = torch.zeros(len(pts), self.feature_dim, dtype=self.dtype)
        features = torch.as_tensor(features, dtype=self.dtype)
        bad = ~torch.isfinite(scores)
        if self.feature_dim:
            bad |= ~torch.isfinite(features).all(dim=1)
        if bool(bad.any()):
            self.num_nonfinite += int(bad.sum())
            scores = torch.where(bad, torch.zeros_like(scores), scores)
            features = torch.where(bad[:, None], torch.zeros_like(features), features)
        scores = scores.clamp(0.0, 1.0)
        finite = torch.isfinite(pts).all(dim=1)
        index, inside = self._flat_index(pts[:, :2])
        keep = inside & finite
        if not bool(keep.any()):
            return 0
        index, z = index[keep], pts[keep, 2]
        scores, features = scores[keep], features[keep]
        cells, inv = torch.unique(index, return_inverse=True)
        m = len(cells)
        count = torch.bincount(inv, minlength=m)
        cnt = count.to(self.dtype)
        z_sum = torch.zeros(m, dtype=self.dtype).index_add_(0, inv, z)
        z_sq = torch.zeros(m, dtype=self.dtype).index_add_(0, inv, z * z)
        z_mean = z_sum / cnt
        z_std = (z_sq / cnt - z_mean.square()).clamp_min(0.0).sqrt()
        z_min = torch.full((m,), math.inf, dtype=self.dtype).scatter_reduce_(0, inv, z, "amin")
        z_max = torch.full((m,), -math.inf, dtype=self.dtype).scatter_reduce_(0, inv, z, "amax")
        if self.config.score_reduce == "min":
            s = torch.ones(m, dtype=self.dtype).scatter_reduce_(0, inv, scores, "amin")
        else:
            s = torch.zeros(m, dtype=self.dtype).index_add_(0, inv, scores) / cnt
        flat = self._flat_layers()
        flat["seen"][cells] = True
        flat["count"][cells] = count
        flat["height_mean_m"][cells] = z_mean
        flat["height_min_m"][cells] = z_min
        flat["height_max_m"][cells] = z_max
        flat["height_std_m"][cells] = z_std
        if self.config.score_fusion == "mean":
            past = flat["score_weight"][cells].clamp_max(float(self.config.fusion_max_points))
            s = (flat["score"][cells] * past + s * cnt) / (past + cnt)
            flat["score_weight"][cells] = past + cnt
        flat["score"][cells] = s
        if self.feature_dim:
            f = torch.zeros(m, self.feature_dim, dtype=self.dtype).index_add_(0, inv, features)
            flat["features"][cells] = f / cnt[:, None]
        self.refresh()
        return m

    def set_score(self, score: torch.Tensor) -> None:
        """Replace the raw score layer ``(n, n)`` (for scores computed from the height layers,
        as the geometric baseline does) and rebuild the query layers."""
        score = torch.as_tensor(score, dtype=self.dtype)
        if score.shape != (self.n, self.n):
            raise ValueError(f"score must have shape {(self.n, self.n)}, got {tuple(score.shape)}")
        self.score = torch.nan_to_num(score, nan=0.0).clamp(0.0, 1.0)
        self.refresh()

    def _flat_layers(self) -> dict[str, torch.Tensor]:
        n2 = self.n * self.n
        return {
            "seen": self.seen.view(n2),
            "count": self.count.view(n2),
            "height_mean_m": self.height_mean_m.view(n2),
            "height_min_m": self.height_min_m.view(n2),
            "height_max_m": self.height_max_m.view(n2),
            "height_std_m": self.height_std_m.view(n2),
            "score": self.score.view(n2),
            "score_weight": self.score_weight.view(n2),
            "features": self.features.view(n2, self.feature_dim),
        }

    def set_threshold(self, threshold: float) -> None:
        """Use ``threshold`` as ``traversable_threshold`` from now on (the query layers are
        rebuilt; a recovering navigator relaxes it, see :mod:`scate_model.nav.recovery`).

        Raises:
            ValueError: ``threshold`` outside (0, 1].
        """
        if float(threshold) == self.config.traversable_threshold:
            return
        self.config = replace(self.config, traversable_threshold=float(threshold))
        self.refresh()

    # ------------------------------------------------------------------ query layers
    def refresh(self) -> None:
        """Rebuild the query layers (fill, inflate) from the raw layers."""
        cfg, n, d = self.config, self.n, self.feature_dim
        seen = self.seen.to(self.dtype)[None, None]
        height = self.height_mean_m[None, None] * seen
        score = torch.where(self.seen, self.score, torch.ones_like(self.score))[None, None]
        feats = (self.features.permute(2, 0, 1) * seen[0])[None] if d else None
        known = self.seen.clone()
        r = cfg.fill_radius_cells
        if r > 0:
            k = 2 * r + 1
            weight = F.avg_pool2d(seen, k, stride=1, padding=r, count_include_pad=True)
            filled = (weight[0, 0] > 0) & ~self.seen
            safe = weight.clamp_min(1e-12)
            h_fill = F.avg_pool2d(height, k, stride=1, padding=r) / safe
            s_fill = -F.max_pool2d(-score, k, stride=1, padding=r)
            height = torch.where(filled, h_fill[0, 0], height[0, 0])[None, None]
            score = torch.where(filled, s_fill[0, 0], score[0, 0])[None, None]
            if feats is not None:
                f_fill = F.avg_pool2d(feats, k, stride=1, padding=r) / safe
                feats = torch.where(filled[None, None], f_fill, feats)
            known = self.seen | filled
        k = cfg.min_obstacle_cells
        if k > 1:
            thr = cfg.traversable_threshold
            blocked = (score[0, 0] < thr).numpy()
            kept = ndimage.binary_opening(blocked, structure=np.ones((k, k), dtype=bool))
            lone = torch.from_numpy(blocked & ~kept)
            score = torch.where(lone, score[0, 0].clamp_min(thr), score[0, 0])[None, None]
        ri = math.ceil(cfg.inflate_m / self.cell_size_m - 1e-9) if cfg.inflate_m > 0 else 0
        if ri > 0:
            score = -F.max_pool2d(-score, 2 * ri + 1, stride=1, padding=ri)
        known_f = known
        self.known = known_f
        """(n, n) bool: seen or filled."""
        self.q_score = torch.where(known_f, score[0, 0], torch.zeros(n, n, dtype=self.dtype))
        """(n, n) query score; 0 where not known."""
        self.q_height_m = torch.where(known_f, height[0, 0], torch.zeros(n, n, dtype=self.dtype))
        """(n, n) query mean height [m]; 0 where not known."""
        if feats is not None:
            q = feats[0].permute(1, 2, 0) * known_f[..., None]
            self.q_features = q.reshape(n * n, d).contiguous()
        else:
            self.q_features = torch.zeros(n * n, 0, dtype=self.dtype)
        """(n * n, d) query features by flat cell index; 0 where not known."""
        # One gather per query: rows (known, score, height) by flat index, plus a last row of
        # zeros that every outside position reads.
        stacked = torch.stack([known_f.to(self.dtype), self.q_score, self.q_height_m], dim=-1)
        self._q_stack = torch.cat([stacked.reshape(n * n, 3), torch.zeros(1, 3, dtype=self.dtype)])

    # ------------------------------------------------------------------ queries
    def _flat_index(self, xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat cell index (0 where outside) and inside mask of world ``xy (..., 2)``; NaN and
        infinite positions are outside (their comparisons are false)."""
        c, n = self.cell_size_m, self.n
        col = torch.floor((xy[..., 0] - float(self.origin_m[0])) * (1.0 / c) + 0.5)
        row = torch.floor((xy[..., 1] - float(self.origin_m[1])) * (1.0 / c) + 0.5)
        inside = (col >= 0) & (col < n) & (row >= 0) & (row < n)
        flat = torch.where(inside, row * n + col, torch.zeros((), dtype=col.dtype))
        return flat.to(torch.int64), inside

    def flat_index(self, xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat cell index (row * n + col) and inside-the-window mask of world ``xy (..., 2)``."""
        return self._flat_index(torch.as_tensor(xy, dtype=self.dtype))

    def lookup(self, xy: torch.Tensor) -> MapLookup:
        """Query layers at world ``xy (..., 2)`` [m] (any leading shape ``S``; non-finite
        positions count as outside)."""
        xy = torch.as_tensor(xy, dtype=self.dtype)
        if xy.shape[-1] != 2:
            raise ValueError(f"xy must have shape (..., 2), got {tuple(xy.shape)}")
        index, inside = self._flat_index(xy)
        rows = torch.where(inside, index, torch.full_like(index, self.n * self.n))
        values = self._q_stack.index_select(0, rows.reshape(-1)).reshape(*index.shape, 3)
        known = values[..., 0] > 0.5
        return MapLookup(index, inside, known, values[..., 1], values[..., 2])

    def features_at(self, index: torch.Tensor) -> torch.Tensor:
        """Query features ``(M, d)`` of flat cell indices ``(M,)`` (from :meth:`lookup`)."""
        return self.q_features.index_select(0, index.reshape(-1))

    def distinct_cells(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The distinct flat cell indices ``cells (U,)`` (ascending) among ``index (M,)`` and
        each entry's position in them, ``rows (M,)``: ``cells[rows] == index``. A mask over the
        grid rather than a sort, so it costs O(M + n^2)."""
        flat = index.reshape(-1)
        used = torch.zeros(self.n * self.n, dtype=torch.bool)
        used[flat] = True
        cells = used.nonzero().squeeze(1)
        position = torch.empty(self.n * self.n, dtype=torch.int64)
        position[cells] = torch.arange(len(cells))
        return cells, position.index_select(0, flat)

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """World x, y of every cell centre, each ``(n, n)`` [m]."""
        c = self.cell_size_m
        xs = self.origin_m[0] + c * np.arange(self.n)
        ys = self.origin_m[1] + c * np.arange(self.n)
        return np.meshgrid(xs, ys)

    def debug(self, values: torch.Tensor | None = None) -> dict[str, Any]:
        """The recorder's ``costmap`` entry: ``values`` ``(n, n)`` (default: the query score)
        with NaN where not known, ``origin_m``, ``cell_size_m``, ``range``."""
        v = self.q_score if values is None else torch.as_tensor(values, dtype=self.dtype)
        arr = np.where(self.known.numpy(), v.numpy().astype(np.float32), np.nan)
        out: dict[str, Any] = {
            "values": arr,
            "origin_m": self.origin_m.copy(),
            "cell_size_m": float(self.cell_size_m),
        }
        if values is None:
            out["range"] = (0.0, 1.0)
        return out


def _shifted(t: torch.Tensor, dy: int, dx: int, fill: Any) -> torch.Tensor:
    """``out[i, j] = t[i + dy, j + dx]`` where that is inside, else ``fill`` (first two dims)."""
    out = torch.full_like(t, fill)
    n0, n1 = t.shape[0], t.shape[1]
    if abs(dy) >= n0 or abs(dx) >= n1:
        return out
    src_r = slice(max(dy, 0), n0 + min(dy, 0))
    dst_r = slice(max(-dy, 0), n0 + min(-dy, 0))
    src_c = slice(max(dx, 0), n1 + min(dx, 0))
    dst_c = slice(max(-dx, 0), n1 + min(-dx, 0))
    out[dst_r, dst_c] = t[src_r, src_c]
    return out
