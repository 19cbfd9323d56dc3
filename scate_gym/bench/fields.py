"""The columns of ``results.csv`` (:mod:`scate_gym.bench.store` reads and writes them); a leaf
module, so the statistics and the suite parser can name them without importing the store."""

from __future__ import annotations

__all__ = [
    "DIGEST_FIELDS",
    "JOB_FIELDS",
    "LEGACY_RESULT_FIELDS",
    "METRIC_FIELDS",
    "PRE_RECOVERY_RESULT_FIELDS",
    "RECOVERY_METRIC_FIELDS",
    "RESULT_FIELDS",
]

JOB_FIELDS = ("key", "vehicle", "scene", "terrain_seed", "method", "seed")
METRIC_FIELDS = (
    "outcome",
    "success",
    "steps",
    "time_s",
    "time_to_goal_s",
    "path_length_m",
    "straight_line_m",
    "path_ratio",
    "mean_abs_roll_deg",
    "max_abs_roll_deg",
    "mean_abs_pitch_deg",
    "max_abs_pitch_deg",
    "mean_wheel_force_rel",
    "peak_wheel_force_rel",
    "chassis_strikes",
    "total_reward",
    "barn_score",
    "bump_fraction",
)
RECOVERY_METRIC_FIELDS = (
    "recovery_stalls",
    "recovery_blocked",
    "recovery_backoffs",
    "recovery_backoff_steps",
    "recovery_widened",
    "recovery_relaxed",
    "recovery_restored",
)
"""How often an SMPPI agent's recovery behaviours fired in the episode
(:data:`scate_gym.metrics.RECOVERY_FIELDS`); 0 for agents without them."""
DIGEST_FIELDS = ("checkpoint_sha256", "policy_sha256")
"""Hex sha256 of the checkpoint (``.pt``) and of the RL policy file (``policy.zip``) the
episode's agent read; empty for an agent that reads none (or did not build)."""
PRE_RECOVERY_RESULT_FIELDS: tuple[str, ...] = (
    *JOB_FIELDS,
    *METRIC_FIELDS,
    *DIGEST_FIELDS,
    "error",
    "wall_s",
)
"""Columns of a ``results.csv`` without the recovery counts (still read; its rows' counts are
empty, i.e. unknown)."""
RESULT_FIELDS: tuple[str, ...] = (*PRE_RECOVERY_RESULT_FIELDS, *RECOVERY_METRIC_FIELDS)
"""Columns of ``results.csv``: the job, :class:`scate_gym.metrics.EpisodeMetrics`, the
fraction of the path over BUMP cells (:func:`scate_gym.metrics.bump_fraction`), the digests of
the files the agent read (:data:`DIGEST_FIELDS`), the error message of an ``error`` row, the
episode's wall time [s] and the recovery counts (:data:`RECOVERY_METRIC_FIELDS`)."""
LEGACY_RESULT_FIELDS: tuple[str, ...] = (*JOB_FIELDS, *METRIC_FIELDS, "error", "wall_s")
"""Columns of a ``results.csv`` without digests (still read; its rows' digests are unknown)."""
