"""The planner node.

Serves: ``plan_request`` (a goal, and start poses or none for "from the current
        estimates") -> a ``plan`` reply (the plan JSON of ``tandem plan --json``;
        status "ok", "no path" with the reason, or "invalid request" naming the
        broken constraint and robot); ``plan_request_executor``, the same for the
        executor alone: answered before any request waiting on the open key, with
        the whole budget ``max_seconds`` (an open request gets ``open_max_seconds``).
Flood:  at most ``open_queue`` requests wait on the open key, one more is refused
        at once (busy, counted by the runner); a request identical to the last one
        answered (the same starts, or the same estimates, and goal) within
        ``coalesce_s`` gets that answer again (``coalesced``); the heuristic towards
        the scenario's goal is never evicted by requests for other goals
        (docs/planner.md §12).
Re-plan: a request towards the goal of the plan in force is searched with weighted A*
        (``replan_weight``: a plan costing at most that times its tier's optimum, in
        thousands of expansions); the first plan, and plans for other goals, are optimal.
In:     ``humanoid_pose``, ``karel_pose`` (the current estimates).
Out:    ``plan`` (the current plan), on every new plan and every ``republish_s``.
Restart: the plan in force is kept every 2 s (``Node.keep``); a restarted
        planner publishes it at once.
Bad:    a malformed request gets an error reply (counted by the runner); planning
        never exceeds the budget (``max_seconds``, and the scenario's ``max_expansions``).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time

from services.planner.check import configuration_problems
from services.planner.config import PlannerServiceConfig
from services.planner.overlap import karel_follows
from services.planner.params import PlannerParams
from services.planner.planner import InvalidRequest, Problem, plan, release_memory
from services.planner.result import PlanResult
from services.planner.scenario import Pose, Scenario
from shared import topics
from shared.geometry import wrap_scalar
from shared.messages import PlanMsg, PlanRequest, Pose2D
from shared.node import Node

log = logging.getLogger("planner")


class PlannerNode(Node):
    def __init__(self, cfg: PlannerServiceConfig, scenario: Scenario):
        super().__init__("planner")
        self.cfg, self.goal = cfg, scenario.humanoid_goal
        self.problems = [Problem(scenario.world, params) for params in tiers(scenario.params, cfg)]
        self.latest: dict[str, Pose] = {}
        self.current: PlanMsg | None = None
        self.plans = self.publisher(topics.PLAN)
        self.subscribe(topics.HUMANOID_POSE, lambda m: self._estimate("humanoid", m), latest=True, kept=True)
        self.subscribe(topics.KAREL_POSE, lambda m: self._estimate("karel", m), latest=True, kept=True)
        self._last: tuple[tuple, float, int, PlanMsg] | None = None   # (request key, budget, when, answer)
        self.serve(topics.PLAN_REQUEST, lambda req: self.on_request(req, cfg.open_max_seconds),
                   depth=cfg.open_queue)
        self.serve(topics.PLAN_REQUEST_EXECUTOR, lambda req: self.on_request(req, cfg.max_seconds),
                   depth=4, priority=1)
        self.every(cfg.republish_s, self.republish)
        self.keep(lambda: {"plan": None if self.current is None else self.current.to_json()}, every_s=2.0)

    def start(self) -> None:
        """A restarted planner publishes the plan in force at once (the executor goes on with it); then the
        graphs and the heuristics towards the scenario's goal are built: the strictest tier's before the first
        request is answered (requests wait in the queue meanwhile), the other tiers' beside the answers, in a
        thread of their own (a request that needs one of them waits for it; none pays for them twice)."""
        plan = (self.restored or {}).get("plan")
        if plan is not None:
            self.current = PlanMsg.from_json(self.now_ns(), plan)
            self.plans.put(self.current)
            self.count("resumed")
            # again once the bus has matched the new process's publisher (a put right after it is declared
            # can be lost; matching takes some tenths of a second), before the heuristics hold the node for
            # seconds: at 0.2 s, and at 0.5 s for a slow match
            self.after(0.2, lambda: self.republish(self.now_ns()))
            self.after(0.5, lambda: (self.republish(self.now_ns()), self._pin()))
            return
        self._pin()

    def _pin(self) -> None:
        t0 = time.monotonic()
        first, *others = self.problems      # kept for good: requests for other goals never evict them
        first.pin(self.goal, self.cfg.heuristic)
        log.info("heuristics of tier 1 ready in %.1f s", time.monotonic() - t0)

        def pin_others() -> None:
            for problem in others:
                problem.pin(self.goal, self.cfg.heuristic)
            log.info("heuristics of %d tiers ready in %.1f s", len(self.problems), time.monotonic() - t0)

        threading.Thread(target=pin_others, name="planner-heuristics", daemon=True).start()

    def _estimate(self, robot: str, msg: Pose2D) -> None:
        self.latest[robot] = Pose.from_rad(*msg.pose)

    def _key(self, req: PlanRequest) -> tuple:
        """What the answer depends on: each start as given, or the estimate it falls back to, and the goal."""
        starts = tuple(tuple(given.round(6)) if (given := getattr(req, f"{robot}_start")) is not None
                       else self.latest.get(robot) for robot in ("humanoid", "karel"))
        return (*starts, tuple(req.humanoid_goal.round(6)))

    def on_request(self, req: PlanRequest, max_seconds: float | None = None) -> PlanMsg:
        """The plan for one request, with at most ``max_seconds`` of search (default: ``max_seconds``)."""
        budget = min(self.cfg.max_seconds, max_seconds or self.cfg.max_seconds)
        key, now = self._key(req), self.now_ns()
        if (self._last is not None and self._last[0] == key and self._last[1] >= budget
                and now - self._last[2] <= self.cfg.coalesce_s * 1e9):
            self.count("coalesced")
            return dataclasses.replace(self._last[3], stamp_ns=now)
        cfg = self.cfg if budget == self.cfg.max_seconds else dataclasses.replace(self.cfg, max_seconds=budget)
        result = PlanMsg.from_json(now, answer(req, self.latest, self.problems, cfg, replan=self._replans(req)))
        release_memory()               # the search's open and closed sets: back to the OS
        self._last = (key, budget, self.now_ns(), result)
        self.count("plans")
        if result.status == "ok":
            self.current = result
            self.plans.put(result)
        return result

    def _replans(self, req: PlanRequest) -> bool:
        """Whether ``req`` is a re-plan: a plan is in force, towards the same goal."""
        goal = None if self.current is None else self.current.humanoid_goal
        if goal is None:
            return False
        x, y, th = req.humanoid_goal
        return math.hypot(x - goal[0], y - goal[1]) < 1e-6 and abs(wrap_scalar(th - math.radians(goal[2]))) < 1e-6

    def republish(self, now_ns: int) -> None:
        if self.current is not None:
            self.plans.put(dataclasses.replace(self.current, stamp_ns=now_ns))


SCENARIO_TIER = 2   # the index in tiers() of the scenario's own rules (after two with margins)


def tiers(params: PlannerParams, cfg: PlannerServiceConfig) -> list[PlannerParams]:
    """The rules a request is planned under, strictest first.

    1. with margins: a clearance from obstacles, the visibility limits
       tightened and the goal tolerance narrowed, so that the imprecise
       execution of a plan (the humanoid walks along its heading, stops late)
       still keeps the thesis's limits on the real robots;
    2. with half those margins, for a team that drifted into them;
    3. the scenario's own rules;
    4. recovery: the visibility limits widened by ``recovery_*`` (still inside
       the camera's real field of view), for a team that drifted just outside
       them: its plan leads back inside, and the next re-plan is strict again.

    A plan of a looser tier (``cfg.bridge_tier`` or after it: tiers 2-4 by
    default) from a start that breaks tier 1's rules is a bridge: it is cut
    where the team keeps tier 1's rules again (see :func:`bridge`), so it
    walks no further along such a path than it must; the executor re-plans
    at its end.

    A request goes to the first tier whose rules its start satisfies; a tier
    whose search ends without a path (none exists under its rules, or its
    share of ``max_seconds`` ran out, or a margin tier's
    ``margin_max_expansions`` if set) passes the request on to the next. (From
    a start hemmed in by the margins A* can take a million expansions under a
    margin tier, seconds, where the scenario's rules take a few thousand; a
    re-plan's weighted A* takes thousands there too. The margins are worth
    keeping: without them a mission keeps its visibility constraints less of
    the time.)
    The heuristics of every tier towards the scenario's goal are built at
    start (tier 1's first, the others' beside the first answers: PlannerNode.start),
    so that no request pays for them twice.

    Every tier also bounds the true viewing angle (the marker's face seen at most
    ``cfg.view_angle_max_deg`` off its normal; the scenario's own bound if
    tighter): it is the detector's physical limit, so the recovery tier does
    not widen it, and the margin tiers tighten it by ``view_margin_deg``.
    """
    if cfg.view_angle_max_deg > 0:
        own = params.view_angle_max_deg if params.view_angle_max_deg is not None else 90.0
        params = dataclasses.replace(params, view_angle_max_deg=min(own, cfg.view_angle_max_deg))

    def margins(k: float) -> PlannerParams:
        view = params.view_angle_max_deg
        return dataclasses.replace(params, clearance_m=params.clearance_m + k * cfg.safety_margin_m,
                                   cam_fov_max_deg=params.cam_fov_max_deg - k * cfg.view_margin_deg,
                                   marker_angle_max_deg=params.marker_angle_max_deg - k * cfg.view_margin_deg,
                                   view_angle_max_deg=None if view is None else view - k * cfg.view_margin_deg,
                                   d_min_m=params.d_min_m + k * cfg.distance_margin_m,
                                   d_max_m=params.d_max_m - k * cfg.distance_margin_m,
                                   goal_tolerance_m=min(params.goal_tolerance_m, cfg.goal_tolerance_m))

    recovery = dataclasses.replace(params, cam_fov_max_deg=params.cam_fov_max_deg + cfg.recovery_angle_deg,
                                   marker_angle_max_deg=params.marker_angle_max_deg + cfg.recovery_angle_deg,
                                   d_min_m=max(0.0, params.d_min_m - cfg.recovery_distance_m),
                                   d_max_m=params.d_max_m + cfg.recovery_distance_m)
    return [margins(1.0), margins(0.5), params, recovery]


def bridge(result: PlanResult, strict: Problem, min_steps: int = 2, ends: str = "strictest") -> PlanResult:
    """``result`` cut after its first step (from the ``min_steps``-th on) whose configuration keeps
    ``strict``'s rules, if its start breaks them; unchanged otherwise (or when no such step is
    found before the last). The first step often only takes up the start's snap to the lattice (the
    executor has nothing to do), so a bridge of one step would leave the estimates where they were.
    The cost stays the whole path's (the executor's progress test compares plans to the goal).

    ``ends="first_gain"``: cut instead after the first such step that keeps one more kind of the rules
    the start broke and breaks no kind it kept (the camera–marker distance back inside the margins,
    say, while Karel is still nearer the border than they want): the re-plan from there answers under
    the strictest tier that start allows, where the rest of the bridge would have stayed at the limits
    of its own looser rules (at the thesis's start, the distance band's lower end: docs/planner.md §11).
    """
    def kinds(h: Pose, k: Pose) -> set[str]:
        return {p.kind for p in configuration_problems(strict.world, strict.params, h, k)}

    broken = kinds(result.humanoid_start, result.karel_start)
    if not broken:
        return result
    for j, step in enumerate(result.steps[:-1]):
        now = kinds(step.humanoid, step.karel) if j + 1 >= min_steps else broken
        if not now or (ends == "first_gain" and now < broken):
            log.info("a bridge: the plan is cut after step %d of %d, %s", j + 1, len(result.steps),
                     "back inside the strictest rules" if not now else f"keeping {', '.join(sorted(broken - now))} "
                     "of the strictest rules again")
            return dataclasses.replace(result, steps=result.steps[:j + 1])
    return result


WALL_CAP = 3.0       # an expansion budget's search still stops at this many times max_seconds of real time
MIN_SHARE = 1_000    # expansions an attempt gets at least


def answer(req: PlanRequest, latest: dict[str, Pose], problems: list[Problem], cfg: PlannerServiceConfig,
           replan: bool = False) -> dict:
    """The plan JSON for one request, from the first tier whose rules the start satisfies.

    A ``replan`` (a plan towards the same goal in force) searches every tier with
    weighted A* (``cfg.replan_weight``): its plan costs at most that many times the
    optimum under the rules of the tier that answers; otherwise the plan is optimal.

    The starts are estimates, a few cm off. When the start breaks the rules of
    every tier, the scenario's rules and then the recovery tier are tried once
    more from the nearest valid configuration at most ``start_snap_m`` away, a
    heading rounded the other way if it is at most ``start_snap_deg`` off
    (planner.nearest_valid); the plan's ``start`` says where it went. (A tier
    with margins never moves the start: its plan would begin farther off the
    estimate than the executor's drift tolerance allows.)
    Never raises for a bad request: an invalid start gets status "invalid request".
    """
    starts = {}
    for robot in ("humanoid", "karel"):
        given = getattr(req, f"{robot}_start")
        if given is not None:
            starts[robot] = Pose.from_rad(*given)
        elif robot in latest:
            starts[robot] = latest[robot]
        else:
            return {"status": "invalid request", "reason": f"no start for the {robot}: none given and no estimate yet"}
    gx, gy, gth = req.humanoid_goal
    goal = Pose(gx, gy, math.degrees(gth))
    attempts = [(i, p, 0.0, 0.0) for i, p in enumerate(problems)]
    if cfg.start_snap_m > 0 or cfg.start_snap_deg > 0:
        attempts += [(i, p, cfg.start_snap_m, cfg.start_snap_deg)
                     for i, p in enumerate(problems) if i >= SCENARIO_TIER]
    pool = int(cfg.max_seconds * cfg.expansions_per_s) if cfg.budget == "expansions" else None
    deadline = time.monotonic() + cfg.max_seconds * (WALL_CAP if pool is not None else 1.0)
    result, refused = None, ""
    for n, (i, problem, slack_m, slack_deg) in enumerate(attempts):
        last = n + 1 == len(attempts)
        # the budget left is shared by the attempts still to make, so that a search that cannot end under
        # strict rules (a start hemmed in by the margins) leaves some for the looser ones
        cap = cfg.margin_max_expansions if i < SCENARIO_TIER and cfg.margin_max_expansions else None
        if pool is None:
            max_s = min(max(0.1, (deadline - time.monotonic()) / (len(attempts) - n)),
                        max(0.1, deadline - time.monotonic()))
        else:
            max_s = max(0.1, deadline - time.monotonic())
            share = max(MIN_SHARE, pool // (len(attempts) - n))
            cap = share if cap is None else min(cap, share)
        try:
            result = plan(problem, starts["humanoid"], starts["karel"], goal, heuristic=cfg.heuristic,
                          max_seconds=max_s, max_expansions=cap, start_slack_m=slack_m, start_slack_deg=slack_deg,
                          weight=cfg.replan_weight if replan else 1.0)
            if pool is not None:
                pool = max(0, pool - result.expansions)
        except InvalidRequest as exc:
            refused = str(exc)
            log.warning("tier %d%s: %s%s", i + 1, " from a moved start" if slack_m or slack_deg else "", exc,
                        "" if last else "; trying looser rules")
            continue
        if result.status == "ok":
            break
        log.warning("%s under tier %d; trying looser rules", result.reason or result.status, i + 1)
    if result is None:
        return {"status": "invalid request", "reason": refused}
    if result.ok and i + 1 >= cfg.bridge_tier:
        result = bridge(result, problems[0], ends=cfg.bridge_ends)
    log.info("plan: %s, cost %s, %d expansions, %.2f s, tier %d, weight %g", result.status, result.cost,
             result.expansions, result.seconds, i + 1, result.weight)
    out = result.to_json() | {"tier": i + 1}     # the tier that answered (tiers(): 1 the strictest)
    if result.ok:                          # where Karel may follow the humanoid, under the plan's own rules
        out["concurrent"] = karel_follows(problem.world, problem.params, result)
    return out
