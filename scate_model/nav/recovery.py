"""Recovery of a map navigator that stands still: what a field robot does when every route in
its map is blocked or it makes no progress.

A :class:`Recovery` watches the distance to the goal each control step. It **triggers** when

- the distance has not dropped by ``stall_progress_m`` within ``stall_window_s`` and the
  vehicle is slower than ``stall_speed_mps`` (it stands before a stretch its map calls
  non-traversable, or is pinned; a detour at speed is not a stall), or
- the cost-to-go finds no path from the vehicle to the goal (every route in the map is blocked)
  for ``blocked_for_s`` (only the ``cost_to_go`` goal mode has a cost-to-go).

On each trigger, in this order:

1. **relax** (from the ``relax_after``-th trigger without progress on): the map's
   ``traversable_threshold`` drops one level, the levels being the agent's own (a learned map:
   the score that ``relax_shares`` of the vehicle's training contacts reach, its
   ``positive_score_quantile``), never below ``relax_floor``; restored to the agent's base
   threshold once the vehicle has gained ``restore_progress_m`` on the goal since the last
   relaxation.
2. **back off**: reverse straight at ``backoff_throttle`` until ``backoff_m`` from where it
   began or ``backoff_max_s`` passed, the map updated meanwhile (re-observe); skipped where
   the map says the cells behind are non-traversable.
3. **widen** the search for ``widen_steps`` control steps after the back-off:
   ``widen_samples`` times the samples and ``widen_noise`` times the noise of the controller.

Each behaviour has its switch (``relax``, ``backoff``, ``widen``; ``enabled = False`` turns
recovery off); :attr:`Recovery.counts` says how often each happened (``stalls``, ``blocked``,
``backoffs``, ``backoff_steps``, ``widened``, ``relaxed``, ``restored``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from scate_gym.config import Bound, at_least, between, check_bounds, positive

__all__ = ["RECOVERY_COUNTS", "Recovery", "RecoveryConfig"]

RECOVERY_COUNTS = (
    "stalls",
    "blocked",
    "backoffs",
    "backoff_steps",
    "widened",
    "relaxed",
    "restored",
)
"""The keys of :attr:`Recovery.counts`: triggers by no progress and by no path, back-offs begun
and control steps spent reversing, widened searches, threshold relaxations and restorations."""


@dataclass(frozen=True)
class RecoveryConfig:
    """Triggers and limits of the recovery behaviours (module docstring)."""

    enabled: bool = True
    """Off: the agent never leaves its planner's command."""
    stall_window_s: float = 4.0
    """No progress for this long triggers recovery [s]."""
    stall_progress_m: float = 0.5
    """Progress: the distance to the goal dropped by at least this [m]."""
    stall_speed_mps: float = 0.5
    """A stall needs the vehicle slower than this [m/s] (below the env's ``stuck`` speed
    and time, 0.2 m/s for 5 s, the stall window is shorter)."""
    blocked_for_s: float = 1.0
    """No path in the cost-to-go for this long triggers recovery [s]."""
    backoff: bool = True
    backoff_m: float = 2.0
    """Reverse this far [m]."""
    backoff_max_s: float = 4.0
    """Give up reversing after this long [s]."""
    backoff_throttle: float = -0.6
    """Throttle while reversing (negative: reverse) [-1, 0)."""
    backoff_check_m: float = 1.0
    """The straight reverse path is checked this far beyond ``backoff_m`` [m]."""
    widen: bool = True
    widen_steps: int = 20
    """Control steps the search stays widened."""
    widen_samples: float = 2.0
    """Factor on the controller's number of samples while widened."""
    widen_noise: float = 2.0
    """Factor on the controller's derivative noise while widened."""
    relax: bool = True
    relax_after: int = 2
    """The first relaxation comes with this trigger without progress (1: the first)."""
    relax_shares: tuple[float, ...] = (0.995, 0.999)
    """Contact shares of the successive relaxed levels of a learned map (each above the agent's
    calibrated ``contact_share``)."""
    relax_limit_factors: tuple[float, ...] = (1.1, 1.2)
    """The geometric map's levels: its slope, step and roughness limits times these."""
    relax_floor: float = 0.05
    """The threshold never drops below this score."""
    restore_progress_m: float = 5.0
    """Progress since the last relaxation that restores the base threshold [m]."""

    BOUNDS: ClassVar[dict[str, Bound]] = {
        "stall_window_s": positive(),
        "stall_progress_m": positive(),
        "stall_speed_mps": positive(),
        "blocked_for_s": positive(),
        "backoff_m": positive(),
        "backoff_max_s": positive(),
        "backoff_throttle": between(-1.0, 0.0, hi_open=True),
        "backoff_check_m": at_least(0),
        "widen_steps": at_least(1),
        "widen_samples": at_least(1),
        "widen_noise": at_least(1),
        "relax_after": at_least(1),
        "relax_shares": between(0.0, 1.0, lo_open=True, hi_open=True),
        "relax_limit_factors": Bound(1.0, lo_open=True),
        "relax_floor": between(0.0, 1.0, lo_open=True, hi_open=True),
        "restore_progress_m": positive(),
    }
    """Accepted values of each numeric field (:func:`scate_gym.config.check_bounds`)."""

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)
        for name in ("relax_shares", "relax_limit_factors"):
            levels = list(getattr(self, name))
            if levels != sorted(set(levels)):
                raise ValueError(
                    f"{name} must increase strictly (each level looser), got {tuple(levels)}"
                )


class Recovery:
    """The recovery state machine of one agent (module docstring).

    The agent calls :meth:`update` once per control step, before planning, and acts on its
    answer; the callbacks change the agent's map and controller.

    Args:
        config: a :class:`RecoveryConfig`.
        control_period_s: the agent's control step [s].
        levels: the relaxed thresholds, loosest last, each below the base one; ``[]``: no
            relaxation (e.g. a ground-truth map).
        set_threshold: ``(threshold) -> None``, applies a map threshold.
        base_threshold: the agent's own threshold, restored after a relaxation.
        set_search: ``(samples_factor, noise_factor) -> None``, widens (or, with 1, 1,
            restores) the controller's search.
    """

    def __init__(
        self,
        config: RecoveryConfig,
        control_period_s: float,
        *,
        levels: list[float],
        set_threshold: Callable[[float], None],
        base_threshold: float,
        set_search: Callable[[float, float], None],
    ) -> None:
        self.config = config
        self.dt = float(control_period_s)
        self.levels = [max(float(t), config.relax_floor) for t in levels if t < base_threshold]
        self.levels = sorted(set(self.levels), reverse=True)
        self.base_threshold = float(base_threshold)
        self._set_threshold = set_threshold
        self._set_search = set_search
        self.counts: dict[str, int] = dict.fromkeys(RECOVERY_COUNTS, 0)
        """How often each behaviour happened since :meth:`reset` (:data:`RECOVERY_COUNTS`)."""
        self.reset()

    def reset(self) -> None:
        """A new episode: counts to zero, base threshold, normal search."""
        self.counts = dict.fromkeys(RECOVERY_COUNTS, 0)
        self.level = 0
        """Relaxation level (0: the base threshold)."""
        self.mode = "drive"
        """``drive`` or ``backoff``."""
        self._t = 0
        self._anchor: float | None = None
        self._last_progress = 0
        self._blocked_since: int | None = None
        self._triggers = 0
        self._relax_anchor: float | None = None
        self._backoff_from: np.ndarray | None = None
        self._backoff_start = 0
        self._widen_left = 0
        self._widened = False
        self._apply_search(False)
        if self.levels:
            self._set_threshold(self.base_threshold)

    @property
    def threshold(self) -> float:
        """The map threshold now in force."""
        return self.base_threshold if self.level == 0 else self.levels[self.level - 1]

    def _apply_search(self, wide: bool) -> None:
        if wide != self._widened:
            cfg = self.config
            self._set_search(*((cfg.widen_samples, cfg.widen_noise) if wide else (1.0, 1.0)))
            self._widened = wide

    def update(
        self,
        xy: np.ndarray,
        goal_distance_m: float,
        no_path: bool,
        rear_clear: Callable[[float], bool],
        speed_mps: float = 0.0,
    ) -> bool:
        """One control step: the vehicle at ``xy`` (2,) [m], ``goal_distance_m`` from the goal,
        at ``speed_mps``, ``no_path`` where the cost-to-go finds no route;
        ``rear_clear(distance_m)`` says
        whether the straight reverse path of that length is free in the map. Returns
        ``True`` when the agent must reverse (``backoff_throttle``, steer 0) this step instead
        of following its plan."""
        cfg = self.config
        self._t += 1
        if not cfg.enabled or not math.isfinite(goal_distance_m):
            return False
        if self._anchor is None or self._anchor - goal_distance_m >= cfg.stall_progress_m:
            self._anchor = goal_distance_m
            self._last_progress = self._t
            self._triggers = 0
        if (
            self.level > 0
            and self._relax_anchor is not None
            and self._relax_anchor - goal_distance_m >= cfg.restore_progress_m
        ):
            self.level = 0
            self._set_threshold(self.base_threshold)
            self.counts["restored"] += 1
        if self.mode == "backoff":
            assert self._backoff_from is not None
            moved = float(np.linalg.norm(np.asarray(xy) - self._backoff_from))
            elapsed = (self._t - self._backoff_start) * self.dt
            if moved < cfg.backoff_m and elapsed < cfg.backoff_max_s:
                self.counts["backoff_steps"] += 1
                return True
            self.mode = "drive"
            self._last_progress = self._t  # a fresh window after the manoeuvre
            self._start_widen()
        if self._widen_left > 0:
            self._widen_left -= 1
            if self._widen_left == 0:
                self._apply_search(False)
        self._blocked_since = (self._blocked_since or self._t) if no_path else None
        stalled = (self._t - self._last_progress) * self.dt >= cfg.stall_window_s
        stalled = stalled and abs(speed_mps) < cfg.stall_speed_mps
        blocked = (
            self._blocked_since is not None
            and (self._t - self._blocked_since + 1) * self.dt >= cfg.blocked_for_s
        )
        if not (stalled or blocked):
            return False
        self.counts["stalls" if stalled else "blocked"] += 1
        self._triggers += 1
        self._last_progress = self._t
        self._blocked_since = None
        if cfg.relax and self._triggers >= cfg.relax_after and self.level < len(self.levels):
            self.level += 1
            self._set_threshold(self.levels[self.level - 1])
            self._relax_anchor = goal_distance_m
            self.counts["relaxed"] += 1
        if cfg.backoff and rear_clear(cfg.backoff_m + cfg.backoff_check_m):
            self.mode = "backoff"
            self._backoff_from = np.array(xy, dtype=np.float64)
            self._backoff_start = self._t
            self.counts["backoffs"] += 1
            self.counts["backoff_steps"] += 1
            return True
        self._start_widen()
        return False

    def _start_widen(self) -> None:
        if self.config.widen:
            if self._widen_left == 0:
                self.counts["widened"] += 1
            self._widen_left = self.config.widen_steps
            self._apply_search(True)
