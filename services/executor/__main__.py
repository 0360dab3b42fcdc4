"""Wiring of the executor; see docs/executor.md.

Keys in:  ``humanoid/pose``, ``karel/pose`` (estimates), ``humanoid/kf/status``
          (marker lost or not). The humanoid's estimate is as old as its
          frame (now minus its stamp, both host time): that age goes to the
          controller, which stops a move that much earlier.
Keys out: ``humanoid/ir/cmd`` and ``karel/wheels/cmd`` at ``control.rate_hz``
          (20 Hz), ``executor/status`` (state, segment, progress, re-plans,
          reason) at ``status_hz`` and on every change of state.
Queries:  ``plan/request`` to the planner: first from the current estimates,
          then again whenever the team drifts off the plan or the marker is lost.
Failure:  no plan (planner down, no path) leaves both robots stopped with the
          reason in the status; it asks again after ``plan_timeout_s``.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from services.executor.config import ExecutorServiceConfig
from services.executor.core import Executor
from shared.bus import RequestError
from shared.runtime import Service, run
from shared.scenario import load_setting

log = logging.getLogger("executor")


def main() -> None:
    svc = Service("executor", ExecutorServiceConfig)
    cfg: ExecutorServiceConfig = svc.config
    path = svc.scenario_path(cfg.scenario)
    g = load_setting(path).humanoid_goal
    goal = np.array([g.x_m, g.y_m, math.radians(g.theta_deg)])
    ex = Executor(cfg.control, svc.models)
    with svc.bus() as bus:
        k = bus.keys
        hum_in = bus.subscribe(k.humanoid_pose, "pose2d", latest=True)
        karel_in = bus.subscribe(k.karel_pose, "pose2d", latest=True)
        kf_status = bus.subscribe(k.humanoid_kf_status, "status", latest=True)
        pub_ir = bus.publisher(k.ir_cmd, "humanoid.ir_cmd", "humanoid")
        pub_wheels = bus.publisher(k.wheel_cmd, "karel.wheel_cmd", "karel")
        pub_status = bus.publisher(k.executor_status, "status", "executor")
        status_due = svc.every(1.0 / cfg.status_hz)
        hum = karel = None
        hum_stamp = 0
        marker_visible, last_state, next_request = False, None, 0.0
        t0 = time.monotonic()

        def request_plan(humanoid, karel_pose) -> None:
            body = {"humanoid_start": np.asarray(humanoid, float), "karel_start": np.asarray(karel_pose, float),
                    "humanoid_goal": goal}
            try:
                reply = bus.request(k.plan_request, "plan.request", body, cfg.plan_timeout_s)
                plan = reply["plan"]
                log.info("plan %s: %s", plan.get("status"), plan.get("reason") or f"cost {plan.get('cost')}")
                ex.load(plan, humanoid_start=tuple(humanoid), karel_start=tuple(karel_pose))
            except (RequestError, ValueError, KeyError) as exc:
                svc.count("plan_failures")
                log.warning("no plan: %s", exc)

        for now in svc.loop(cfg.control.rate_hz):
            t = time.monotonic() - t0
            if (msg := hum_in.latest()) is not None:
                hum, hum_stamp = msg["pose"], msg.stamp_ns
            if (msg := karel_in.latest()) is not None:
                karel = msg["pose"]
            if (msg := kf_status.latest()) is not None:
                marker_visible = msg["state"] != "marker lost"
            if hum is None or karel is None:
                continue
            if ex.state == "idle" and t >= next_request:
                next_request = t + cfg.plan_timeout_s
                request_plan(hum, karel)
                continue
            age = min(1.0, max(0.0, (time.time_ns() - hum_stamp) * 1e-9))     # stamps are host time
            cmds = ex.update(t, tuple(hum), tuple(karel), marker_visible, humanoid_age_s=age)
            if cmds.ir is not None:
                pub_ir.put({"command": cmds.ir}, now)
            pub_wheels.put({"right_radps": cmds.wheels[0], "left_radps": cmds.wheels[1]}, now)
            if cmds.replan is not None:
                log.info("re-planning: %s (%s)", cmds.replan.reason, cmds.replan.detail)
                request_plan(cmds.replan.humanoid, cmds.replan.karel)
            state = cmds.status.get("state")
            if state != last_state or status_due():
                pub_status.put({"state": str(state), "fields": cmds.status}, now)
                last_state = state
        pub_wheels.put({"right_radps": 0.0, "left_radps": 0.0}, time.time_ns())
        pub_ir.put({"command": "stop"}, time.time_ns())


if __name__ == "__main__":
    run(main)
