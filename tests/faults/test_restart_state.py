"""A SIGKILLed estimator resumes from the state it kept, not from the deploy file's start pose."""

from __future__ import annotations

import bisect
import math
import os
import signal
import threading
import time

from shared import codec
from shared.keys import Keys
from tests.integration.harness import client_session, launched, pid_of, wait_for

K = Keys()


class Track:
    def __init__(self):
        self.poses, self.lock = [], threading.Lock()

    def __call__(self, sample):
        msg = codec.decode(sample.payload.to_bytes())
        with self.lock:
            self.poses.append((time.monotonic(), msg.stamp_ns, msg["pose"][:3].copy()))

    def since(self, t: float):
        with self.lock:
            return [p for p in self.poses if p[0] >= t]


def test_a_killed_karel_ekf_resumes_from_its_last_state(tmp_path, fault_report):
    with launched(tmp_path) as run:                    # the mission drives Karel round its loop
        with client_session(run.port) as session:
            est, truth = Track(), Track()
            subs = [session.declare_subscriber(K.karel_pose, est), session.declare_subscriber(K.truth_karel, truth)]
            assert wait_for(lambda: len(est.poses) > 300, 40), run.output()     # Karel is under way
            state = run.run_dir() / "state" / "karel_ekf.json"
            assert wait_for(state.exists, 5)
            old = pid_of(run.proc.pid, "karel_ekf")
            before = est.poses[-1][2]
            os.kill(old, signal.SIGKILL)
            killed = time.monotonic()
            assert wait_for(lambda: (p := pid_of(run.proc.pid, "karel_ekf")) is not None and p != old, 10)
            assert wait_for(lambda: len(est.since(killed)) > 150, 20), "no pose after the restart"
            after = est.since(killed)

            # the world: a restarted simulator goes on from where the robots were (no teleport to the start)
            time.sleep(1.5)
            old_world, where = pid_of(run.proc.pid, "world"), truth.poses[-1][2]
            os.kill(old_world, signal.SIGKILL)
            killed_world = time.monotonic()
            assert wait_for(lambda: len(truth.since(killed_world)) > 100, 20), "no truth after the world's restart"
            resumed = truth.since(killed_world)[0][2]
            assert wait_for(lambda: len(est.since(killed_world)) > 150, 20), "no pose after the world's restart"
            after_world = est.since(killed_world)
            for s in subs:
                s.undeclare()
    assert math.hypot(*(resumed[:2] - where[:2])) < 0.2, (resumed, where)
    first = after[0][2]
    assert math.hypot(*(first[:2] - before[:2])) < 0.3, (first, before)   # where it was, not the start pose
    stamps = [stamp for _, stamp, _ in truth.poses]

    def true_at(stamp):                               # the truth nearest in stamp (within 25 ms)
        i = min(max(bisect.bisect_left(stamps, stamp), 1), len(stamps) - 1)
        j = min((i - 1, i), key=lambda k: abs(stamps[k] - stamp))
        return truth.poses[j][2] if abs(stamps[j] - stamp) <= 25_000_000 else None
    worst = {}
    for name, poses in (("karel_ekf", after), ("world", after_world)):
        pairs = [(pose, true_at(stamp)) for _, stamp, pose in poses]  # the estimate holds through both restarts
        errors = [math.hypot(*(pose[:2] - t[:2])) for pose, t in pairs if t is not None]
        print(f"[restart] after the {name}'s restart: max error {max(errors):.3f} m over {len(errors)} poses")
        assert len(errors) > 100 and max(errors) <= 0.05, (name, max(errors), errors[:5], errors[-5:])
        worst[name] = max(errors)
    fault_report("SIGKILL of karel_ekf", "resumes from its last state: Karel's error ≤ 0.05 m",
                 f"max error {worst['karel_ekf']:.3f} m after the restart")
    fault_report("SIGKILL of the world (simulator)", "resumes from the last truth (no teleport)",
                 f"the robots resumed {math.hypot(*(resumed[:2] - where[:2])) * 100:.1f} cm from where they were; "
                 f"EKF max error {worst['world']:.3f} m")
