"""The layout a recording opens on: map and camera side by side, time series below."""

from __future__ import annotations

import rerun.blueprint as rrb


def default_blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(origin="map", name="map (truth, estimates, covariance, plan, camera cone)"),
                rrb.Spatial2DView(origin="camera", name="Karel's camera (lines, marker points)"),
                column_shares=[3, 2],
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="errors", name="estimate errors against truth"),
                rrb.TimeSeriesView(origin="status/executor", name="executor"),
                rrb.TimeSeriesView(origin="status/humanoid_kf", name="humanoid filter"),
            ),
            row_shares=[3, 2],
        ),
        collapse_panels=True,
    )
