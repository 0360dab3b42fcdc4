"""plan(): the planner's entry point, from poses to a PlanResult (docs/thesis.md §7).

Pure: no bus, no clock except the time budget. ``Problem`` holds what depends
only on the map and the parameters (the team graph) and, per goal, the goal
sets and heuristics, so that re-planning towards the same goal is cheap.
"""

from __future__ import annotations

import logging
import time
from array import array
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np

from services.planner.actions import ACTIONS
from services.planner.grouping import group_moves
from services.planner.heuristic import INF, SoloCostToGo, chains_of, euclidean_lower_bound, to_lookup
from services.planner.lattice import EPS_M
from services.planner.params import PlannerParams
from services.planner.result import PlanResult, Step
from services.planner.scenario import Pose, Scenario
from services.planner.search import astar
from services.planner.shapes import segment_meets_rect
from services.planner.team import TeamGraph
from shared.errors import TandemError
from shared.maps import WorldMap

log = logging.getLogger(__name__)

Heuristic = Literal["team", "euclidean", "zero"]
KEEP_GOALS = 4              # heuristics kept per Problem, the most recent goals


class InvalidRequest(TandemError):
    """A plan request that cannot be planned at all: a start pose breaks a constraint."""


@dataclass(frozen=True)
class GoalSets:
    """Lattice states (bool arrays of shape (nx, ny, nt)) that end a plan."""
    humanoid: np.ndarray     # humanoid within the tolerance at the goal heading, with room for Karel
    karel: np.ndarray        # Karel states that fit at least one of those


class Problem:
    """A map and planner parameters, and what the planner derives from them.

    The team graph and the solo cost-to-go solvers are built on first use;
    goal sets and heuristics are cached per goal and heuristic kind (the
    KEEP_GOALS most recent), so re-planning towards the same goal skips them.
    """

    def __init__(self, world: WorldMap, params: PlannerParams):
        self.world, self.params = world, params
        self._heuristics: dict[tuple[Pose, str], tuple[array, array, bytes]] = {}

    @classmethod
    def of(cls, scenario: Scenario) -> Problem:
        return cls(scenario.world, scenario.params)

    @cached_property
    def graph(self) -> TeamGraph:
        return TeamGraph(self.world, self.params)

    @cached_property
    def solvers(self) -> tuple[SoloCostToGo, SoloCostToGo]:
        chains = chains_of(self.graph.lattice)
        return (SoloCostToGo(self.graph.humanoid.space, self.graph.humanoid.costs, chains),
                SoloCostToGo(self.graph.karel.space, self.graph.karel.costs, chains))

    def goal_sets(self, goal: Pose) -> GoalSets:
        """The humanoid's goal states and the Karel states that can watch it there."""
        g, lat, p = self.graph, self.graph.lattice, self.params
        x, y = lat.grid()
        near = np.hypot(x - goal.x_m, y - goal.y_m) <= p.goal_tolerance_m + EPS_M
        t_goal = lat.snap(goal) % lat.nt
        humanoid = np.zeros((lat.nx, lat.ny, lat.nt), dtype=bool)
        karel = np.zeros_like(humanoid)
        table = np.frombuffer(g.pairs.ok, dtype=np.uint8).reshape(g.pairs.width, g.pairs.width, lat.nt, lat.nt)
        dxi, dyi, tr = np.nonzero(table[:, :, t_goal, :])
        dx, dy = dxi - g.pairs.radius, dyi - g.pairs.radius
        camera_dx = p.camera_offset_m * np.cos(np.array(lat.heading_rad))[tr]
        camera_dy = p.camera_offset_m * np.sin(np.array(lat.heading_rad))[tr]
        for hi, hj in zip(*np.nonzero(near & g.humanoid.space.free), strict=True):
            ki, kj = hi - dx, hj - dy
            inside = (ki >= 0) & (ki < lat.nx) & (kj >= 0) & (kj < lat.ny)
            ki, kj, kt = ki[inside], kj[inside], tr[inside]
            fits = g.karel.space.free[ki, kj]
            cx, cy = lat.xs[ki] + camera_dx[inside], lat.ys[kj] + camera_dy[inside]
            for o in self.world.obstacles:
                fits &= ~segment_meets_rect(cx, cy, lat.xs[hi], lat.ys[hj],
                                            (o.x_min_m - EPS_M, o.x_max_m + EPS_M, o.y_min_m - EPS_M, o.y_max_m + EPS_M))
            if fits.any():
                humanoid[hi, hj, t_goal] = True
                karel[ki[fits], kj[fits], kt[fits]] = True
        return GoalSets(humanoid, karel)

    def heuristic(self, goal: Pose, kind: Heuristic) -> tuple[array, array, bytes]:
        """(h_humanoid, h_karel, goal mask) as flat lookups indexed by lattice state."""
        key = (goal, kind)
        if key not in self._heuristics:
            if len(self._heuristics) >= KEEP_GOALS:        # ~25 MB each at the thesis resolution
                del self._heuristics[next(iter(self._heuristics))]
            sets = self.goal_sets(goal)
            zeros = np.zeros(sets.humanoid.shape, dtype=np.int64)
            if kind == "team":
                solve_h, solve_k = self.solvers
                h_h, h_k = solve_h.solve(sets.humanoid), solve_k.solve(sets.karel)
            elif kind == "euclidean":
                per_metre = min(self.params.K1, self.params.K2)
                h_h = euclidean_lower_bound(self.graph.lattice, (goal.x_m, goal.y_m), self.params.goal_tolerance_m,
                                            per_metre)
                h_k = zeros
            elif kind == "zero":
                h_h = h_k = zeros
            else:
                raise ValueError(f"unknown heuristic {kind!r} (team, euclidean, zero)")
            self._heuristics[key] = (to_lookup(h_h), to_lookup(h_k), bytes(sets.humanoid.ravel()))
        return self._heuristics[key]


def plan(problem: Problem, humanoid_start: Pose, karel_start: Pose, humanoid_goal: Pose,
         heuristic: Heuristic = "team", max_expansions: int | None = None,
         max_seconds: float | None = None) -> PlanResult:
    """Plan the team from the start poses until the humanoid reaches ``humanoid_goal``.

    Poses are in the world frame W (metres, degrees). Start poses are snapped to
    the nearest lattice pose. Raises InvalidRequest when a start pose is outside
    the map or breaks a constraint; an infeasible or unreachable goal or an
    exhausted budget gives status "no path" with the reason. The budgets
    default to the parameters' max_expansions and max_seconds; the time
    budget counts the whole call (building the graph and the heuristics too).
    """
    watch = _Stopwatch()
    params = problem.params
    deadline = watch.start + (params.max_seconds if max_seconds is None else max_seconds)
    for name, pose in (("humanoid", humanoid_start), ("karel", karel_start)):
        if not problem.world.contains(pose.x_m, pose.y_m):
            raise InvalidRequest(f"start invalid: {name} at ({pose.x_m:g}, {pose.y_m:g}) is outside the "
                                 f"{problem.world.describe()}")
    graph = problem.graph
    lat = graph.lattice
    h0, k0 = lat.snap(humanoid_start), lat.snap(karel_start)
    broken = graph.violations(h0, k0)
    if broken:
        raise InvalidRequest("start invalid: " + "; ".join(broken))
    watch.lap("graph")

    outcome = None
    if not problem.world.contains(humanoid_goal.x_m, humanoid_goal.y_m):
        reason = (f"goal infeasible: ({humanoid_goal.x_m:g}, {humanoid_goal.y_m:g}) is outside the "
                  f"{problem.world.describe()}")
    else:
        h_humanoid, h_karel, goal_mask = problem.heuristic(humanoid_goal, heuristic)
        watch.lap("heuristic")
        if 1 not in goal_mask:
            reason = _goal_infeasible(problem, humanoid_goal)
        elif h_humanoid[h0] >= INF or h_karel[k0] >= INF:
            reason = (f"goal unreachable: the {'humanoid' if h_humanoid[h0] >= INF else 'Karel'} alone "
                      f"cannot reach it from its start")
        else:
            budget = params.max_expansions if max_expansions is None else max_expansions
            outcome = astar(graph, graph.encode(h0, k0), h_humanoid, h_karel, goal_mask, budget, deadline)
            watch.lap("search")
            reason = outcome.reason
            if outcome.path is not None and params.group_moves:
                outcome.path = group_moves(graph, h0, k0, outcome.path)
                watch.lap("grouping")
    steps: list[Step] = []
    cost = None
    if outcome is not None and outcome.path is not None:
        cost, s = 0.0, graph.encode(h0, k0)
        for action, s2 in outcome.path:
            cost += graph.action_cost(action, *graph.decode(s))
            h, k = graph.decode(s2)
            steps.append(Step(ACTIONS[action], lat.pose(h), lat.pose(k)))
            s = s2
    else:
        log.info("no path: %s", reason)
    return PlanResult("no path" if reason else "ok", reason, cost,
                      outcome.expansions if outcome else 0, watch.total(), lat.pose(h0), lat.pose(k0),
                      humanoid_goal, tuple(steps), heuristic, outcome.reopened if outcome else 0, watch.laps)


def plan_scenario(scenario: Scenario, problem: Problem | None = None, **options) -> PlanResult:
    """plan() for a loaded scenario; ``options`` as for plan()."""
    problem = problem or Problem.of(scenario)
    return plan(problem, scenario.humanoid_start, scenario.karel_start, scenario.humanoid_goal, **options)


class _Stopwatch:
    """Wall time of one plan() call and of its phases, in seconds."""

    def __init__(self) -> None:
        self.start = self._mark = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, phase: str) -> None:
        now = time.perf_counter()
        self.laps[phase], self._mark = now - self._mark, now

    def total(self) -> float:
        return time.perf_counter() - self.start


def _goal_infeasible(problem: Problem, goal: Pose) -> str:
    lat, p = problem.graph.lattice, problem.params
    x, y = lat.grid()
    near = np.hypot(x - goal.x_m, y - goal.y_m) <= p.goal_tolerance_m + EPS_M
    where = f"within {p.goal_tolerance_m:g} m of ({goal.x_m:g}, {goal.y_m:g}) at heading {goal.theta_deg:g}°"
    if not (near & problem.graph.humanoid.space.free).any():
        return f"goal infeasible: no humanoid pose {where} is free of obstacles and the map border"
    return f"goal infeasible: no valid place for Karel to watch the humanoid {where}"
