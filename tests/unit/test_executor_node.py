"""The executor node on the LocalBus: it asks the planner without blocking, runs the plan, re-plans on drift,
and asks again when the planner does not answer a re-plan."""

from __future__ import annotations

import math

import numpy as np

from services.executor.config import ExecutorConfig, ExecutorServiceConfig
from services.executor.node import ExecutorNode
from shared import topics
from shared.localbus import LocalBus
from shared.messages import PlanMsg, Pose2D, Status
from shared.models import Models
from shared.node import Node, Refused
from shared.scenario import Pose

H0, K0 = (2.0, 1.5, 0.0), (1.6, 1.5, 0.0)


class FakePlanner(Node):
    """Answers with a five-step walk; refuses every request after the first ``answers``."""

    def __init__(self, answers: int):
        super().__init__("planner")
        self.answers, self.requests = answers, []
        self.serve(topics.PLAN_REQUEST_EXECUTOR, self.on_request)

    def on_request(self, req):
        self.requests.append(req)
        if len(self.requests) > self.answers:
            raise Refused("planner busy")
        steps = [{"action": "humanoid_forward", "humanoid": [2.0 + 0.02 * (i + 1), 1.5, 0.0], "karel": list(K0)}
                 for i in range(5)]
        return PlanMsg.from_json(req.stamp_ns, {"status": "ok", "cost": 0.1, "steps": steps})


class Estimates(Node):
    """The filters' part: the humanoid at ``h`` (settable), Karel at K0, the marker seen; 20 Hz."""

    def __init__(self):
        super().__init__("estimates")
        self.h = np.array([H0[0], H0[1], 0.0])
        self.out_h, self.out_k = self.publisher(topics.HUMANOID_POSE), self.publisher(topics.KAREL_POSE)
        self.status = self.publisher(topics.HUMANOID_KF_STATUS)
        self.every(0.05, self.tick)

    def tick(self, now):
        self.out_h.put(Pose2D(stamp_ns=now, pose=self.h.copy(), cov=np.eye(3) * 1e-4))
        self.out_k.put(Pose2D(stamp_ns=now, pose=np.array([K0[0], K0[1], 0.0]), cov=np.eye(3) * 1e-4))
        self.status.put(Status(stamp_ns=now, state="tracking", fields={}))


def run(answers: int, seconds: float):
    bus = LocalBus()
    cfg = ExecutorServiceConfig(plan_timeout_s=5.0, control=ExecutorConfig(max_replans=3))
    ex = bus.add(ExecutorNode(cfg, Models(), Pose(2.1, 1.5, 0.0)))
    planner, est = bus.add(FakePlanner(answers)), bus.add(Estimates())
    ir, states = [], []
    bus.tap(topics.IR_CMD_EXECUTOR, lambda m: ir.append(m.command))
    bus.tap(topics.EXECUTOR_STATUS, lambda m: states.append((m.state, m.fields.get("reason"))))
    bus.run_for(1.0)
    est.h = np.array([H0[0], H0[1] + 0.2, math.radians(40)])       # the toy is pushed off the plan
    bus.run_for(seconds)
    return ex, planner, ir, states


def test_the_executor_node_runs_the_plan_then_replans_and_asks_again_when_the_planner_fails():
    ex, planner, ir, states = run(answers=1, seconds=20.0)
    assert planner.requests and planner.requests[0].humanoid_start[0] == H0[0]      # asked from the estimates
    assert "forward" in ir and ir[-1] == "stop"                 # it walked, then stopped for the re-plan
    assert ("replanning", "drift") in states
    # every later request was refused: each counts as a re-plan without progress, until the limit
    assert len(planner.requests) == 1 + 3 and ex.counters["plan_failures"] == 3
    assert states[-1] == ("failed", "plan_failed")             # the planner never answered again: a clear end


def test_a_planner_that_is_not_there_is_waited_for_not_a_failed_mission():
    """The planner is down (restarting) for 3 s: the executor keeps the robots stopped and asks again every
    UNSERVED_RETRY_S from the newest estimates; when the planner is back, its plan runs. No re-plan is spent."""
    from services.executor.node import UNSERVED_RETRY_S
    bus = LocalBus()
    cfg = ExecutorServiceConfig(plan_timeout_s=5.0, control=ExecutorConfig(max_replans=3))
    ex = bus.add(ExecutorNode(cfg, Models(), Pose(2.1, 1.5, 0.0)))
    bus.add(Estimates())
    ir, wheels, states = [], [], []
    bus.tap(topics.IR_CMD_EXECUTOR, lambda m: ir.append(m.command))
    bus.tap(topics.WHEEL_CMD_EXECUTOR, lambda m: wheels.append((m.right_radps, m.left_radps)))
    bus.tap(topics.EXECUTOR_STATUS, lambda m: states.append(m.state))
    bus.run_for(3.0)
    assert ex.counters.get("planner_absent", 0) >= int(2.5 / UNSERVED_RETRY_S), ex.counters
    assert ex.counters.get("plan_failures", 0) == 0 and "failed" not in states, (ex.counters, states)
    assert "forward" not in ir and all(w == (0.0, 0.0) for w in wheels)          # stopped meanwhile
    planner = bus.add(FakePlanner(answers=1))                                     # the planner is back
    bus.run_for(3.0)
    assert len(planner.requests) == 1 and "forward" in ir and "failed" not in states, (ex.counters, states)
