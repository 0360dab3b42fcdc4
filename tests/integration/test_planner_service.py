"""The planner as a process: its queryable answers good, bad and malformed plan requests."""

import math
import os
import signal
import time

import numpy as np

from shared import codec
from shared.keys import Keys
from shared.messages import PlanMsg, PlanRequest
from tests.faults.busclient import Ask, status
from tests.integration.harness import ROOT, client_session, launched, pid_of, wait_for

K = Keys()
WAVE, WAVES, BOUND_S = 40, 3, 5.0      # the query flood: 40 at once, three times; the executor's wait bound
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
            again = request(session, {"humanoid_start": pose(0.52, 0.79, 93), "karel_start": pose(0.5, 0.45, 90),
                                      "humanoid_goal": pose(0.6, 1.5, 60)})
            assert good["weight"] == 1.0 and again["status"] == "ok" and again["weight"] == 1.05, again  # a re-plan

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

            # a local client floods the open key with waves of 40 distinct requests, each for another goal (a
            # heuristic to build: the costly kind); the executor, asking on its own key between them for the
            # scenario's goal, is served first and never refused; every query hears back
            rng = np.random.default_rng(3)
            flood, probes, busy0 = [], [], status(session, "planner").get("queries_refused_busy", 0)
            for _ in range(WAVES):
                for _ in range(WAVE):
                    start = pose(0.5, 0.8, 90) + rng.normal(0, [0.03, 0.03, 0.05])
                    goal = pose(0.6, 1.5, 60) + np.append(rng.uniform(-0.1, 0.1, 2), 0.0)
                    body = PlanRequest(stamp_ns=time.time_ns(), humanoid_start=start, karel_start=pose(0.5, 0.45, 90),
                                       humanoid_goal=goal)
                    flood.append(Ask(session, K.plan_request, codec.encode_msg(body), 20.0))
                own = PlanRequest(stamp_ns=time.time_ns(), humanoid_start=pose(0.5, 0.8, 90),
                                  karel_start=pose(0.5, 0.45, 90), humanoid_goal=pose(0.6, 1.5, 60))
                probes.append(Ask(session, K.plan_request_executor, codec.encode_msg(own), 20.0).wait(25.0))
            for a in flood:
                a.wait(25.0)
            outcomes = ["busy" if "busy" in a.outcome else a.outcome for a in flood]
            busy = outcomes.count("busy")
            assert wait_for(lambda: status(session, "planner").get("queries_refused_busy", 0) - busy0 >= busy, 10)
            refused = status(session, "planner").get("queries_refused_busy", 0) - busy0
            waits = [p.seconds for p in probes]
            print(f"[flood] {len(flood)} requests: {outcomes.count('ok')} planned, {busy} refused busy; the executor's "
                  f"{len(probes)} asks answered in at most {max(waits):.2f} s")
            assert all(p.outcome == "ok" for p in probes), [p.outcome for p in probes]
            assert max(waits) <= BOUND_S, waits
            assert set(outcomes) <= {"ok", "busy"} and busy > 0 and outcomes.count("ok") > 0, set(outcomes)
            assert refused == busy                                      # each refusal counted, no other

            # SIGKILL: the restarted planner publishes the plan in force before anyone asks
            time.sleep(2.5)                                   # the state is kept every 2 s
            old = pid_of(run.proc.pid, "planner")
            os.kill(old, signal.SIGKILL)
            killed, n, in_force = time.monotonic(), len(plans), plans[-1]     # the flood's last plan
            assert wait_for(lambda: pid_of(run.proc.pid, "planner") not in (None, old), 10)
            assert wait_for(lambda: len(plans) > n, 30), "no plan from the restarted planner"
            republished_s = time.monotonic() - killed
            assert plans[-1]["cost"] == in_force["cost"] and list(plans[-1]["actions"]) == list(in_force["actions"])
            sub.undeclare()
        assert run.stop() == 0
    fault_report(f"a local client floods the planner ({WAVES} waves of {WAVE} requests at once)",
                 f"the executor's re-plans, on their own key, served first within {BOUND_S:g} s; each refusal counted",
                 f"{len(probes)} of {len(probes)} re-plans served, longest wait {max(waits):.2f} s; {busy} flood "
                 f"requests refused busy, each counted")
    fault_report("SIGKILL of the planner", "the restarted planner publishes the plan in force",
                 f"the same plan again {republished_s:.1f} s after the kill")
