"""Frozen command sources, as real processes: the drivers' command mux stops the robots within 0.5 s of the last
command the source published, SIGCONT gives it control back, and a teleop client preempts it until its timeout.

The times are the bus's own: the stamp of the last command seen on the source's key against the stamp of the
first stop on the simulated actuator's topic (``sim/actuator/karel``: the speeds the sim wheels apply,
``sim/actuator/humanoid``: the gait the sim IR emitter applies), both taken from the one host clock. A source
is frozen for 1 s, less than the bus's 2 s lease, so its session outlives the freeze.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from dataclasses import dataclass

import pytest

from shared import codec, topics
from shared.keys import Keys
from shared.messages import IrCmd, WheelCmd
from tests.integration.harness import ROOT, client_session, launched, pid_of, wait_for

K = Keys()
FROZEN_S = 1.0
TIMEOUT_S = 0.45            # deploy/sim.toml: the wheels' cmd_timeout_ms, the ir's stale_ms
LIMIT_S = 0.5               # the guarantee
SHORT = str(ROOT / "tests/data/short.toml")


@dataclass
class Seen:
    stamp_ns: int
    body: dict


class Recorder:
    """Every message on some topics, in arrival order."""

    def __init__(self, session, watched):
        self.lock = threading.Lock()
        self.got: dict[str, list[Seen]] = {t.name: [] for t in watched}
        self.subs = [session.declare_subscriber(K.of(t), lambda s, n=t.name: self._on(n, s)) for t in watched]

    def _on(self, name: str, sample) -> None:
        msg = codec.decode(sample.payload.to_bytes())
        with self.lock:
            self.got[name].append(Seen(msg.stamp_ns, dict(msg.body)))

    def of(self, topic) -> list[Seen]:
        with self.lock:
            return list(self.got[topic.name])

    def latest(self, topic) -> Seen | None:
        seen = self.of(topic)
        return seen[-1] if seen else None

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


def wheels_stopped(body: dict) -> bool:
    return body["right_radps"] == 0.0 and body["left_radps"] == 0.0


def humanoid_stopped(body: dict) -> bool:
    return body["command"] == "stop"


def freeze(pid: int, rec: Recorder, command, drive, stopped) -> tuple[float, int]:
    """SIGSTOP the source ``pid`` for FROZEN_S, then SIGCONT: the delay from its last command on ``command`` to the
    first stop on ``drive``, and the instant (ns) it went on."""
    os.kill(pid, signal.SIGSTOP)
    frozen_ns = time.time_ns()
    try:
        time.sleep(FROZEN_S)
    finally:
        os.kill(pid, signal.SIGCONT)
    cont_ns = time.time_ns()
    last = [m for m in rec.of(command) if m.stamp_ns < cont_ns][-1]
    assert 0 <= frozen_ns - last.stamp_ns < 300_000_000, "the source was not publishing when it was frozen"
    applied = [m for m in rec.of(drive) if m.stamp_ns <= last.stamp_ns]
    assert applied and not stopped(applied[-1].body), "the robot was not moving when its source froze"
    stop = next((m for m in rec.of(drive) if m.stamp_ns > last.stamp_ns and stopped(m.body)), None)
    assert stop is not None and stop.stamp_ns < cont_ns, "the robot did not stop while its source was frozen"
    return (stop.stamp_ns - last.stamp_ns) * 1e-9, cont_ns


def resumed(rec: Recorder, command, drive, since_ns: int, same) -> bool:
    """After ``since_ns`` the source commands again and the actuator applies what it commands."""
    cmds = [m for m in rec.of(command) if m.stamp_ns > since_ns]
    applied = [m for m in rec.of(drive) if m.stamp_ns > since_ns]
    return bool(cmds) and bool(applied) and any(same(a.body, c.body) for a in applied[-3:] for c in cmds[-5:])


def same_speeds(a: dict, b: dict) -> bool:
    return abs(a["right_radps"] - b["right_radps"]) < 1e-9 and abs(a["left_radps"] - b["left_radps"]) < 1e-9


def check_delay(what: str, delay_s: float) -> None:
    print(f"[mux] {what}: stop {delay_s * 1e3:.1f} ms after the last command")
    assert TIMEOUT_S - 0.001 <= delay_s <= LIMIT_S, (what, delay_s)


def teleop(session, topic, msg_of, seconds: float, rate_hz: float = 20.0) -> tuple[int, int]:
    """Publish as a teleop client for ``seconds``: the first and the last command's stamps."""
    pub = session.declare_publisher(K.of(topic))
    try:
        assert wait_for(lambda: pub.matching_status.matching, 5), "no driver listens on the teleop key"
        first = last = time.time_ns()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            last = time.time_ns()
            pub.put(codec.encode_msg(msg_of(last), topic.frame))
            time.sleep(1.0 / rate_hz)
        return first, last
    finally:
        pub.undeclare()


def health(session, service: str) -> dict | None:
    """A service's latest health fields (its status queryable answers at once)."""
    for reply in session.get(K.status_of(service), timeout=1.0):
        if reply.ok is not None:
            return codec.decode(reply.ok.payload.to_bytes())["fields"]
    return None


def reports(session, service: str, check) -> bool:
    fields = health(session, service)
    return fields is not None and check(fields)


def test_a_frozen_mission_stops_the_wheels_within_half_a_second_and_a_teleop_client_preempts_it(tmp_path, fault_report):
    with launched(tmp_path) as run, client_session(run.port) as session:   # no scenario: the mission drives
        rec = Recorder(session, [topics.WHEEL_CMD_MISSION, topics.SIM_KAREL_DRIVE])
        assert wait_for(lambda: (m := rec.latest(topics.SIM_KAREL_DRIVE)) is not None and not wheels_stopped(m.body),
                        40), run.output()
        mission = pid_of(run.proc.pid, "mission")
        delays = []
        for rep in range(3):
            time.sleep(0.5)
            delay, cont = freeze(mission, rec, topics.WHEEL_CMD_MISSION, topics.SIM_KAREL_DRIVE, wheels_stopped)
            check_delay(f"mission frozen ({rep + 1}), Karel's wheels", delay)
            delays.append(delay)
            assert wait_for(lambda c=cont: resumed(rec, topics.WHEEL_CMD_MISSION, topics.SIM_KAREL_DRIVE, c, same_speeds)
                            and not wheels_stopped(rec.latest(topics.SIM_KAREL_DRIVE).body), 5), \
                "the mission did not drive again after SIGCONT"

        # a teleop client turns Karel on the spot: at once, and the mission drives again its timeout after it
        first, last = teleop(session, topics.WHEEL_CMD_TELEOP,
                             lambda t: WheelCmd(stamp_ns=t, right_radps=1.0, left_radps=-1.0), 1.0)
        time.sleep(1.0)
        drive = [m for m in rec.of(topics.SIM_KAREL_DRIVE) if m.stamp_ns >= first]
        spin = [m for m in drive if (m.body["right_radps"], m.body["left_radps"]) == (1.0, -1.0)]
        assert spin and spin[0].stamp_ns - first < 100_000_000, "teleop did not preempt the mission at once"
        during = [m for m in drive if spin[0].stamp_ns <= m.stamp_ns <= last]
        assert all(m in spin for m in during), "the mission drove while teleop was fresh"
        back = next(m for m in drive if m.stamp_ns > last and m not in spin)
        mission_cmds = [m for m in rec.of(topics.WHEEL_CMD_MISSION) if m.stamp_ns <= back.stamp_ns]
        assert any(same_speeds(back.body, c.body) for c in mission_cmds[-3:]), "control did not return to the mission"
        returned_s = (back.stamp_ns - last) * 1e-9
        print(f"[mux] teleop over the mission: preempted in {(spin[0].stamp_ns - first) * 1e-6:.1f} ms, "
              f"control back {returned_s * 1e3:.1f} ms after its last command")
        assert TIMEOUT_S - 0.001 <= returned_s <= LIMIT_S, returned_s
        fault_report("SIGSTOP of the mission (a command source)", "Karel's wheels stop ≤ 0.5 s after its last command",
                     "stopped " + ", ".join(f"{d * 1e3:.0f}" for d in delays) + " ms after it; SIGCONT: it drives again")
        fault_report("A teleop client takes over", "teleop > executor > mission: at once; control returns after its "
                     "timeout", f"preempted in {(spin[0].stamp_ns - first) * 1e-6:.0f} ms, control back "
                     f"{returned_s * 1e3:.0f} ms after its last command")
        # the driver's health says who drives and how often each source was obeyed
        assert wait_for(lambda: reports(session, "wheels", lambda f: f["active_source"] == "mission"
                                        and f["source_stops"] >= 3 and f["watchdog_stops"] >= 3
                                        and f["sources"]["teleop"]["applied"] >= 10
                                        and f["sources"]["mission"]["shadowed"] >= 10
                                        and f["sources"]["mission"]["applied"] > 100), 5), health(session, "wheels")
        rec.close()


def walking(rec: Recorder) -> bool:
    cmd, drive = rec.latest(topics.IR_CMD_EXECUTOR), rec.latest(topics.SIM_HUMANOID_DRIVE)
    return cmd is not None and drive is not None and not humanoid_stopped(cmd.body) and not humanoid_stopped(drive.body)


def driving(rec: Recorder) -> bool:
    cmds = rec.of(topics.WHEEL_CMD_EXECUTOR)[-3:]
    drive = rec.latest(topics.SIM_KAREL_DRIVE)
    return len(cmds) == 3 and not any(wheels_stopped(c.body) for c in cmds) and drive is not None \
        and not wheels_stopped(drive.body)


def test_a_frozen_executor_stops_both_robots_within_half_a_second_and_a_teleop_client_preempts_it(tmp_path, fault_report):
    with launched(tmp_path, extra_args=["--scenario", SHORT]) as run, client_session(run.port) as session:
        rec = Recorder(session, [topics.IR_CMD_EXECUTOR, topics.WHEEL_CMD_EXECUTOR, topics.SIM_HUMANOID_DRIVE,
                                 topics.SIM_KAREL_DRIVE])
        assert wait_for(lambda: walking(rec), 60), run.output()          # the plan's first walk
        executor = pid_of(run.proc.pid, "executor")
        time.sleep(0.3)
        delay, cont = freeze(executor, rec, topics.IR_CMD_EXECUTOR, topics.SIM_HUMANOID_DRIVE, humanoid_stopped)
        check_delay("executor frozen, the humanoid", delay)
        humanoid_delay = delay
        assert wait_for(lambda: resumed(rec, topics.IR_CMD_EXECUTOR, topics.SIM_HUMANOID_DRIVE, cont,
                                        lambda a, c: a["command"] == c["command"]), 5), \
            "the executor did not command the humanoid again after SIGCONT"

        assert wait_for(lambda: driving(rec), 40), "Karel never drove"      # Karel's move after the walk
        time.sleep(0.2)
        delay, cont = freeze(executor, rec, topics.WHEEL_CMD_EXECUTOR, topics.SIM_KAREL_DRIVE, wheels_stopped)
        check_delay("executor frozen, Karel's wheels", delay)
        fault_report("SIGSTOP of the executor (a command source)", "both robots stop ≤ 0.5 s after its last command",
                     f"the humanoid stopped {humanoid_delay * 1e3:.0f} ms, Karel {delay * 1e3:.0f} ms after it; "
                     "SIGCONT: it commands again")
        assert wait_for(lambda: resumed(rec, topics.WHEEL_CMD_EXECUTOR, topics.SIM_KAREL_DRIVE, cont, same_speeds),
                        5), "the executor did not command the wheels again after SIGCONT"

        # a teleop client turns the humanoid: at once, and the executor commands it again after the timeout
        first, last = teleop(session, topics.IR_CMD_TELEOP, lambda t: IrCmd(stamp_ns=t, command="turn_left"), 1.0)
        time.sleep(1.0)
        drive = [m for m in rec.of(topics.SIM_HUMANOID_DRIVE) if m.stamp_ns >= first]
        turns = [m for m in drive if m.body["command"] == "turn_left"]
        assert turns and turns[0].stamp_ns - first < 250_000_000, "teleop did not preempt the executor"
        back = next((m for m in drive if m.stamp_ns > last and m.body["command"] != "turn_left"), None)
        assert back is not None, "control did not return to the executor"
        executor_cmds = [m for m in rec.of(topics.IR_CMD_EXECUTOR) if m.stamp_ns <= back.stamp_ns]
        assert back.body["command"] == executor_cmds[-1].body["command"]
        returned_s = (back.stamp_ns - last) * 1e-9
        print(f"[mux] teleop over the executor: preempted in {(turns[0].stamp_ns - first) * 1e-6:.1f} ms, control "
              f"back {returned_s * 1e3:.1f} ms after its last command")
        # the executor's code goes out at the timeout, or the IR gap (200 ms) after a code the teleop had sent
        assert TIMEOUT_S - 0.001 <= returned_s <= TIMEOUT_S + 0.2 + 0.05, returned_s
        assert wait_for(lambda: reports(session, "ir", lambda f: f["active_source"] == "executor"
                                        and f["source_stops"] >= 1 and f["sources"]["teleop"]["applied"] >= 10
                                        and f["sources"]["executor"]["shadowed"] >= 10), 5), health(session, "ir")
        rec.close()


@pytest.mark.soak
def test_soak_the_stop_delay_over_many_freezes_of_the_mission(tmp_path, fault_report):
    """`make faults`: 20 freezes of the mission, the delays' spread printed; every one within 0.5 s."""
    with launched(tmp_path) as run, client_session(run.port) as session:
        rec = Recorder(session, [topics.WHEEL_CMD_MISSION, topics.SIM_KAREL_DRIVE])
        assert wait_for(lambda: (m := rec.latest(topics.SIM_KAREL_DRIVE)) is not None and not wheels_stopped(m.body),
                        40), run.output()
        mission = pid_of(run.proc.pid, "mission")
        delays = []
        for _ in range(20):
            time.sleep(0.6)
            assert wait_for(lambda: not wheels_stopped(rec.latest(topics.SIM_KAREL_DRIVE).body), 5)
            delays.append(freeze(mission, rec, topics.WHEEL_CMD_MISSION, topics.SIM_KAREL_DRIVE, wheels_stopped)[0])
        rec.close()
    ms = sorted(d * 1e3 for d in delays)
    print(f"[mux] soak: {len(ms)} freezes, stop after the last command: min {ms[0]:.1f} ms, "
          f"median {ms[len(ms) // 2]:.1f} ms, max {ms[-1]:.1f} ms")
    assert all(TIMEOUT_S - 0.001 <= d <= LIMIT_S for d in delays), ms
    fault_report("Soak: the mission SIGSTOPped 20 times", "each stop ≤ 0.5 s after its last command",
                 f"min {ms[0]:.0f}, median {ms[len(ms) // 2]:.0f}, max {ms[-1]:.0f} ms")
