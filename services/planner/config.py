"""Config of the planner service (``[services.planner]``), units in the names.

The map and the planner parameters come from the scenario file (its
``[planner]`` table overrides services.planner.params.PlannerParams).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

from shared.config import NonNegative, NonNegativeInt, Positive, PositiveInt, Range


@dataclass(frozen=True)
class PlannerServiceConfig:
    scenario: str = ""                      # scenario file; "" = the deployment's [run] scenario
    heuristic: Literal["team", "euclidean"] = "team"
    max_seconds: Positive = 5.0                # time budget of one plan request
    # "expansions": the budget counts search expansions, max_seconds x expansions_per_s (the rate of a 2-core
    # laptop), so a plan does not depend on the machine's speed or load (the simulation clock's runs are
    # reproducible, docs/clock.md); the wall clock then only stops a search at 3 x max_seconds.
    # "seconds": the budget is real time
    budget: Literal["expansions", "seconds"] = "expansions"
    expansions_per_s: PositiveInt = 100_000
    republish_s: Positive = 1.0                # the current plan is re-published this often
    open_max_seconds: Positive = 2.0           # budget of a request on the open key (plan/request; the executor's
                                            # key gets max_seconds): bounds the executor's wait behind one
    open_queue: PositiveInt = 8                # requests waiting on the open key; one more is refused (busy)
    coalesce_s: NonNegative = 2.0              # a request identical to the last one answered this recently gets
                                            # that answer again, with no new search (0: never)
    safety_margin_m: NonNegative = 0.08           # clearance kept from obstacles (> the executor's 5 cm drift tolerance)
    view_margin_deg: Annotated[float, Range(ge=0, lt=45)] = 5.0            # field of view and marker angle planned this much inside the limits
    view_angle_max_deg: Annotated[float, Range(ge=0, lt=90)] = 60.0         # every tier: the marker's face seen at most this far off
                                            # its normal (0: the scenario's rule only); the detector's
                                            # demonstrated limit minus a margin (bench/bench_view_angle.py)
    distance_margin_m: Annotated[float, Range(ge=0, lt=0.2)] = 0.02         # the distance band planned this much inside on both sides
    goal_tolerance_m: Positive = 0.03          # plans end this close to the goal (the executor adds its own)
    margin_max_expansions: NonNegativeInt = 0    # > 0: a margin tier gives up after this many expansions and
                                            # passes the request on (0: only its share of the budget). Before
                                            # replan_weight, 10 000 cut scenario 1's re-plan p95 from ~2 s to 0.7 s
                                            # but its mission then planned at the scenario's own limits: visibility
                                            # held 93 %
    replan_weight: Annotated[float, Range(ge=1, le=2)] = 1.05   # a re-plan (a plan in force, the same goal) is
                                            # weighted A*: its cost at most this times its tier's optimum, found in
                                            # thousands of expansions where A* takes up to a million (1: optimal)
    recovery_angle_deg: NonNegative = 8.0         # recovery tier: field of view and marker angle widened by this
    recovery_distance_m: NonNegative = 0.04       # ... and the distance band by this on both sides
    bridge_tier: Annotated[int, Range(ge=2, le=4)] = 2   # a plan of this tier or a looser one, from a start that
                                            # breaks tier 1's rules, is a bridge (node.bridge; 2: half the
                                            # margins' plans too, 3: only the scenario's rules and recovery)
    bridge_ends: Literal["strictest", "first_gain"] = "strictest"   # a bridge is cut where the team keeps every
                                            # rule of tier 1 again, or (first_gain) where it keeps one more of those
                                            # its start broke and breaks no other (node.bridge)
    start_snap_m: Annotated[float, Range(ge=0, le=0.5)] = 0.04              # an estimated start that breaks a rule moves to the nearest valid one, at most this
                                            # (below the executor's drift_pos_m, or the plan's first step is drift)
    start_snap_deg: Annotated[float, Range(ge=0, lt=45)] = 10.0            # ... and a heading between two lattice headings may round the other way
                                            # if this close (below the executor's drift_heading_deg)


CONFIG = PlannerServiceConfig
