"""A local client floods the planner's open key while the executor plans: the executor is still served.

Scenario 1 runs as deployed (planner, the simulated world) except the executor:
the test asks on the executor's key (plan/request/executor) as the executor
re-plans, one request at a time, each from a slightly other start (a re-plan's
estimates), while a client sends waves of 40 concurrent plan requests to
plan/request, each from another start (nothing coalesces), a wave a second. Each
re-plan must be answered within one open request's budget plus its own plan (the
executor itself would compete only with its own requests); the flood's excess is
refused at once as busy (counted), never dropped unanswered.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from shared import codec
from shared.config import read_toml
from shared.messages import PlanRequest, Pose2D
from tests.faults.busclient import Ask, K, services, status
from tests.hostile import classify, fuzz_payloads
from tests.integration.harness import ROOT, client_session, launched, wait_for

SCENARIO = ROOT / "deploy/scenarios/scenario1.toml"
WAVE = 40
FLOOD_S = 20.0
#: the executor's wait: the open request being planned (open_max_seconds, 2 s) and its own plan (scenario 1:
#: ~1 s), with room for a 2-core machine shared with other jobs
BOUND_S = 8.0


def pose(p: dict) -> np.ndarray:
    return np.array([p["x_m"], p["y_m"], np.radians(p["theta_deg"])])


@pytest.mark.soak          # ~100 s on a loaded 2-core machine (the planner's start alone takes most of it)
def test_the_executor_is_served_promptly_while_a_client_floods_the_planner(tmp_path, fault_report):
    sc = read_toml(SCENARIO)
    h0, k0, goal = pose(sc["humanoid_start"]), pose(sc["karel_start"]), pose(sc["humanoid_goal"])
    rng = np.random.default_rng(5)
    no_executor = {"services": {"executor": {"launch": {"enabled": False}}}}
    with launched(tmp_path, no_executor, extra_args=["--scenario", str(SCENARIO)]) as run:
        with client_session(run.port) as session:
            own = codec.encode_msg(PlanRequest(stamp_ns=time.time_ns(), humanoid_start=h0, karel_start=k0,
                                               humanoid_goal=goal))
            assert wait_for(lambda: Ask(session, K.plan_request_executor, own, 5.0).wait(6.0).outcome == "ok", 90,
                            step=1.0), run.output()
            pids = {n: s["pid"] for n, s in services(session).items()}
            flood, probes, t_end = [], [], time.monotonic() + FLOOD_S
            while time.monotonic() < t_end:            # a wave of 40 at once every second, each from another
                for _ in range(WAVE):                  # start (nothing coalesces)
                    jitter = rng.normal(0, [0.05, 0.05, 0.05], 3)
                    payload = codec.encode_msg(PlanRequest(stamp_ns=time.time_ns(), humanoid_start=h0 + jitter,
                                                           karel_start=k0, humanoid_goal=goal))
                    flood.append(Ask(session, K.plan_request, payload, 40.0))
                time.sleep(0.3)
                if not probes or probes[-1].outcome != "none":     # as the executor re-plans: one at a time
                    replan = codec.encode_msg(PlanRequest(stamp_ns=time.time_ns(), karel_start=k0,
                                                          humanoid_start=h0,
                                                          humanoid_goal=goal))
                    probes.append(Ask(session, K.plan_request_executor, replan, 30.0))
                time.sleep(0.7)
            for a in flood + probes:
                a.wait(45.0)
            # then a fuzz of both keys (one at a time: none refused busy): every request refused as bad
            bad_before = status(session, "planner").get("bad_requests", 0)
            valid = {"plan.request": [own], "pose2d": [codec.encode_msg(Pose2D(stamp_ns=1, pose=h0, cov=np.eye(3)))]}
            fuzzed = [Ask(session, key, data, 10.0).wait(15.0)
                      for i, key in enumerate((K.plan_request, K.plan_request_executor))
                      for _, data in fuzz_payloads(valid, 150, seed=i) if classify(PlanRequest, data) == "bad"]
            busy = sum("busy" in a.outcome for a in flood)
            wait_for(lambda: status(session, "planner")["queries_refused_busy"] >= busy
                     and status(session, "planner").get("bad_requests", 0) - bad_before >= len(fuzzed), 20, step=0.5)
            planner = status(session, "planner")
            after = services(session)
    print({a.outcome[:200] for a in flood if "busy" not in a.outcome})
    outcomes = [a.outcome.split(":")[0] + (": busy" if "busy" in a.outcome else "") for a in flood]
    counts = {o: outcomes.count(o) for o in set(outcomes)}
    waits = [p.seconds for p in probes]
    print(f"[flood] {len(flood)} open requests in waves of {WAVE}: {counts}; the executor's key: "
          f"{len(probes)} asks, waits max {max(waits):.2f} s, median {np.median(waits):.2f} s; "
          f"planner {({k: planner.get(k) for k in ('plans', 'coalesced', 'queries_refused_busy')})}")
    assert all(p.outcome == "ok" for p in probes), [p.outcome for p in probes]
    assert max(waits) <= BOUND_S, waits
    assert counts.get("none", 0) == 0, counts                          # every query heard back
    assert counts.get("error: busy", 0) > 0 and counts.get("ok", 0) > 0, counts
    assert planner["queries_refused_busy"] == counts["error: busy"]    # each refusal counted, no other
    assert all(a.outcome.startswith("error: bad plan request") for a in fuzzed), {a.outcome[:80] for a in fuzzed}
    assert planner["bad_requests"] - bad_before == len(fuzzed) > 200
    print(f"[flood] then {len(fuzzed)} bad requests on both keys: each refused as bad and counted")
    assert {n: s["pid"] for n, s in after.items()} == pids and all(s["restarts"] == 0 for s in after.values())
    fault_report(f"a local client floods the planner ({len(flood)} requests in waves of {WAVE}), then fuzzes it",
                 f"the executor's re-plans served within {BOUND_S:g} s on their own key; refusals counted",
                 f"{len(probes)} of {len(probes)} re-plans served, longest wait {max(waits):.2f} s; "
                 f"{counts.get('error: busy', 0)} flood requests refused busy, {len(fuzzed)} bad ones refused, "
                 f"each counted; no restart")
