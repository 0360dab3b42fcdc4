"""The view guard (pure): the camera's view of the marker against the scenario's visibility rules.

A mission succeeds when the visibility constraints of docs/thesis.md §7 hold
all along: the camera–marker distance inside its band, the marker's bearing
inside the field of view and the marker angle ψ = θ_H − θ_R inside its limit.
The drift check (core.py) compares the poses with the plan, but a pose error
does not say how close the view is to breaking: 7 cm of humanoid drift at
0.4 m is 10° of bearing. The guard watches the view itself, computed from the
two estimates as the check in docs/planner.md computes it, and re-plans when a
quantity comes within a guard of its limit *and* is worse than the plan itself
takes it in the segment (its start and end: along one straight move or turn of
one robot, each quantity is monotonic, so the segment's extremes are at its
ends). A plan that begins outside the limits (the planner's recovery tier)
is not stopped for being where it was planned to be.

The rules come with each plan (the planner's ``rules``: the scenario's own,
without the planner's margins).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from services.executor.segments import Pose
from shared.geometry import wrap_scalar


@dataclass(frozen=True)
class View:
    """How the camera sees the marker: metres and degrees (docs/thesis.md §2)."""
    distance_m: float       # camera to marker
    bearing_deg: float      # the marker's direction from the optical axis, positive to the right
    psi_deg: float          # θ_H − θ_R


def view_of(h: Pose, k: Pose, camera_offset_m: float) -> View:
    """The view of the humanoid at ``h`` from Karel at ``k`` (radians), its camera ``camera_offset_m`` ahead."""
    cx, cy = k[0] + camera_offset_m * math.cos(k[2]), k[1] + camera_offset_m * math.sin(k[2])
    dx, dy = h[0] - cx, h[1] - cy
    d = dx * math.cos(k[2]) + dy * math.sin(k[2])
    e = dx * math.sin(k[2]) - dy * math.cos(k[2])
    return View(math.hypot(dx, dy), math.degrees(math.atan2(e, d)), math.degrees(wrap_scalar(h[2] - k[2])))


@dataclass(frozen=True)
class ViewRules:
    """The scenario's visibility limits, as the planner states them with a plan."""
    d_min_m: float
    d_max_m: float
    cam_fov_max_deg: float
    marker_angle_max_deg: float

    @classmethod
    def from_plan(cls, plan: dict[str, Any]) -> ViewRules | None:
        """The plan's ``rules``; None when it has none (a hand-made plan) or they are malformed."""
        rules = plan.get("rules")
        if not isinstance(rules, dict):
            return None
        try:
            return cls(*(float(rules[name]) for name in ("d_min_m", "d_max_m", "cam_fov_max_deg",
                                                          "marker_angle_max_deg")))
        except (KeyError, TypeError, ValueError):
            return None


def breach(rules: ViewRules, now: View, planned: list[View], guard_m: float, guard_deg: float) -> str | None:
    """What comes within a guard of its limit and a guard beyond the plan (``planned``: its views), or None."""
    excesses = (  # how far beyond each limit (negative: inside it)
        ("camera–marker distance", "m", guard_m, lambda v: v.distance_m - rules.d_max_m),
        ("camera–marker distance", "m", guard_m, lambda v: rules.d_min_m - v.distance_m),
        ("marker bearing", "°", guard_deg, lambda v: abs(v.bearing_deg) - rules.cam_fov_max_deg),
        ("marker angle", "°", guard_deg, lambda v: abs(v.psi_deg) - rules.marker_angle_max_deg),
    )
    for name, unit, guard, excess in excesses:
        in_plan = max(excess(v) for v in planned)
        if excess(now) > max(-guard, in_plan + guard):
            return f"{name} {-excess(now):.2f} {unit} inside its limit ({-in_plan:.2f} {unit} in the plan)"
    return None
