"""The planner service's tiers of rules: every one bounds the true viewing angle at what the deployed vision
can see (bench/bench_view_angle.py), the margin tiers inside it, the recovery tier not past it. A re-plan
(a plan towards the same goal in force) searches them with weighted A*, the first plan with A*."""

from __future__ import annotations

import math

import numpy as np

from services.planner.check import check_plan, configuration_problems
from services.planner.config import PlannerServiceConfig
from services.planner.node import PlannerNode, tiers
from services.planner.planner import Problem, plan
from services.planner.result import PlanResult
from services.planner.scenario import Pose, load_scenario
from shared.localbus import LocalBus
from shared.messages import PlanMsg, PlanRequest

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


def test_the_first_plan_is_optimal_and_a_replan_towards_its_goal_weighted_within_its_bound():
    short = load_scenario("tests/data/short.toml")
    cfg = PlannerServiceConfig(coalesce_s=0.0)
    node = LocalBus().add(PlannerNode(cfg, short))    # on the bus's clock; not started: no tier's heuristic
                                                      # is built before a request needs it

    def rad(p: Pose) -> np.ndarray:
        return np.array([p.x_m, p.y_m, math.radians(p.theta_deg)])

    def ask(humanoid: Pose, goal: Pose) -> PlanMsg:
        return node.on_request(PlanRequest(stamp_ns=0, humanoid_start=rad(humanoid), karel_start=rad(short.karel_start),
                                           humanoid_goal=rad(goal)))

    first = ask(short.humanoid_start, short.humanoid_goal)
    assert first.status == "ok" and first.weight == 1.0 and node.current is first
    drifted = Pose(short.humanoid_start.x_m + 0.02, short.humanoid_start.y_m - 0.01, 93.0)
    again = ask(drifted, short.humanoid_goal)                          # a plan towards this goal is in force
    assert again.status == "ok" and again.weight == cfg.replan_weight == 1.05
    strict = node.problems[0]                                          # the start keeps the margins: tier 1
    optimal = plan(strict, drifted, short.karel_start, short.humanoid_goal)
    assert check_plan(short.world, strict.params, PlanResult.from_json(again.to_json()), drifted, short.karel_start,
                      short.humanoid_goal) == []
    assert optimal.cost - 1e-9 <= again.cost <= cfg.replan_weight * optimal.cost
    other = ask(drifted, Pose(0.9, 1.4, 0.0))                           # another goal: not a re-plan
    assert other.status == "ok" and other.weight == 1.0


def test_a_replan_from_a_start_hemmed_in_by_the_margins_takes_thousands_of_expansions():
    """A drifted start of scenario 1 (bench_replan's, before the wall O1): under the margins A* needs more than
    900 000 expansions, weighted A* some 8 000, for a plan the checker passes."""
    sc = load_scenario("deploy/scenarios/scenario1.toml")
    strict = Problem(sc.world, tiers(sc.params, PlannerServiceConfig())[0])
    humanoid, karel = Pose(0.5417, 1.255, 59.4757), Pose(0.354, 0.973, 60.652)
    plain = plan(strict, humanoid, karel, sc.humanoid_goal, max_expansions=50_000)
    assert plain.exhausted
    weighted = plan(strict, humanoid, karel, sc.humanoid_goal, weight=PlannerServiceConfig().replan_weight)
    assert weighted.ok and weighted.expansions < 20_000
    assert check_plan(sc.world, strict.params, weighted, humanoid, karel, sc.humanoid_goal) == []
