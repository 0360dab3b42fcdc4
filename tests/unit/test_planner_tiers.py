"""The planner service's tiers of rules: every one bounds the true viewing angle at what the deployed vision
can see (bench/bench_view_angle.py), the margin tiers inside it, the recovery tier not past it."""

from __future__ import annotations

import math

from services.planner.check import configuration_problems
from services.planner.config import PlannerServiceConfig
from services.planner.node import tiers
from services.planner.planner import Problem
from services.planner.scenario import Pose, load_scenario

SC = load_scenario("deploy/scenarios/scenario1.toml")


def seen_at(karel: Pose, bearing_deg: float, psi_deg: float, r_m: float = 0.4) -> Pose:
    """The humanoid r_m from Karel's camera at a bearing (positive: to Karel's left) with marker angle ψ."""
    th = math.radians(karel.theta_deg)
    cx, cy = karel.x_m + SC.params.camera_offset_m * math.cos(th), karel.y_m + SC.params.camera_offset_m * math.sin(th)
    b = th + math.radians(bearing_deg)
    return Pose(cx + r_m * math.cos(b), cy + r_m * math.sin(b), karel.theta_deg + psi_deg)


def test_every_tier_bounds_the_viewing_angle_and_recovery_does_not_widen_it():
    cfg = PlannerServiceConfig()
    rules = tiers(SC.params, cfg)
    assert SC.params.view_angle_max_deg is None                     # the thesis's own rules leave it out
    assert [p.view_angle_max_deg for p in rules] == [cfg.view_angle_max_deg - cfg.view_margin_deg,
                                                     cfg.view_angle_max_deg - cfg.view_margin_deg / 2,
                                                     cfg.view_angle_max_deg, cfg.view_angle_max_deg]
    assert rules[3].cam_fov_max_deg > SC.params.cam_fov_max_deg     # the recovery tier widens the others
    off = tiers(SC.params, PlannerServiceConfig(view_angle_max_deg=0.0))
    assert all(p.view_angle_max_deg is None for p in off)


def test_a_marker_seen_almost_edge_on_is_refused_by_every_tier_though_the_thesis_allows_it():
    karel = Pose(1.0, 1.0, 90.0)
    for bearing, psi, edge_on in ((-35.0, 35.0, True), (35.0, -35.0, True), (35.0, 35.0, False), (0.0, 40.0, False)):
        humanoid = seen_at(karel, bearing, psi)
        assert not configuration_problems(SC.world, SC.params, humanoid, karel), (bearing, psi)
        refused = [bool(configuration_problems(SC.world, p, humanoid, karel)) for p in tiers(SC.params,
                                                                                           PlannerServiceConfig())]
        assert refused[2:] == [edge_on] * 2, (bearing, psi, refused)


def test_a_goal_sent_in_radians_finds_the_heuristic_pinned_from_degrees():
    short = load_scenario("tests/data/short.toml")
    problem = Problem(short.world, short.params)
    problem.pin(Pose(0.6, 1.5, 60.0), "team")
    again = Pose.from_rad(0.6, 1.5, math.radians(60.0))
    assert again.theta_deg != 60.0                                   # 59.99999999999999
    assert problem.heuristic(again, "team") is problem.heuristic(Pose(0.6, 1.5, 60.0), "team")
    assert len(problem._heuristics) == 1
