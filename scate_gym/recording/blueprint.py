"""The viewer layout a recording opens with (its default Rerun blueprint)."""

from __future__ import annotations

from typing import Any

from scate_gym.recording.config import require_rerun

__all__ = ["blueprint"]


def blueprint() -> Any:
    """The default layout: a 3D view of ``world`` (tabs: by height, by class, by prediction) on
    the left, time series of ``plots`` and the event log on the right, the ``step`` timeline.

    Raises:
        gymnasium.error.DependencyNotInstalled: rerun-sdk is missing.
    """
    _, rrb = require_rerun()

    def world_view(name: str, hide: tuple[str, ...]) -> Any:
        contents = ["+ world/**", *(f"- {path}" for path in hide)]
        return rrb.Spatial3DView(name=name, origin="world", contents=contents)

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(
                world_view("world (height)", ("world/terrain/semantic", "world/lidar/predicted")),
                world_view(
                    "world (semantic class)",
                    ("world/terrain/height", "world/lidar/predicted", "world/costmap"),
                ),
                world_view(
                    "world (prediction)", ("world/terrain/semantic", "world/lidar/semantic")
                ),
                active_tab=0,
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="vehicle", origin="plots/vehicle"),
                rrb.TimeSeriesView(name="wheel force [N]", origin="plots/wheel_force_n"),
                rrb.TimeSeriesView(name="reward", origin="plots/reward"),
                rrb.TimeSeriesView(
                    name="costs, action, goal",
                    origin="plots",
                    contents=["+ plots/costs/**", "+ plots/action/**", "+ plots/goal/**"],
                ),
                rrb.TextLogView(name="events", origin="events"),
                row_shares=[2, 2, 2, 2, 1],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="step"),
        collapse_panels=False,
    )
