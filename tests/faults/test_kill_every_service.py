"""SIGKILL each service of a scenario run in turn: it is back within 2 s and the others never stop.

"Back" is measured from the kill: the restarted process answers its status query, and where the service
has a stream of its own (the camera's frames, the EKF's poses...), its first message is on the bus. "The
others never stop": while each service is down, the streams that do not depend on it keep flowing without
a gap of more than a second, and every service keeps its status going across all the others' outages.
What each service keeps over a restart is the business of tests/faults/test_restart_state.py (the EKF,
the world) and tests/integration/test_planner_service.py (the plan).
"""

from __future__ import annotations

import bisect
import math
import os
import signal
import threading
import time
from pathlib import Path

import zenoh

from services.planner.config import PlannerServiceConfig
from shared import codec
from shared.keys import Keys
from tests.integration.harness import client_session, launched, pid_of, wait_for

K = Keys()
ROOT = Path(__file__).resolve().parents[2]
RESTART_S = 2.0
GAP_S = 1.0

# the service's own stream (None: it has no steady one; its status query tells that it is back); a restarted
# planner publishes the plan in force at once
OUTPUT = {"camera": K.image, "vision": K.lines, "karel_ekf": K.karel_pose, "humanoid_kf": K.humanoid_pose,
          "wheels": K.ticks, "world": K.truth_karel, "recorder": None, "planner": K.plan, "executor": None, "ir": None}
# the streams that must go on while the service is down: what does not depend on it
STREAMS = {"truth": K.truth_karel, "ticks": K.ticks, "image": K.image, "karel_pose": K.karel_pose}
NEEDS = {"truth": {"world"}, "ticks": {"world", "wheels"}, "image": {"world", "camera"},
         "karel_pose": {"world", "wheels", "karel_ekf"}}
ORDER = ["recorder", "vision", "humanoid_kf", "ir", "planner", "executor", "camera", "karel_ekf", "wheels", "world"]


class Arrivals:
    """Arrival times (monotonic) of every sample on each key, from Zenoh's thread."""

    def __init__(self) -> None:
        self.times: dict[str, list[float]] = {}
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.times.setdefault(str(sample.key_expr), []).append(time.monotonic())

    def on(self, key: str, since: float = 0.0, until: float = float("inf")) -> list[float]:
        with self.lock:
            return [t for t in self.times.get(key, []) if since <= t <= until]


class Poses:
    """(arrival, stamp, pose) of every message on a pose key."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, int, tuple]] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        msg = codec.decode(sample.payload.to_bytes())
        self.rows.append((time.monotonic(), msg.stamp_ns, tuple(msg["pose"][:3])))

    def nearest(self, stamp: int) -> tuple | None:
        stamps = [r[1] for r in self.rows]
        i = min(max(bisect.bisect_left(stamps, stamp), 1), len(stamps) - 1)
        j = min((i - 1, i), key=lambda k: abs(stamps[k] - stamp))
        return self.rows[j][2] if abs(stamps[j] - stamp) <= 25_000_000 else None


def answers_status(session: zenoh.Session, service: str) -> bool:
    return any(r.ok is not None for r in session.get(K.status_of(service), timeout=0.25))


def max_gap(times: list[float], start: float, end: float, outage: tuple[float, float] | None = None) -> float:
    """The longest gap between ``times`` over [start, end], leaving out gaps that overlap ``outage`` (kill, back)."""
    edges = [start, *times, end]
    return max((b - a for a, b in zip(edges, edges[1:]) if outage is None or b <= outage[0] or a >= outage[1]),
               default=0.0)


def test_every_service_killed_in_turn_is_back_within_2_s_and_the_others_go_on(tmp_path, fault_report):
    scenario = str(ROOT / "deploy/scenarios/scenario1.toml")
    with launched(tmp_path, extra_args=["--scenario", scenario, "--duration", "300"]) as run:
        with client_session(run.port) as session:
            seen = Arrivals()
            humanoid, truth = Poses(), Poses()
            subs = [session.declare_subscriber(K.everything, seen),
                    session.declare_subscriber(K.humanoid_pose, humanoid),
                    session.declare_subscriber(K.truth_humanoid, truth)]
            assert wait_for(lambda: len(seen.on(K.humanoid_pose)) > 30 and len(seen.on(K.plan)) > 0, 60), \
                run.output()
            back, gaps, outages = {}, {}, {}
            for service in ORDER:
                old = pid_of(run.proc.pid, service)
                assert old is not None, (service, run.output()[-3000:])
                os.kill(old, signal.SIGKILL)
                killed = time.monotonic()
                assert wait_for(lambda s=service, o=old: pid_of(run.proc.pid, s) not in (None, o), 5), service
                assert wait_for(lambda s=service: answers_status(session, s), 5, step=0.0), f"{service} never answered"
                answered = time.monotonic() - killed
                own = OUTPUT[service]
                if own is not None:
                    assert wait_for(lambda k=own, t=killed: bool(seen.on(k, since=t + 0.2)), 5), f"{service}: no {own}"
                    first = seen.on(own, since=killed + 0.2)[0] - killed
                else:
                    first = answered
                back[service] = max(answered, first)
                if service == "humanoid_kf":                 # it resumed from its kept state, not a fresh start
                    time.sleep(1.0)
                    after = [(p, truth.nearest(st)) for t, st, p in humanoid.rows if t >= killed]
                    humanoid_errors = [math.hypot(p[0] - q[0], p[1] - q[1]) for p, q in after if q is not None]
                time.sleep(0.5)                               # the others' streams across the whole outage
                now = time.monotonic()
                outages[service] = (killed, killed + back[service])
                gaps[service] = {name: max_gap(seen.on(key, killed, now), killed, now)
                                 for name, key in STREAMS.items() if service not in NEEDS[name]}
            # every service's status across all the others' outages, from the first kill on (its own excepted)
            began, ended = min(t for t, _ in outages.values()), time.monotonic()
            status_gaps = {s: max_gap(seen.on(K.status_of(s), began, ended), began, ended, outages[s])
                           for s in ORDER}
            for s in subs:
                s.undeclare()
        restarts = {s: pid_of(run.proc.pid, s) is not None for s in ORDER}
    print("back after a SIGKILL (s):", {s: round(t, 2) for s, t in back.items()})
    print("longest gap of the others' streams (s):",
          {s: {k: round(v, 2) for k, v in g.items() if not k.endswith("status")} for s, g in gaps.items()})
    print("longest gap of each service's status while the others were killed (s):",
          {s: round(v, 2) for s, v in status_gaps.items()})
    stream_gaps = [v for g in gaps.values() for v in g.values()]
    fault_report("SIGKILL of each service, in turn (scenario 1)",
                 f"back ≤ {RESTART_S:g} s; the streams that do not need it never pause > {GAP_S:g} s",
                 f"back in {min(back.values()):.1f}–{max(back.values()):.1f} s ("
                 + ", ".join(f"{s} {t:.1f}" for s, t in back.items()) + f"); longest pause of the others' "
                 f"streams {max(stream_gaps):.2f} s; the humanoid's estimate after humanoid_kf's restart within "
                 f"{max(humanoid_errors) * 100:.1f} cm of the truth")
    assert all(restarts.values()), restarts
    assert len(humanoid_errors) > 10 and max(humanoid_errors) <= 0.10, humanoid_errors
    slow = {s: t for s, t in back.items() if t > RESTART_S}
    assert not slow, f"back later than {RESTART_S} s: {slow}"
    # a status is published between handlers: the planner's waits for the plan it is computing (at most its
    # budget, max_seconds), the others' for at most a period and a slow handler
    stalled = {s: {k: v for k, v in g.items() if v > GAP_S} for s, g in gaps.items()}
    assert not any(stalled.values()), f"streams stopped while another service was down: {stalled}"
    status_gap = {"planner": PlannerServiceConfig().max_seconds + 1.0}
    silent = {s: v for s, v in status_gaps.items() if v > status_gap.get(s, 2.5)}
    assert not silent, f"statuses stopped while other services were down: {silent}"
