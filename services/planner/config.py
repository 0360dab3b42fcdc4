"""Config of the planner service (``[services.planner]``), units in the names.

The map and the planner parameters come from the scenario file (its
``[planner]`` table overrides services.planner.params.PlannerParams).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class PlannerServiceConfig:
    scenario: str = ""                      # scenario file; "" = the deployment's [run] scenario
    heuristic: Literal["team", "euclidean"] = "team"
    max_seconds: float = 5.0                # time budget of one plan request
    republish_s: float = 1.0                # the current plan is re-published this often
    safety_margin_m: float = 0.08           # clearance kept from obstacles (> the executor's 5 cm drift tolerance)
    view_margin_deg: float = 5.0            # field of view and marker angle planned this much inside the limits
    distance_margin_m: float = 0.02         # the distance band planned this much inside on both sides
    goal_tolerance_m: float = 0.03          # plans end this close to the goal (the executor adds its own)
    recovery_angle_deg: float = 8.0         # recovery tier: field of view and marker angle widened by this
    recovery_distance_m: float = 0.04       # ... and the distance band by this on both sides
    start_snap_m: float = 0.04              # an estimated start that breaks a rule moves to the nearest valid one, at most this
                                            # (below the executor's drift_pos_m, or the plan's first step is drift)
    start_snap_deg: float = 10.0            # ... and a heading between two lattice headings may round the other way
                                            # if this close (below the executor's drift_heading_deg)

    def validate(self) -> None:
        if not (self.max_seconds > 0 and self.republish_s > 0 and self.safety_margin_m >= 0
                and self.recovery_angle_deg >= 0 and self.recovery_distance_m >= 0
                and 0 <= self.view_margin_deg < 45 and 0 <= self.distance_margin_m < 0.2
                and self.goal_tolerance_m > 0 and 0 <= self.start_snap_m <= 0.5 and 0 <= self.start_snap_deg < 45):
            raise ValueError("max_seconds and republish_s must be positive, margins >= 0")


CONFIG = PlannerServiceConfig
