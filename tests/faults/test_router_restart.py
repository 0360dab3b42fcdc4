"""The secured deployment's router killed again and again (``make faults``; the single restart is in
tests/integration/test_secure.py): with the mission loop driving Karel, the router is SIGKILLed and
started again on its port five times, down 0.5 to 5 s; each time Karel's pose and the camera images
come back within 3 s of the router being ready, Karel keeps driving, and no service restarts."""

from __future__ import annotations

import threading
import time

import pytest

from shared.keys import Keys
from tests.integration.harness import children_of, pid_alive, secured_run, secured_session, wait_for

K = Keys()
OUTAGES_S = (0.5, 5.0, 1.0, 3.0, 2.0)


class Arrivals:
    def __init__(self):
        self.t: list[float] = []
        self.lock = threading.Lock()

    def __call__(self, _sample) -> None:
        with self.lock:
            self.t.append(time.monotonic())

    def first_after(self, t0: float) -> float | None:
        with self.lock:
            return next((t for t in self.t if t > t0), None)


@pytest.mark.soak
def test_the_router_killed_five_times(tmp_path, fault_report):
    with secured_run(tmp_path) as (run, router, endpoint, creds):
        with secured_session(endpoint, creds, "tools") as watcher:
            poses, images, commands = Arrivals(), Arrivals(), Arrivals()
            subs = [watcher.declare_subscriber(K.karel_pose, poses), watcher.declare_subscriber(K.image, images),
                    watcher.declare_subscriber(f"{K.namespace}/karel/wheels/cmd/**", commands)]   # either form
            assert wait_for(lambda: len(poses.t) > 50 and len(commands.t) > 10, 45), run.output()
            pids = children_of(run.proc.pid)
            resumed = []
            for outage_s in OUTAGES_S:
                time.sleep(3.0)
                router.kill()
                time.sleep(outage_s)
                ready = router.start()
                for stream in (poses, images, commands):     # the mission loop drives on through the router
                    assert wait_for(lambda s=stream, t=ready: s.first_after(t) is not None, 10), (outage_s, run.output())
                resumed.append(max(s.first_after(ready) for s in (poses, images, commands)) - ready)
            print("resumed after the router was ready: " + ", ".join(
                f"down {o:.1f} s -> {r:.2f} s" for o, r in zip(OUTAGES_S, resumed)))
            assert max(resumed) <= 3.0, resumed
            assert children_of(run.proc.pid) == pids and all(map(pid_alive, pids)), "a service restarted"
            fault_report(f"SIGKILL of the secured router, {len(OUTAGES_S)} times (down "
                         f"{min(OUTAGES_S):g}–{max(OUTAGES_S):g} s), under the mission loop",
                         "poses, images and commands resume ≤ 3 s after it is back; no service restarts",
                         f"resumed {min(resumed):.2f}–{max(resumed):.2f} s after the router was ready; no restart")
            for s in subs:
                s.undeclare()
        assert run.stop() == 0, run.output()
