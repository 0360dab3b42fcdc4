"""plan(): the planner's entry point, from poses to a PlanResult (docs/thesis.md §7).

Pure: no bus, no clock except the time budget. ``Problem`` holds what depends
only on the map and the parameters (the team graph) and, per goal, the goal
sets and heuristics, so that re-planning towards the same goal is cheap.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import math
import threading
import time
from array import array
from dataclasses import dataclass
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

    The team graph is built on first use; goal sets and heuristics are
    cached per goal and heuristic kind (the KEEP_GOALS most recent), so
    re-planning towards the same goal skips them. The solo cost-to-go solvers
    are built for each new goal and dropped after it (~80 MB a tier at the
    thesis resolution, for a few tenths of a second to rebuild).
    """

    def __init__(self, world: WorldMap, params: PlannerParams):
        self.world, self.params = world, params
        self._heuristics: dict[tuple, tuple[array, array, bytes]] = {}
        self._pinned: set[tuple] = set()
        self._lock = threading.RLock()     # the graph and the heuristics are built once, by whichever thread asks
        self._graph: TeamGraph | None = None

    @classmethod
    def of(cls, scenario: Scenario) -> Problem:
        return cls(scenario.world, scenario.params)

    @property
    def graph(self) -> TeamGraph:
        if self._graph is None:
            with self._lock:
                if self._graph is None:
                    self._graph = TeamGraph(self.world, self.params)
        return self._graph

    def solvers(self) -> tuple[SoloCostToGo, SoloCostToGo]:
        """The humanoid's and Karel's solo cost-to-go solvers on this map."""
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
            cx, cy = x[ki, kj] + camera_dx[inside], y[ki, kj] + camera_dy[inside]
            for o in self.world.obstacles:
                fits &= ~segment_meets_rect(cx, cy, x[hi, hj], y[hi, hj],
                                            (o.x_min_m - EPS_M, o.x_max_m + EPS_M, o.y_min_m - EPS_M, o.y_max_m + EPS_M))
            if fits.any():
                humanoid[hi, hj, t_goal] = True
                karel[ki[fits], kj[fits], kt[fits]] = True
        return GoalSets(humanoid, karel)

    def pin(self, goal: Pose, kind: Heuristic) -> None:
        """Build and keep the heuristic towards ``goal`` for good (requests for other goals never evict it)."""
        with self._lock:
            self.heuristic(goal, kind)
            self._pinned.add(_goal_key(goal, kind))

    def heuristic(self, goal: Pose, kind: Heuristic) -> tuple[array, array, bytes]:
        """(h_humanoid, h_karel, goal mask) as flat lookups indexed by lattice state (a request waits here
        while another thread builds them)."""
        with self._lock:
            return self._heuristic(goal, kind)

    def _heuristic(self, goal: Pose, kind: Heuristic) -> tuple[array, array, bytes]:
        key = _goal_key(goal, kind)
        if key not in self._heuristics:
            if len(self._heuristics) >= KEEP_GOALS:        # ~25 MB each at the thesis resolution
                oldest = next((k for k in self._heuristics if k not in self._pinned), None)
                if oldest is not None:
                    del self._heuristics[oldest]
            sets = self.goal_sets(goal)
            if kind == "team":
                solve_h, solve_k = self.solvers()
                h_h, h_k = solve_h.solve(sets.humanoid), solve_k.solve(sets.karel)
            elif kind == "euclidean":
                per_metre = min(self.params.K1, self.params.K2)
                h_h = euclidean_lower_bound(self.graph.lattice, (goal.x_m, goal.y_m), self.params.goal_tolerance_m,
                                            per_metre)
                h_k = np.zeros(sets.humanoid.shape, dtype=np.int64)
            elif kind == "zero":
                h_h = h_k = np.zeros(sets.humanoid.shape, dtype=np.int64)
            else:
                raise ValueError(f"unknown heuristic {kind!r} (team, euclidean, zero)")
            self._heuristics[key] = (to_lookup(h_h), to_lookup(h_k), bytes(sets.humanoid.ravel()))
            del h_h, h_k, sets
            release_memory()
        return self._heuristics[key]


def _goal_key(goal: Pose, kind: Heuristic) -> tuple:
    """A goal as the heuristics are kept by: to the µm and µ°, so that a goal sent in radians (the bus) finds
    the one built from degrees (the scenario): degrees(radians(60)) is 59.99999999999999."""
    return round(goal.x_m, 6), round(goal.y_m, 6), round(goal.theta_deg, 6) % 360.0, kind


def release_memory() -> None:
    """Give the heap's freed pages back to the OS (glibc's malloc_trim; a no-op elsewhere).

    The solvers and the search free hundreds of MB of small and mid-sized
    blocks that glibc would otherwise keep in the process.
    """
    try:
        ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def plan(problem: Problem, humanoid_start: Pose, karel_start: Pose, humanoid_goal: Pose,
         heuristic: Heuristic = "team", max_expansions: int | None = None,
         max_seconds: float | None = None, start_slack_m: float = 0.0, start_slack_deg: float = 0.0,
         weight: float = 1.0) -> PlanResult:
    """Plan the team from the start poses until the humanoid reaches ``humanoid_goal``.

    Poses are in the world frame W (metres, degrees). Start poses are snapped to
    the nearest lattice pose; when that configuration breaks a rule and
    ``start_slack_m`` > 0 (start poses that are estimates, a few cm off), the
    valid configuration nearest to it with each robot at most ``start_slack_m``
    from its pose and its heading at most ``start_slack_deg`` off is the start
    instead (:func:`nearest_valid`).
    ``weight`` > 1: weighted A* (search.astar), a plan costing at most ``weight``
    times the optimum instead of the optimum, usually found much sooner.
    Raises InvalidRequest when a start pose is outside the map or no such start
    exists; an infeasible or unreachable goal or an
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
        near = nearest_valid(graph, humanoid_start, karel_start, start_slack_m, start_slack_deg)
        if near is None:
            raise InvalidRequest("start invalid: " + "; ".join(broken))
        h0, k0 = near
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
            outcome = astar(graph, graph.encode(h0, k0), h_humanoid, h_karel, goal_mask, budget, deadline, weight)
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
                      humanoid_goal, tuple(steps), heuristic, outcome.reopened if outcome else 0, watch.laps,
                      exhausted=bool(outcome and outcome.exhausted), weight=weight)


def nearest_valid(graph: TeamGraph, humanoid: Pose, karel: Pose, slack_m: float,
                  slack_deg: float = 0.0) -> tuple[int, int] | None:
    """The valid configuration nearest to the two poses, each robot moved at most ``slack_m``, or None.

    Each robot's heading is its nearest lattice heading, or, where no position
    within the slack is valid with those, the other lattice heading beside its
    pose's if that is at most ``slack_deg`` off (a heading between two lattice
    headings is rounded the other way; the executor's alignment turns the
    robot). Nearest: fewest headings rounded the other way, then the least sum
    of the two squared displacements from the snapped positions (ties: the
    humanoid moves less). An estimated start a few cm inside a wall, the other
    robot or a visibility limit thus becomes a start the rules allow, no
    farther off than the localization error it stands for.
    """
    lat = graph.lattice
    # axial offsets (di, dj) within the slack, nearest first; |offset|² = (di² + di·dj + dj²)·L²
    reach = (slack_m / lat.step_m) ** 2 + 1e-9
    r = int(math.floor(slack_m / lat.row_m + 1e-9))
    offsets = sorted((di * di + di * dj + dj * dj, di, dj) for di in range(-r, r + 1) for dj in range(-r, r + 1)
                      if di * di + di * dj + dj * dj <= reach)

    def headings(pose: Pose) -> list[int]:
        x = pose.theta_deg / lat.params.step_deg
        near, other = round(x), (math.floor(x) if round(x) > x else math.ceil(x))
        out = [near % lat.nt]
        if other != near and abs(x - other) * lat.params.step_deg <= slack_deg + 1e-9:
            out.append(other % lat.nt)
        return out

    def cells(pose: Pose, t: int, space) -> list[tuple[int, int]]:
        i, j, _ = lat.decode(lat.snap(pose))
        return [(q, lat.encode(i + di, j + dj, t)) for q, di, dj in offsets
                if 0 <= i + di < lat.nx and 0 <= j + dj < lat.ny and space.free[i + di, j + dj]]

    h_headings, k_headings = headings(humanoid), headings(karel)
    combos = sorted(((th, tk) for th in h_headings for tk in k_headings),
                    key=lambda c: (c[0] != h_headings[0]) + (c[1] != k_headings[0]))
    for th, tk in combos:
        best = None
        karel_cells = cells(karel, tk, graph.karel.space)
        for dh, h2 in cells(humanoid, th, graph.humanoid.space):
            if best is not None and dh >= best[0][0]:
                break
            for dk, k2 in karel_cells:             # nearest first: the first valid one is this h2's best
                if best is not None and (dh + dk, dh) >= best[0]:
                    break
                if not graph.violations(h2, k2):
                    best = ((dh + dk, dh), (h2, k2))
                    break
        if best is not None:
            return best[1]
    return None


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
