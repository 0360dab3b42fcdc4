"""Planner parameters (docs/thesis.md §7, thesis section 4.3.1), units in the names.

Defaults are the thesis's values; the [reconstructed] ones (footprint radii,
camera offset, goal tolerance) are those of docs/thesis.md §7. Angles are degrees
here, as in the thesis and the deploy files; the planner converts them once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

from shared.config import NonNegative, Positive, PositiveInt, Range

#: the heading steps whose straight steps lie on the triangular lattice exactly along the heading
STEP_DEG_ALLOWED = (30.0, 60.0)


@dataclass(frozen=True)
class PlannerParams:
    # discretization (docs/planner.md §2): the triangular lattice's spacing L = step_m, headings
    # every step_deg (30 or 60); a straight step is L on multiples of 60°, √3·L on odd multiples of 30°
    step_m: Positive = 0.02
    step_deg: float = 30.0
    # visibility constraints (thesis 3.2, figure 3.13)
    d_min_m: NonNegative = 0.2                    # D_min ≤ |camera − marker|
    d_max_m: float = 0.6                    # |camera − marker| ≤ D_max
    cam_fov_max_deg: Annotated[float, Range(gt=0, lt=90)] = 45.0           # |atan2(e, d)| ≤ α_cam_max
    marker_angle_max_deg: Annotated[float, Range(gt=0, lt=90)] = 45.0      # |wrap(θ_H − θ_R)| ≤ α_mar_max
    view_angle_max_deg: Annotated[float, Range(gt=0, lt=90)] | None = None  # |wrap(ψ + atan2(e, d))| ≤ this; None: off (thesis)
    # bodies [reconstructed]
    humanoid_radius_m: Positive = 0.12
    karel_radius_m: Positive = 0.15
    clearance_m: NonNegative = 0.0                # kept from obstacles and the border on top of the radii
    camera_offset_m: NonNegative = 0.08           # D_C, camera ahead of Karel's centre
    # step costs (thesis 3.8): lengths of the robots for the turn costs, weights K1..K6
    L_hum_m: Positive = 0.4
    L_rob_m: Positive = 0.6
    K1: Positive = 1.0                         # humanoid forward, per metre
    K2: Positive = 1.0                         # humanoid backward, per metre
    K3: Positive = 1.0                         # humanoid turn, per radian · L_hum/2
    K4: Positive = 1.0                         # Karel forward, per metre
    K5: Positive = 1.0                         # Karel backward, per metre
    K6: Positive = 1.0                         # Karel turn, per radian · L_rob/2
    # goal: the humanoid within this of the goal position, at the goal heading
    goal_tolerance_m: Positive = 0.05
    group_moves: bool = True                # re-interleave the optimal plan into long runs (grouping.py)
    # search budget
    max_expansions: PositiveInt = 3_000_000
    max_seconds: Positive = 30.0

    def validate(self) -> None:
        if self.step_deg not in STEP_DEG_ALLOWED:
            raise ValueError(f"step_deg must be one of {', '.join(f'{d:g}' for d in STEP_DEG_ALLOWED)} "
                             f"(the headings whose steps the triangular lattice holds exactly), got {self.step_deg:g}")
        if not self.d_min_m < self.d_max_m:
            raise ValueError("need d_min_m < d_max_m")

    @property
    def headings(self) -> int:
        """Number of discrete headings, 360 / step_deg."""
        return round(360.0 / self.step_deg)

    @property
    def step_rad(self) -> float:
        return math.radians(self.step_deg)
