"""The executor node; see docs/executor.md.

In:   ``humanoid_pose``, ``karel_pose`` (the newest estimates), ``humanoid_kf_status``
      (marker lost or not). The humanoid's estimate is as old as its frame (now
      minus its stamp): that age goes to the controller, which stops a move
      that much earlier.
Out:  ``ir_cmd_executor`` and ``wheel_cmd_executor`` (the executor's own command keys) every ``1/control.rate_hz`` s; ``executor_status``
      (state, segment, progress, re-plans, reason) at ``status_hz`` and on every
      change of state.
Asks: ``plan_request_executor`` (the planner's key for the executor, served first): first from the current estimates, then
      again whenever the team drifts off the plan or the marker is lost. The
      answer comes back as an event; meanwhile both robots stay stopped.
Bad:  no plan (no path, an error, no answer within ``plan_timeout_s``, a plan that
      does not parse) leaves both robots stopped with the reason in the status
      (``plan_failures``); the first request is repeated every ``plan_timeout_s``.
      A planner that is not there (down, or restarting) is asked again every
      ``UNSERVED_RETRY_S`` from the newest estimates, the robots stopped meanwhile:
      that is no failed re-plan (``planner_absent`` counts the tries).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from services.executor.config import ExecutorServiceConfig
from services.executor.core import Executor
from shared import topics
from shared.messages import IrCmd, PlanMsg, PlanRequest, Pose2D, Status, WheelCmd
from shared.models import Models
from shared.node import Node
from shared.scenario import Pose

log = logging.getLogger("executor")
UNSERVED_RETRY_S = 0.5      # a planner that is not there is asked again this often (a restart takes ~1-2 s)


class ExecutorNode(Node):
    def __init__(self, cfg: ExecutorServiceConfig, models: Models, goal: Pose):
        super().__init__("executor")
        self.cfg = cfg
        self.goal = np.array([goal.x_m, goal.y_m, math.radians(goal.theta_deg)])
        self.ex = Executor(cfg.control, models)
        self.ir = self.publisher(topics.IR_CMD_EXECUTOR)
        self.wheels = self.publisher(topics.WHEEL_CMD_EXECUTOR)
        self.status_out = self.publisher(topics.EXECUTOR_STATUS)
        self.planner = self.client(topics.PLAN_REQUEST_EXECUTOR, self.on_plan, self.on_plan_error, self.on_planner_absent)
        self.hum: np.ndarray | None = None
        self.karel: np.ndarray | None = None
        self.hum_stamp = 0
        self.marker_visible = False
        self._asked: tuple | None = None          # the starts of the request in flight
        self._next_request_s = 0.0
        self._retry_at_s: float | None = None    # a planner that was not there: ask again then
        self._last_state = None
        self._t0_ns = 0
        self._status_due_ns = 0
        self.subscribe(topics.HUMANOID_POSE, self.on_humanoid, latest=True, kept=True)
        self.subscribe(topics.KAREL_POSE, self.on_karel, latest=True, kept=True)
        self.subscribe(topics.HUMANOID_KF_STATUS, self.on_kf_status, latest=True, kept=True)
        self.every(1.0 / cfg.control.rate_hz, self.control)

    def start(self) -> None:
        self._t0_ns = self.now_ns()

    # -- inputs ------------------------------------------------------------------------

    def on_humanoid(self, msg: Pose2D) -> None:
        self.hum, self.hum_stamp = msg.pose, msg.stamp_ns

    def on_karel(self, msg: Pose2D) -> None:
        self.karel = msg.pose

    def on_kf_status(self, msg: Status) -> None:
        self.marker_visible = msg.state != "marker lost"

    # -- planning ----------------------------------------------------------------------

    def request_plan(self, humanoid, karel) -> None:
        self._asked = (tuple(map(float, humanoid)), tuple(map(float, karel)))
        self.planner.request(PlanRequest(stamp_ns=self.now_ns(), humanoid_start=np.asarray(humanoid, float),
                                         karel_start=np.asarray(karel, float), humanoid_goal=self.goal),
                             self.cfg.plan_timeout_s)

    def on_plan(self, reply: PlanMsg) -> None:
        humanoid, karel = self._asked or (None, None)
        self._asked = None
        try:
            log.info("plan %s: %s", reply.status, reply.reason or f"cost {reply.cost}")
            self.ex.load(reply.to_json(), humanoid_start=humanoid, karel_start=karel)
        except (ValueError, KeyError, AttributeError) as exc:
            self.count("plan_failures")
            log.warning("no plan: %s", exc)

    def on_plan_error(self, error: str) -> None:
        """No answer (planner down or too slow) or an error reply: a re-plan is asked again, as one without
        progress (the executor's own limit ends it); the first request is repeated every plan_timeout_s."""
        self._asked = None
        self.count("plan_failures")
        log.warning("no plan: %s", error)
        if self.ex.state == "replanning":
            self.ex.load({"status": "no path", "reason": f"no answer from the planner: {error}", "exhausted": True})

    def on_planner_absent(self, error: str) -> None:
        """Nobody serves plan requests (the planner is down or restarting): ask again shortly; not a failure."""
        self._asked = None
        self.count("planner_absent")
        if self.counters["planner_absent"] == 1 or self.counters["planner_absent"] % 20 == 0:
            log.warning("no planner (%s): asking again every %.1f s", error, UNSERVED_RETRY_S)
        self._retry_at_s = (self.now_ns() - self._t0_ns) * 1e-9 + UNSERVED_RETRY_S

    # -- the control cycle -----------------------------------------------------------------

    def control(self, now_ns: int) -> None:
        if self.hum is None or self.karel is None:
            return
        t = (now_ns - self._t0_ns) * 1e-9
        ex = self.ex
        if self._retry_at_s is not None and t >= self._retry_at_s and self.planner.pending == 0:
            self._retry_at_s = None                   # the planner was not there: ask again, from the newest poses
            self.request_plan(self.hum, self.karel)
        if ex.state == "idle" and self.planner.pending == 0 and self._retry_at_s is None and t >= self._next_request_s:
            self._next_request_s = t + self.cfg.plan_timeout_s
            self.request_plan(self.hum, self.karel)
            return
        age = min(1.0, max(0.0, (now_ns - self.hum_stamp) * 1e-9))     # stamps are host time
        cmds = ex.update(t, tuple(self.hum), tuple(self.karel), self.marker_visible, humanoid_age_s=age)
        if cmds.ir is not None:
            self.ir.put(IrCmd(stamp_ns=now_ns, command=cmds.ir))
        self.wheels.put(WheelCmd(stamp_ns=now_ns, right_radps=cmds.wheels[0], left_radps=cmds.wheels[1]))
        if cmds.replan is not None:
            log.info("re-planning: %s (%s)", cmds.replan.reason, cmds.replan.detail)
            self.request_plan(cmds.replan.humanoid, cmds.replan.karel)
        state = cmds.status.get("state")
        if state != self._last_state or now_ns >= self._status_due_ns:
            self.status_out.put(Status(stamp_ns=now_ns, state=str(state), fields=cmds.status))
            self._last_state = state
            self._status_due_ns = now_ns + int(1e9 / self.cfg.status_hz)

    def stop(self) -> None:
        now = self.now_ns()
        self.wheels.put(WheelCmd(stamp_ns=now, right_radps=0.0, left_radps=0.0))
        self.ir.put(IrCmd(stamp_ns=now, command="stop"))
