"""The executor's view guard: the camera's view of the marker against the plan's visibility rules."""

import math

import pytest

from services.executor.config import ExecutorConfig
from services.executor.core import Executor
from services.executor.view import View, ViewRules, breach, view_of
from shared.models import Models

RULES = ViewRules(d_min_m=0.2, d_max_m=0.6, cam_fov_max_deg=45.0, marker_angle_max_deg=45.0)
RULES_JSON = {"d_min_m": 0.2, "d_max_m": 0.6, "cam_fov_max_deg": 45.0, "marker_angle_max_deg": 45.0}


def test_view_of_a_marker_ahead_and_to_the_right():
    """Karel at the origin facing +y, camera 0.08 m ahead: a humanoid 0.3 m right of the camera, 0.3 m on."""
    v = view_of((0.3, 0.38, math.radians(120.0)), (0.0, 0.0, math.radians(90.0)), 0.08)
    assert v.distance_m == pytest.approx(math.hypot(0.3, 0.3))
    assert v.bearing_deg == pytest.approx(45.0)              # positive to the right (docs/thesis.md §2)
    assert v.psi_deg == pytest.approx(30.0)


@pytest.mark.parametrize("now, reason", [
    (View(0.40, 41.9, 0.0), None),                           # inside limit − guard
    (View(0.40, 42.9, 0.0), None),                           # within the guard, but the plan goes to 40°
    (View(0.40, -43.1, 0.0), "marker bearing"),              # beyond both, either side
    (View(0.40, 0.0, 42.5), "marker angle"),
    (View(0.585, 0.0, 0.0), "camera–marker distance"),      # 1.5 cm inside the far edge
    (View(0.215, 0.0, 0.0), "camera–marker distance"),      # and the near one
    (View(0.30, 0.0, 0.0), None),
])
def test_breach_within_the_guard_of_a_limit(now, reason):
    planned = [View(0.40, 30.0, 0.0), View(0.40, 40.0, 10.0)]
    found = breach(RULES, now, planned, guard_m=0.02, guard_deg=3.0)
    assert (found is None) if reason is None else found.startswith(reason), found


def test_a_plan_that_starts_outside_the_limits_is_guarded_only_beyond_itself():
    """A recovery-tier plan from 50° of bearing: 51° is where it was planned to be; 53.5° is worse."""
    planned = [View(0.40, 50.0, 0.0), View(0.40, 44.0, 0.0)]
    assert breach(RULES, View(0.40, 51.0, 0.0), planned, 0.02, 3.0) is None
    assert breach(RULES, View(0.40, 53.5, 0.0), planned, 0.02, 3.0).startswith("marker bearing")


def test_malformed_rules_are_no_rules():
    assert ViewRules.from_plan({"rules": RULES_JSON}) == RULES
    assert ViewRules.from_plan({}) is None
    assert ViewRules.from_plan({"rules": {"d_min_m": "near"}}) is None
    assert ViewRules.from_plan({"rules": [1, 2]}) is None


def plan_with_karel_turn(rules):
    """Karel turns 20° right in place, the humanoid 0.4 m ahead: planned bearing 0° → 20°."""
    h = [1.0, 1.48, 90.0]
    steps = [{"action": "karel_turn_right", "humanoid": h, "karel": [1.0, 1.0, 80.0]},
             {"action": "karel_turn_right", "humanoid": h, "karel": [1.0, 1.0, 70.0]}]
    plan = {"status": "ok", "cost": 1.0, "steps": steps,
            "start": {"humanoid": h, "karel": [1.0, 1.0, 90.0]}}
    if rules:
        plan["rules"] = rules
    return plan


@pytest.mark.parametrize("rules, reason", [(RULES_JSON, "view"), (None, None)])
def test_a_karel_turn_that_takes_the_marker_to_the_edge_of_the_view_replans(rules, reason):
    """The estimate shows Karel turned 43°, not the planned 20° (its wheels slipped): the guard re-plans
    although 23° of heading error is inside the drift tolerance (25°); without the plan's rules it cannot."""
    ex = Executor(ExecutorConfig(drift_heading_deg=25.0), Models())
    ex.load(plan_with_karel_turn(rules))
    h, k = (1.0, 1.48, math.radians(90.0)), (1.0, 1.0, math.radians(90.0))
    ex.update(0.0, h, k, True)
    cmd = ex.update(0.05, h, (1.0, 1.0, math.radians(47.0)), True)
    assert ex.state == ("replanning" if reason else "running")
    if reason:
        assert ex.reason == "view" and "marker bearing" in ex.detail and cmd.wheels == (0.0, 0.0)


def test_a_segment_that_begins_near_a_limit_is_guarded_only_beyond_where_it_began():
    """The plan's start is a lattice pose (ψ 0°), the estimate's ψ is 42.5° (the humanoid's heading was
    rounded): no re-plan for standing there, one once ψ reaches 46°."""
    ex = Executor(ExecutorConfig(drift_heading_deg=50.0, karel_max_correction_deg=10.0), Models())
    ex.load(plan_with_karel_turn(RULES_JSON))
    h, k = (1.0, 1.48, math.radians(132.5)), (1.0, 1.0, math.radians(90.0))
    for i in range(5):
        ex.update(0.05 * i, h, k, True)
    assert ex.state == "running"
    ex.update(0.3, (1.0, 1.48, math.radians(136.0)), k, True)
    assert ex.state == "replanning" and ex.reason == "view" and "marker angle" in ex.detail
