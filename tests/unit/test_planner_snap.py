"""The planner moves an estimated start that breaks a rule to the nearest valid one: a robot is never
inside a wall or the other robot, its estimate may be."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from services.planner.check import check_plan, configuration_problems
from services.planner.planner import InvalidRequest, Problem, plan
from services.planner.scenario import Pose, load_scenario

SC = load_scenario("deploy/scenarios/scenario1.toml")
PROBLEM = Problem(SC.world, SC.params)
ROW_M = SC.params.step_m * math.sqrt(3) / 2          # the triangular lattice's row height


def test_a_pose_snaps_to_the_nearest_lattice_pose_inside_the_map():
    lat = PROBLEM.graph.lattice
    x, y = lat.grid()
    inside = lat.inside
    px, py = x[inside], y[inside]
    rng = np.random.default_rng(7)
    points = [(rng.uniform(0.0, 7.5), rng.uniform(0.0, 7.0)) for _ in range(300)]
    points += [(0.0, 0.0), (7.5, 7.0), (0.0, 7.0), (7.5, 0.0), (0.001, 6.999), (7.499, 3.3), (3.21, 0.0)]
    for qx, qy in points:
        for theta, t in ((14.9, 0), (15.1, 1), (-100.0, 9), (179.0, 6)):
            state = lat.snap(Pose(qx, qy, theta))
            got = lat.pose(state)
            nearest = float(np.min(np.hypot(px - qx, py - qy)))
            assert math.hypot(got.x_m - qx, got.y_m - qy) == pytest.approx(nearest, abs=1e-12), (qx, qy)
            assert state % lat.nt == t and SC.world.contains(got.x_m, got.y_m)
            assert math.hypot(got.x_m - qx, got.y_m - qy) <= lat.step_m          # at most L, even at a border
    mid = [math.hypot(lat.pose(lat.snap(Pose(qx, qy, 0.0))).x_m - qx, lat.pose(lat.snap(Pose(qx, qy, 0.0))).y_m - qy)
           for qx, qy in points[:300]]
    assert max(mid) <= lat.step_m / math.sqrt(3) + 1e-12      # the covering radius, away from the border


def test_the_checker_accepts_the_snapped_start_and_refuses_another():
    humanoid, karel = Pose(0.233, 0.507, 83.0), Pose(0.191, 0.211, 95.0)
    result = plan(PROBLEM, humanoid, karel, SC.humanoid_goal, max_seconds=20.0)
    assert result.ok
    assert check_plan(SC.world, SC.params, result, humanoid, karel, SC.humanoid_goal) == []
    h = result.humanoid_start
    moved = dataclasses.replace(result, humanoid_start=Pose(h.x_m + SC.params.step_m, h.y_m, h.theta_deg))
    assert any(v.kind == "start" and "not the lattice pose nearest" in v
               for v in check_plan(SC.world, SC.params, moved, humanoid, karel, SC.humanoid_goal))
    off = dataclasses.replace(result, humanoid_start=Pose(h.x_m + 0.005, h.y_m, h.theta_deg))
    assert any("starts off the lattice" in v for v in check_plan(SC.world, SC.params, off, humanoid, karel,
                                                                  SC.humanoid_goal))


def _start(starts: dict[str, Pose], slack_m: float):
    result = plan(PROBLEM, starts["humanoid"], starts["karel"], SC.humanoid_goal, max_seconds=10.0,
                  start_slack_m=slack_m)
    return result, result.humanoid_start, result.karel_start


@pytest.mark.parametrize("starts", [
    {"humanoid": Pose(0.177, 0.433, 91.6), "karel": Pose(0.185, 0.127, 91.7)},   # Karel across the border
    {"humanoid": Pose(0.2, 0.46, 90.0), "karel": Pose(0.2, 0.2, 90.0)},          # 0.26 m < 0.27 m of radii
])
def test_an_invalid_estimate_moves_to_the_nearest_valid_start_within_the_slack(starts):
    assert configuration_problems(SC.world, SC.params, starts["humanoid"], starts["karel"])
    with pytest.raises(InvalidRequest):
        _start(starts, 0.0)
    result, h, k = _start(starts, 0.04)
    assert result.status == "ok"
    assert configuration_problems(SC.world, SC.params, h, k) == []
    moved = [math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) for a, b in ((h, starts["humanoid"]), (k, starts["karel"]))]
    assert max(moved) <= 0.04 + 0.0116                # the slack, plus the snap to the lattice (≤ L/√3)
    assert h.theta_deg == 90.0 and k.theta_deg == 90.0     # headings stay (snapped to 30°)


def test_a_valid_start_stays_and_one_far_off_is_refused():
    good = {"humanoid": Pose(0.5, 46 * ROW_M, 90.0), "karel": Pose(0.5, 26 * ROW_M, 90.0)}     # lattice poses
    _, h, k = _start(good, 0.04)
    assert (h.x_m, h.y_m, k.x_m, k.y_m) == pytest.approx((0.5, 46 * ROW_M, 0.5, 26 * ROW_M), abs=1e-12)
    inside = {"humanoid": Pose(0.2, 0.5, 90.0), "karel": Pose(2.3, 1.5, 90.0)}        # in the middle of O1
    with pytest.raises(InvalidRequest, match="karel collides"):
        _start(inside, 0.04)


def test_a_heading_between_two_lattice_headings_may_round_the_other_way_to_keep_the_marker_in_view():
    # Karel at −30° watches the humanoid 0.43 m ahead; the humanoid's −78° rounds to −90° (ψ = −60°,
    # beyond 45°); rounded the other way, 18° off, to −60° it gives ψ = −30°
    ahead = math.radians(-30.0)
    karel = Pose(1.0, 1.0, -30.0)
    humanoid = Pose(1.0 + 0.44 * math.cos(ahead), 1.0 + 0.44 * math.sin(ahead), -78.0)
    assert any("marker angle" in p for p in configuration_problems(
        SC.world, SC.params, Pose(humanoid.x_m, humanoid.y_m, -90.0), karel))
    with pytest.raises(InvalidRequest, match="marker angle"):
        plan(PROBLEM, humanoid, karel, SC.humanoid_goal, max_seconds=5.0, start_slack_m=0.04, start_slack_deg=10.0)
    result = plan(PROBLEM, humanoid, karel, SC.humanoid_goal, max_seconds=5.0, start_slack_m=0.04,
                  start_slack_deg=20.0)
    assert result.humanoid_start.theta_deg == -60.0 and result.karel_start.theta_deg == -30.0
    assert configuration_problems(SC.world, SC.params, result.humanoid_start, result.karel_start) == []


def test_a_plan_from_a_start_outside_the_strictest_rules_is_cut_where_it_keeps_them_again():
    from services.planner.config import PlannerServiceConfig
    from services.planner.node import bridge, tiers

    cfg = PlannerServiceConfig()
    strict, scenario_rules = (Problem(SC.world, p) for p in tiers(SC.params, cfg)[0:3:2])
    # the humanoid 0.215 m from the camera, 17 lattice rows ahead: inside the thesis's band, not inside the margins
    kar = Pose(0.6, 58 * ROW_M, 90.0)
    hum = Pose(0.61, 75 * ROW_M, 90.0)
    assert configuration_problems(SC.world, strict.params, hum, kar)
    assert not configuration_problems(SC.world, scenario_rules.params, hum, kar)
    goal = Pose(0.6, 2.5, 90.0)
    full = plan(scenario_rules, hum, kar, goal, max_seconds=20.0)
    assert full.ok and len(full.steps) > 3
    cut = bridge(full, strict)
    j = len(cut.steps)
    assert 1 <= j < len(full.steps) and cut.steps == full.steps[:j] and cut.cost == full.cost
    last = cut.steps[-1]
    assert not configuration_problems(SC.world, strict.params, last.humanoid, last.karel)
    assert j >= 2 and all(configuration_problems(SC.world, strict.params, s.humanoid, s.karel)
                          for s in cut.steps[1:-1])
    inside = plan(scenario_rules, full.steps[j - 1].humanoid, full.steps[j - 1].karel, goal, max_seconds=20.0)
    assert bridge(inside, strict) is inside                                  # a start inside: no cut


def test_a_bridge_may_end_where_its_start_keeps_one_more_of_the_strictest_rules():
    """The thesis's start: Karel 5 cm from the border and the camera 0.22 m from the marker, so the start
    breaks tier 1's clearance and distance margins (deploy/sim.toml's 4 cm). Under the scenario's rules the
    plan walks the humanoid away first; the bridge cut at the first gain ends there (the distance back
    inside the margins, Karel still by the border), where the strictest cut waits for the border's margin
    too, further along."""
    from services.planner.config import PlannerServiceConfig
    from services.planner.node import bridge, tiers

    cfg = PlannerServiceConfig(distance_margin_m=0.04)
    strict, scenario_rules = (Problem(SC.world, p) for p in tiers(SC.params, cfg)[0:3:2])
    hum, kar = SC.humanoid_start, SC.karel_start
    kinds = {p.kind for p in configuration_problems(SC.world, strict.params, hum, kar)}
    assert kinds == {"border", "distance"}, kinds
    full = plan(scenario_rules, hum, kar, Pose(1.0, 2.0, 90.0), max_seconds=20.0)
    assert full.ok and len(full.steps) > 5
    early = bridge(full, strict, ends="first_gain")
    j = len(early.steps)
    assert 2 <= j < len(full.steps) and early.steps == full.steps[:j] and early.cost == full.cost
    last = {p.kind for p in configuration_problems(SC.world, strict.params, early.steps[-1].humanoid,
                                                     early.steps[-1].karel)}
    assert last < kinds and "distance" not in last, last
    late = bridge(full, strict)
    assert len(late.steps) > j
    assert not configuration_problems(SC.world, strict.params, late.steps[-1].humanoid, late.steps[-1].karel) \
        or len(late.steps) == len(full.steps)


def test_a_half_margin_plan_from_the_thesis_start_is_a_bridge_from_bridge_tier_2_on():
    """Near the thesis's start, as the estimates put it (Karel by the border, the camera 0.233 m from the
    marker where it truly is 0.215 m), tier 1 refuses the start and tier 2 answers. Kept whole, its plan has
    the team walk the whole mission on half the margins; with ``bridge_tier = 2`` it is cut where tier 1's
    rules hold again, and the executor re-plans there."""
    from services.planner.config import PlannerServiceConfig
    from services.planner.node import answer, tiers
    from shared.messages import PlanRequest

    def rad(p: Pose) -> np.ndarray:
        return np.array([p.x_m, p.y_m, math.radians(p.theta_deg)])

    goal = Pose(1.0, 2.0, 90.0)
    h = SC.humanoid_start
    th = math.radians(h.theta_deg)
    seen = Pose(h.x_m + 0.018 * math.cos(th), h.y_m + 0.018 * math.sin(th), h.theta_deg)
    req = PlanRequest(stamp_ns=0, humanoid_start=rad(seen), karel_start=rad(SC.karel_start),
                      humanoid_goal=rad(goal))
    out = {}
    for tier in (3, 2):
        cfg = PlannerServiceConfig(distance_margin_m=0.04, bridge_tier=tier)
        problems = [Problem(SC.world, p) for p in tiers(SC.params, cfg)]
        out[tier] = answer(req, {}, problems, cfg)
        assert out[tier]["status"] == "ok" and out[tier]["tier"] == 2, out[tier].get("reason")
    whole, cut = out[3]["steps"], out[2]["steps"]
    strict = tiers(SC.params, PlannerServiceConfig(distance_margin_m=0.04))[0]

    def broken(step: dict) -> list:
        return configuration_problems(SC.world, strict, Pose(*step["humanoid"]), Pose(*step["karel"]))

    assert 2 <= len(cut) < len(whole) and cut == whole[:len(cut)]
    assert not broken(cut[-1]) and all(broken(s) for s in cut[1:-1])
    assert math.dist(whole[-1]["humanoid"][:2], (goal.x_m, goal.y_m)) < 0.05      # bridge_tier = 3: kept whole
