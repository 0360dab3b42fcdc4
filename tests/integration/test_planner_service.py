"""The planner as a process: its queryable answers good, bad and malformed plan requests."""

import math
import os
import signal
import time

import numpy as np

from shared import codec
from shared.keys import Keys
from shared.messages import PlanMsg
from tests.integration.harness import ROOT, client_session, launched, pid_of, wait_for

K = Keys()
OTHERS = ("world", "wheels", "karel_ekf", "mission", "camera", "vision", "ir", "humanoid_kf", "executor", "recorder")


def request(session, body=None, raw=None, timeout=20.0):
    payload = raw if raw is not None else codec.encode("plan.request", body, time.time_ns())
    replies = list(session.get(K.plan_request, payload=payload, timeout=timeout))
    assert len(replies) == 1
    reply = replies[0]
    if reply.ok is None:
        return reply.err.payload.to_string()
    msg = codec.decode_as(reply.ok.payload.to_bytes(), PlanMsg)      # typed, as docs/bus.md says
    return msg.to_json()


def pose(x, y, deg):
    return np.array([x, y, math.radians(deg)])


def test_plan_requests(tmp_path, fault_report):
    overrides = {"services": {name: {"launch": {"enabled": False}} for name in OTHERS}}
    scenario = str(ROOT / "tests/data/short.toml")
    with launched(tmp_path, overrides, extra_args=["--scenario", scenario]) as run:
        with client_session(run.port) as session:
            plans = []
            sub = session.declare_subscriber(K.plan, lambda s: plans.append(codec.decode(s.payload.to_bytes())))
            assert wait_for(lambda: any(r.ok for r in session.liveliness().get(K.alive("planner"), timeout=0.5)), 30)
            time.sleep(0.5)
            good = request(session, {"humanoid_start": pose(0.5, 0.8, 90), "karel_start": pose(0.5, 0.45, 90),
                                     "humanoid_goal": pose(0.6, 1.5, 60)})
            assert good["status"] == "ok" and good["cost"] > 0 and good["steps"], good
            assert {"action", "humanoid", "karel"} <= set(good["steps"][0])
            assert wait_for(lambda: plans, 5), "the current plan is published"
            assert plans[-1]["cost"] == good["cost"] and list(plans[-1]["actions"]) == [s["action"] for s in good["steps"]]

            inside = request(session, {"humanoid_start": pose(2.3, 1.0, 90), "karel_start": pose(0.5, 0.45, 90),
                                       "humanoid_goal": pose(0.6, 1.5, 60)})
            assert inside["status"] == "invalid request" and "humanoid collides with obstacle O1" in inside["reason"]

            no_estimates = request(session, {"humanoid_goal": pose(0.6, 1.5, 60)})
            assert no_estimates["status"] == "invalid request" and "no estimate" in no_estimates["reason"]

            unreachable = request(session, {"humanoid_start": pose(0.5, 0.8, 90), "karel_start": pose(0.5, 0.45, 90),
                                            "humanoid_goal": pose(2.3, 1.0, 90)})
            assert unreachable["status"] == "no path" and "goal infeasible" in unreachable["reason"], unreachable

            assert "bad plan request" in request(session, raw=b"\x93garbage")
            assert run.proc.poll() is None, "the planner survives bad requests"

            # SIGKILL: the restarted planner publishes the plan in force before anyone asks
            time.sleep(2.5)                                   # the state is kept every 2 s
            old = pid_of(run.proc.pid, "planner")
            os.kill(old, signal.SIGKILL)
            killed, n = time.monotonic(), len(plans)
            assert wait_for(lambda: pid_of(run.proc.pid, "planner") not in (None, old), 10)
            assert wait_for(lambda: len(plans) > n, 30), "no plan from the restarted planner"
            republished_s = time.monotonic() - killed
            assert plans[-1]["cost"] == good["cost"] and list(plans[-1]["actions"]) == [s["action"] for s in good["steps"]]
            sub.undeclare()
        assert run.stop() == 0
    fault_report("SIGKILL of the planner", "the restarted planner publishes the plan in force",
                 f"the same plan again {republished_s:.1f} s after the kill")
