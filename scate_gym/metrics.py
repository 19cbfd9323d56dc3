"""Per-episode navigation metrics, computed from what the env reports in ``info``.

Use :class:`EpisodeLog` to record an episode step by step and :func:`summarize` to score it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from scate_gym.semantics import SemanticClass

if TYPE_CHECKING:
    from scate_gym.terrain import Terrain

__all__ = ["RECOVERY_FIELDS", "EpisodeLog", "EpisodeMetrics", "bump_fraction", "summarize"]

RECOVERY_FIELDS: dict[str, str] = {
    "stalls": "recovery_stalls",
    "blocked": "recovery_blocked",
    "backoffs": "recovery_backoffs",
    "backoff_steps": "recovery_backoff_steps",
    "widened": "recovery_widened",
    "relaxed": "recovery_relaxed",
    "restored": "recovery_restored",
}
"""An agent's ``recovery`` counts (``scate_model.nav.recovery.RECOVERY_COUNTS``) by the
:class:`EpisodeMetrics` field that carries each."""


@dataclass
class EpisodeLog:
    """Everything :func:`summarize` needs, appended once per control step."""

    start_xy_m: tuple[float, float]
    goal_xy_m: tuple[float, float]
    control_period_s: float
    top_speed_mps: float
    static_wheel_load_n: float
    goal_radius_m: float = 0.0
    positions_m: list[np.ndarray] = field(default_factory=list)
    rpy_rad: list[np.ndarray] = field(default_factory=list)
    wheel_force_mean_n: list[np.ndarray] = field(default_factory=list)
    wheel_force_peak_n: list[np.ndarray] = field(default_factory=list)
    chassis_strike: list[bool] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    outcome: str = "running"
    recovery: dict[str, int] = field(default_factory=dict)
    """The agent's recovery counts at the episode's end (:meth:`note_agent`), by
    :data:`RECOVERY_FIELDS` key; empty for an agent without recovery."""

    @classmethod
    def start(cls, env: Any, info: dict[str, Any]) -> EpisodeLog:
        """A log for an :class:`~scate_gym.env.OffRoadEnv` just after ``reset`` gave ``info``."""
        base = env.unwrapped
        terrain = base.terrain
        log = cls(
            start_xy_m=(float(info["position_m"][0]), float(info["position_m"][1])),
            goal_xy_m=(terrain.goal.x_m, terrain.goal.y_m),
            control_period_s=1.0 / base.config.control_hz,
            top_speed_mps=base.vehicle.top_speed_mps,
            static_wheel_load_n=base.vehicle.static_wheel_load_n,
            goal_radius_m=terrain.goal_radius_m,
        )
        log.positions_m.append(np.asarray(info["position_m"], dtype=np.float64))
        return log

    def note_agent(self, agent: Any) -> None:
        """Keep ``agent.recovery`` (a mapping of counts, if the agent has one) for
        :func:`summarize`; call once the episode is over.

        Raises:
            ValueError: a count that is not a non-negative integer, or an unknown key (the
                message lists the valid ones).
        """
        counts = getattr(agent, "recovery", None)
        if counts is None:
            self.recovery = {}
            return
        unknown = sorted(set(counts) - set(RECOVERY_FIELDS))
        if unknown:
            raise ValueError(
                f"agent.recovery has unknown key(s) {unknown}; valid keys are "
                f"{list(RECOVERY_FIELDS)}"
            )
        out = {}
        for key, value in counts.items():
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f"agent.recovery[{key!r}] must be a count >= 0, got {value!r}")
            out[key] = int(value)
        self.recovery = out

    def record(self, reward: float, info: dict[str, Any]) -> None:
        """Append one step's ``info`` (from ``env.step``)."""
        self.positions_m.append(np.asarray(info["position_m"], dtype=np.float64))
        self.rpy_rad.append(np.asarray(info["rpy_rad"], dtype=np.float64))
        self.wheel_force_mean_n.append(np.asarray(info["wheel_force_mean_n"], dtype=np.float64))
        self.wheel_force_peak_n.append(np.asarray(info["wheel_force_peak_n"], dtype=np.float64))
        self.chassis_strike.append(bool(info["chassis_strike"]))
        self.rewards.append(float(reward))
        self.outcome = str(info["outcome"])


@dataclass(frozen=True)
class EpisodeMetrics:
    """Scores of one episode. Angles in degrees, forces relative to the static wheel load."""

    outcome: str
    success: bool
    steps: int
    time_s: float
    """Episode duration [s]."""
    time_to_goal_s: float | None
    """Duration when the goal was reached, else ``None`` [s]."""
    path_length_m: float
    straight_line_m: float
    """Shortest distance from the start to the goal region: start-goal distance less the goal
    radius [m]."""
    path_ratio: float
    """Path length over straight-line distance."""
    mean_abs_roll_deg: float
    max_abs_roll_deg: float
    mean_abs_pitch_deg: float
    max_abs_pitch_deg: float
    mean_wheel_force_rel: float
    """Mean over steps and wheels of the period-mean vertical force / static wheel load."""
    peak_wheel_force_rel: float
    """Largest sub-step vertical wheel force / static wheel load."""
    chassis_strikes: int
    """Control steps in which the underbody touched the terrain."""
    total_reward: float
    barn_score: float
    """BARN-style score ``success * OT / clip(AT, 2 OT, 8 OT)`` with ``OT`` = straight-line
    distance / top speed and ``AT`` the time taken."""
    recovery_stalls: int = 0
    """Recovery triggers: no progress towards the goal for the agent's stall window."""
    recovery_blocked: int = 0
    """Recovery triggers: no route to the goal in the agent's map."""
    recovery_backoffs: int = 0
    """Back-off manoeuvres begun (reverse a few metres and re-observe)."""
    recovery_backoff_steps: int = 0
    """Control steps spent reversing in back-offs."""
    recovery_widened: int = 0
    """Times the planner's search was widened (more samples, more noise)."""
    recovery_relaxed: int = 0
    """Times the map's traversability threshold was lowered one level."""
    recovery_restored: int = 0
    """Times the threshold went back to the agent's own after progress."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def summarize(log: EpisodeLog) -> EpisodeMetrics:
    """Score one recorded episode."""
    steps = len(log.rewards)
    pos = np.asarray(log.positions_m)
    path = float(np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1).sum()) if steps else 0.0
    straight = max(math.dist(log.start_xy_m, log.goal_xy_m) - log.goal_radius_m, 0.0)
    time_s = steps * log.control_period_s
    success = log.outcome == "success"
    if steps:
        rpy = np.degrees(np.abs(np.asarray(log.rpy_rad)))
        mean_f = float(np.mean(log.wheel_force_mean_n)) / log.static_wheel_load_n
        peak_f = float(np.max(log.wheel_force_peak_n)) / log.static_wheel_load_n
    else:
        rpy = np.zeros((1, 3))
        mean_f = peak_f = 0.0
    optimal = straight / log.top_speed_mps
    barn = 0.0
    if success and optimal > 0:
        barn = optimal / float(np.clip(time_s, 2.0 * optimal, 8.0 * optimal))
    return EpisodeMetrics(
        outcome=log.outcome,
        success=success,
        steps=steps,
        time_s=time_s,
        time_to_goal_s=time_s if success else None,
        path_length_m=path,
        straight_line_m=straight,
        path_ratio=path / straight if straight > 0 else 0.0,
        mean_abs_roll_deg=float(rpy[:, 0].mean()),
        max_abs_roll_deg=float(rpy[:, 0].max()),
        mean_abs_pitch_deg=float(rpy[:, 1].mean()),
        max_abs_pitch_deg=float(rpy[:, 1].max()),
        mean_wheel_force_rel=mean_f,
        peak_wheel_force_rel=peak_f,
        chassis_strikes=int(sum(log.chassis_strike)),
        total_reward=float(sum(log.rewards)),
        barn_score=barn,
        **{RECOVERY_FIELDS[k]: v for k, v in log.recovery.items()},
    )


def bump_fraction(terrain: Terrain, positions_m: Any) -> float:
    """Fraction of the path length that lies over BUMP cells of ``terrain``'s class map.

    The path is the polyline through ``positions_m`` ``(N, 2 | 3)`` (world frame [m], e.g. the
    episode's ``info["position_m"]``, the vehicle's reference point); each segment is cut into
    pieces of at most half a terrain cell and a piece counts as over a bump where the class of
    the vertex nearest its midpoint (:meth:`~scate_gym.terrain.Terrain.class_at`) is
    :attr:`~scate_gym.semantics.SemanticClass.BUMP`. Positions off the map take the class of
    the nearest edge vertex.

    Returns:
        A value in [0, 1]; 0 for a path of zero length (fewer than two distinct positions).

    Raises:
        ValueError: ``positions_m`` is not ``(N, 2 | 3)`` or not finite.
    """
    pos = np.asarray(positions_m, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3):
        raise ValueError(f"positions_m must have shape (N, 2 | 3), got {pos.shape}")
    if not np.isfinite(pos).all():
        raise ValueError("positions_m must be finite")
    xy = pos[:, :2]
    seg = np.diff(xy, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    total = float(lengths.sum())
    if total <= 0.0:
        return 0.0
    pieces = np.maximum(1, np.ceil(lengths / (0.5 * terrain.cell_size_m))).astype(np.intp)
    owner = np.repeat(np.arange(len(seg)), pieces)
    first = np.repeat(np.cumsum(pieces) - pieces, pieces)
    t = (np.arange(owner.size) - first + 0.5) / pieces[owner]
    mid = xy[owner] + t[:, None] * seg[owner]
    over = terrain.class_at(mid[:, 0], mid[:, 1]) == int(SemanticClass.BUMP)
    return float((lengths[owner] / pieces[owner])[over].sum() / total)
