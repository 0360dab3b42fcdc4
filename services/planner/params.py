"""Planner parameters (docs/thesis.md §7, thesis section 4.3.1), units in the names.

Defaults are the thesis's values; the [reconstructed] ones (footprint radii,
camera offset, goal tolerance) are those of docs/thesis.md §7. Angles are degrees
here, as in the thesis and the deploy files; the planner converts them once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PlannerParams:
    # discretization: ΔL_Hum = ΔL_Rob = step_m, Δθ_Hum = Δθ_Rob = step_deg
    step_m: float = 0.02
    step_deg: float = 30.0
    # visibility constraints (thesis 3.2, figure 3.13)
    d_min_m: float = 0.2                    # D_min ≤ |camera − marker|
    d_max_m: float = 0.6                    # |camera − marker| ≤ D_max
    cam_fov_max_deg: float = 45.0           # |atan2(e, d)| ≤ α_cam_max
    marker_angle_max_deg: float = 45.0      # |wrap(θ_H − θ_R)| ≤ α_mar_max
    view_angle_max_deg: float | None = None  # |wrap(ψ + atan2(e, d))| ≤ this; None: off (thesis)
    # bodies [reconstructed]
    humanoid_radius_m: float = 0.12
    karel_radius_m: float = 0.15
    clearance_m: float = 0.0                # kept from obstacles and the border on top of the radii
    camera_offset_m: float = 0.08           # D_C, camera ahead of Karel's centre
    # step costs (thesis 3.8): lengths of the robots for the turn costs, weights K1..K6
    L_hum_m: float = 0.4
    L_rob_m: float = 0.6
    K1: float = 1.0                         # humanoid forward, per metre
    K2: float = 1.0                         # humanoid backward, per metre
    K3: float = 1.0                         # humanoid turn, per radian · L_hum/2
    K4: float = 1.0                         # Karel forward, per metre
    K5: float = 1.0                         # Karel backward, per metre
    K6: float = 1.0                         # Karel turn, per radian · L_rob/2
    # goal: the humanoid within this of the goal position, at the goal heading
    goal_tolerance_m: float = 0.05
    group_moves: bool = True                # re-interleave the optimal plan into long runs (grouping.py)
    # search budget
    max_expansions: int = 3_000_000
    max_seconds: float = 30.0

    def validate(self) -> None:
        if not self.step_m > 0:
            raise ValueError("step_m must be positive")
        turns = 360.0 / self.step_deg if self.step_deg > 0 else 0.0
        if not (self.step_deg > 0 and abs(turns - round(turns)) < 1e-9 and round(turns) >= 4):
            raise ValueError(f"step_deg must divide 360 into at least 4 headings, got {self.step_deg}")
        if not 0 <= self.d_min_m < self.d_max_m:
            raise ValueError("need 0 <= d_min_m < d_max_m")
        for name in ("cam_fov_max_deg", "marker_angle_max_deg"):
            if not 0 < getattr(self, name) < 90:
                raise ValueError(f"{name} must be in (0, 90)")
        if self.view_angle_max_deg is not None and not 0 < self.view_angle_max_deg < 90:
            raise ValueError("view_angle_max_deg must be in (0, 90) or absent")
        for name in ("humanoid_radius_m", "karel_radius_m", "L_hum_m", "L_rob_m", "goal_tolerance_m",
                     "K1", "K2", "K3", "K4", "K5", "K6", "max_seconds"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")
        if self.camera_offset_m < 0:
            raise ValueError("camera_offset_m must be >= 0")
        if self.max_expansions < 1:
            raise ValueError("max_expansions must be >= 1")

    @property
    def headings(self) -> int:
        """Number of discrete headings, 360 / step_deg."""
        return round(360.0 / self.step_deg)

    @property
    def step_rad(self) -> float:
        return math.radians(self.step_deg)
