"""Optimality: on random small maps, A* with the team heuristic finds the same cost as an
exhaustive uniform-cost search on the same discretization, and as a reference search
written only from the checker's rules (so it shares no successor code with the planner)."""

from __future__ import annotations

import heapq
import math
from array import array

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from services.planner import PlannerParams, Pose, Problem, WorldMap, check_plan, plan
from services.planner.actions import ACTIONS
from services.planner.check import configuration_problems, straight_step, transition_problems
from services.planner.search import astar
from shared.maps import Obstacle

SIDE_M = 1.2
STEP_M = 0.1
ROW_M = STEP_M * math.sqrt(3) / 2


def lattice_xy(i: int, j: int) -> tuple[float, float]:
    """The triangular lattice point (docs/planner.md §2) in row j, i spacings from x = 0 in that row's parity."""
    return (i + (j % 2) / 2) * STEP_M, j * ROW_M


def near_lattice_xy(x: float, y: float) -> tuple[float, float]:
    """A lattice point near (x, y): in the nearest row, the nearest point of that row."""
    j = round(y / ROW_M)
    return lattice_xy(round(x / STEP_M - (j % 2) / 2), j)


@st.composite
def small_problems(draw, step_deg: float = 30.0):
    """A 1.2 m × 1.2 m map with one random box, a valid start and a goal on the lattice."""
    cells, rows = round(SIDE_M / STEP_M), math.floor(SIDE_M / ROW_M)
    x0 = draw(st.integers(0, cells - 2)) / 10
    y0 = draw(st.integers(0, cells - 2)) / 10
    w, h = draw(st.integers(1, 5)) / 10, draw(st.integers(1, 5)) / 10
    box = Obstacle("B", x0, min(SIDE_M, x0 + w), y0, min(SIDE_M, y0 + h))
    world = WorldMap(0.0, SIDE_M, 0.0, SIDE_M, "small", (box,))
    params = PlannerParams(step_m=STEP_M, step_deg=step_deg, K2=draw(st.sampled_from([1.0, 3.0])),
                           K5=draw(st.sampled_from([1.0, 3.0])), max_expansions=200_000)
    heading = draw(st.integers(0, round(360 / step_deg) - 1)) * step_deg
    hx, hy = lattice_xy(draw(st.integers(1, cells - 1)), draw(st.integers(1, rows - 1)))
    back = draw(st.sampled_from([0.3, 0.4, 0.5]))
    kx, ky = near_lattice_xy(hx - back * math.cos(math.radians(heading)), hy - back * math.sin(math.radians(heading)))
    humanoid, karel = Pose(hx, hy, heading), Pose(kx, ky, heading + draw(st.sampled_from([0.0, step_deg, -step_deg])))
    gx, gy = lattice_xy(draw(st.integers(1, cells - 1)), draw(st.integers(1, rows - 1)))
    goal = Pose(gx, gy, draw(st.integers(0, round(360 / step_deg) - 1)) * step_deg)
    assume(world.contains(kx, ky) and not configuration_problems(world, params, humanoid, karel))
    assume(world.arena().disc_free(goal.x_m, goal.y_m, params.humanoid_radius_m))   # infeasible goals: elsewhere
    return world, params, humanoid, karel, goal


def solve(world, params, humanoid, karel, goal, heuristic):
    problem = Problem(world, params)
    result = plan(problem, humanoid, karel, goal, heuristic=heuristic)
    assert check_plan(world, params, result, humanoid, karel, goal) == []
    assert result.reason == "" or not result.reason.startswith("budget")
    return result


SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.filter_too_much,
                                                                           HealthCheck.too_slow])


@SETTINGS
@given(small_problems())
def test_team_astar_cost_equals_uniform_cost_search(case):
    team = solve(*case, "team")
    ucs = solve(*case, "zero")
    euclid = solve(*case, "euclidean")
    assert team.status == ucs.status == euclid.status
    if team.ok:
        assert team.cost == pytest.approx(ucs.cost, abs=1e-9)
        assert euclid.cost == pytest.approx(ucs.cost, abs=1e-9)
        assert team.expansions <= ucs.expansions


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(small_problems(step_deg=60.0))
def test_team_astar_cost_equals_uniform_cost_search_at_60_degrees(case):
    team, ucs = solve(*case, "team"), solve(*case, "zero")
    assert team.status == ucs.status
    if team.ok:
        assert team.cost == pytest.approx(ucs.cost, abs=1e-9)


def reference_cost(world, params, humanoid, karel, goal) -> float | None:
    """Dijkstra over float poses, its moves and validity from check.py alone."""
    def key(h: Pose, k: Pose):
        return tuple(round(v, 6) for v in (h.x_m, h.y_m, h.theta_deg % 360, k.x_m, k.y_m, k.theta_deg % 360))

    def moved(pose: Pose, move: str) -> Pose:
        if move.startswith("turn"):
            return Pose(pose.x_m, pose.y_m, pose.theta_deg + (-params.step_deg if move == "turn_right" else params.step_deg))
        dx, dy = straight_step(pose.theta_deg, params)
        sign = 1 if move == "forward" else -1
        return Pose(round(pose.x_m + sign * dx, 9), round(pose.y_m + sign * dy, 9), pose.theta_deg)

    goal_heading = round(goal.theta_deg / params.step_deg) * params.step_deg
    best = {key(humanoid, karel): 0.0}
    heap = [(0.0, 0, humanoid, karel)]
    tie = 0
    while heap:
        g, _, h, k = heapq.heappop(heap)
        if g > best[key(h, k)] + 1e-12:
            continue
        if math.hypot(h.x_m - goal.x_m, h.y_m - goal.y_m) <= params.goal_tolerance_m + 1e-6 \
                and abs((h.theta_deg - goal_heading + 180) % 360 - 180) < 1e-6:
            return g
        for action in ACTIONS:
            robot, _, move = action.partition("_")
            h2, k2 = (moved(h, move), k) if robot == "humanoid" else (h, moved(k, move))
            if not world.contains(h2.x_m, h2.y_m) or not world.contains(k2.x_m, k2.y_m):
                continue
            if configuration_problems(world, params, h2, k2):
                continue
            problems, cost = transition_problems(world, params, action, h, k, h2, k2)
            if problems:
                continue
            if g + cost < best.get(key(h2, k2), math.inf) - 1e-12:
                best[key(h2, k2)] = g + cost
                tie += 1
                heapq.heappush(heap, (g + cost, tie, h2, k2))
    return None


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(small_problems())
def test_team_astar_cost_equals_an_independent_reference_search(case):
    team = solve(*case, "team")
    reference = reference_cost(*case)
    assert (team.cost is None) == (reference is None), team.reason
    if reference is not None:
        assert team.cost == pytest.approx(reference, abs=1e-6)


def fixed_case():
    """A case where an inflated heuristic costs dearly: (world, params, humanoid, karel, goal), its problem and
    its optimal plan."""
    world = WorldMap(0.0, SIDE_M, 0.0, SIDE_M, "small", (Obstacle("B", 0.3, 0.5, 1.0, 1.2),))
    params = PlannerParams(step_m=STEP_M, step_deg=30.0, K5=3.0)
    humanoid, karel = Pose(*lattice_xy(3, 2), 270.0), Pose(*lattice_xy(3, 7), 270.0)
    goal = Pose(*lattice_xy(9, 5), 0.0)
    problem = Problem(world, params)
    return (world, params, humanoid, karel, goal), problem, plan(problem, humanoid, karel, goal)


def test_the_oracle_catches_an_inadmissible_heuristic():
    """The comparisons above have teeth: with 3·h (inadmissible) A* returns a dearer plan here."""
    (world, params, humanoid, karel, goal), problem, optimal = fixed_case()
    assert optimal.ok and optimal.cost == pytest.approx(reference_cost(world, params, humanoid, karel, goal))
    h_h, h_k, goal_mask = problem.heuristic(goal, "team")
    graph, lat = problem.graph, problem.graph.lattice
    inflated = [array("q", (min(3 * v, 2 ** 50) for v in table)) for table in (h_h, h_k)]
    greedy = astar(graph, graph.encode(lat.snap(humanoid), lat.snap(karel)), *inflated, goal_mask, 10**6, math.inf)
    assert greedy.path is not None and greedy.cost_units * 1e-9 > optimal.cost + 0.1


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(small_problems(), st.sampled_from([1.05, 1.5, 3.0]))
def test_weighted_astar_finds_a_valid_plan_within_its_bound(case, weight):
    """Weighted A* (a re-plan's search, docs/planner.md §11): a plan where A* finds one, no dearer than
    ``weight`` times the optimum, and valid by the checker."""
    world, params, humanoid, karel, goal = case
    problem = Problem(world, params)
    optimal = plan(problem, humanoid, karel, goal)
    weighted = plan(problem, humanoid, karel, goal, weight=weight)
    assert check_plan(world, params, weighted, humanoid, karel, goal) == []
    assert weighted.status == optimal.status and weighted.weight == weight and optimal.weight == 1.0
    if optimal.ok:
        assert optimal.cost - 1e-9 <= weighted.cost <= weight * optimal.cost + 1e-6


def test_a_weight_buys_fewer_expansions_with_a_dearer_plan_inside_its_bound():
    """The bound has teeth: on the fixed case above a weight of 3 returns a dearer plan, after fewer
    expansions, and a weight below 1 is refused."""
    (world, params, humanoid, karel, goal), problem, optimal = fixed_case()
    weighted = plan(problem, humanoid, karel, goal, weight=3.0)
    assert check_plan(world, params, weighted, humanoid, karel, goal) == []
    assert optimal.cost + 0.1 < weighted.cost <= 3.0 * optimal.cost
    assert weighted.expansions < optimal.expansions
    with pytest.raises(ValueError, match="weight must be at least 1"):
        plan(problem, humanoid, karel, goal, weight=0.9)
