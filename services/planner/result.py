"""What the planner returns: a status, the plan's steps and the search's figures."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from services.planner.scenario import Pose


@dataclass(frozen=True)
class Step:
    """One team action and the two robots' poses after it (world frame W, metres, degrees)."""
    action: str          # "humanoid_forward", ..., "karel_turn_left" (team.ACTIONS)
    humanoid: Pose
    karel: Pose

    @property
    def robot(self) -> str:
        return self.action.split("_", 1)[0]


@dataclass(frozen=True)
class PlanResult:
    status: str                      # "ok" | "no path"
    reason: str                      # why there is no path; "" when ok
    cost: float | None               # sum of the thesis step costs (3.8); None without a path
    expansions: int
    seconds: float                   # wall time of the whole plan() call
    humanoid_start: Pose             # the lattice poses the plan starts from
    karel_start: Pose
    humanoid_goal: Pose              # as requested
    steps: tuple[Step, ...] = ()
    heuristic: str = "team"
    reopened: int = 0                # closed nodes reached again more cheaply (0 for a consistent h)
    timing_s: dict[str, float] = field(default_factory=dict)   # graph, heuristic, search
    exhausted: bool = False          # "no path" because the budget ran out (a path may exist; ask again)
    weight: float = 1.0              # the search's weight: the cost is at most this times the optimum (1: optimal)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def steps_per_robot(self) -> dict[str, int]:
        counts = {"humanoid": 0, "karel": 0}
        for step in self.steps:
            counts[step.robot] += 1
        return counts

    @classmethod
    def from_json(cls, plan: dict[str, Any]) -> PlanResult:
        """The result of a plan JSON (``to_json``'s, or the plan message's ``PlanMsg.to_json``), for the checker."""
        start = plan.get("start") or {}
        none = Pose(math.nan, math.nan, math.nan)

        def pose(p: Any) -> Pose:
            return none if p is None else Pose(*map(float, p))
        return cls(str(plan["status"]), str(plan.get("reason") or ""), plan.get("cost"), int(plan.get("expansions", 0)),
                   float(plan.get("seconds", 0.0)), pose(start.get("humanoid")), pose(start.get("karel")),
                   pose((plan.get("goal") or {}).get("humanoid")),
                   tuple(Step(s["action"], pose(s["humanoid"]), pose(s["karel"])) for s in plan.get("steps") or ()),
                   str(plan.get("heuristic", "team")), exhausted=bool(plan.get("exhausted", False)),
                   weight=float(plan.get("weight") or 1.0))

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-able data: status, cost, expansions, seconds, reason, steps, steps_per_robot, ..."""
        return {
            "status": self.status,
            "reason": self.reason,
            "cost": self.cost,
            "expansions": self.expansions,
            "seconds": round(self.seconds, 4),
            "heuristic": self.heuristic,
            "exhausted": self.exhausted,
            "weight": self.weight,
            "steps_per_robot": self.steps_per_robot(),
            "start": {"humanoid": self.humanoid_start.as_list(), "karel": self.karel_start.as_list()},
            "goal": {"humanoid": self.humanoid_goal.as_list()},
            "steps": [{"action": s.action, "humanoid": s.humanoid.as_list(), "karel": s.karel.as_list()}
                      for s in self.steps],
        }
