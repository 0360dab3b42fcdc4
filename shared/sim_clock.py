"""The simulation clock's coordinator, in the launcher: one lockstep round per instant (docs/clock.md).

Each round it sends a go to each member, on ``tandem/clock/go/<service>``, naming the round's members and the
messages each must have, collects the members' acknowledgements, and moves
simulated time to the earliest timer due anywhere; the members run
:class:`shared.lockstep.LockstepRunner`.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable

import zenoh

from shared.bus import Bus
from shared.lockstep import SIM_T0_NS, WARN_WAIT_S, pack, unpack

log = logging.getLogger(__name__)


class Coordinator:
    """Simulated time for the processes of one deployment: one round per instant, until stopped.

    ``members`` names the processes to wait for before the first round;
    ``alive(name)`` tells whether one still runs (a process that exits is
    left out of the rounds, and joins again when its restart says hello).
    ``speed``: simulated seconds per real second at most (0: no limit).
    """

    def __init__(self, bus: Bus, members: list[str], alive: Callable[[str], bool], speed: float = 0.0,
                 until_ns: int | None = None, cpu: Callable[[], dict[str, tuple[int, float]]] | None = None):
        assert bus.session is not None
        self.bus, self.expected, self.alive, self.speed = bus, set(members), alive, speed
        #: ``cpu()``: each process's (pid, CPU seconds so far); then ``cpu_s_of``: the CPU seconds each spent
        #: while the rounds ran (from the first round to the last)
        self._cpu, self.cpu_s_of = cpu, {}
        self.until_ns = until_ns
        self.t_ns = SIM_T0_NS
        self.round = 0
        self.wall_s = 0.0
        self.stopped = threading.Event()
        self.finished = threading.Event()      # simulated time reached ``until_ns``
        self._cv = threading.Condition()
        self._acks: dict[str, dict] = {}
        self._unacked: set[str] = set()          # the members of the round going on that have not acknowledged
        self._last = ""                          # and the one that acknowledged last
        self._hellos: dict[str, list[str]] = {}
        self._subs: dict[str, list[zenoh.KeyExpr]] = {}
        self._kept_subs: dict[str, list[zenoh.KeyExpr]] = {}     # kept inputs: handled at the node's next round
        self._deferred: collections.Counter = collections.Counter()  # their messages each node has not had yet
        self._next_due: dict[str, int | None] = {}
        self._expect: dict[str, int] = {}        # messages of the last round each node must have
        #: real seconds each node kept the clock waiting: from a round's go to its acknowledgement, when it was
        #: the last of the round (who sets the pace)
        self.pacing: collections.Counter = collections.Counter()
        self.memberships: collections.Counter = collections.Counter()    # how many rounds each node was in
        self._matches: dict[tuple[str, str], int] = {}
        self._gos: dict[str, zenoh.Publisher] = {}      # each member's go key: a round wakes its members only
        self._sub = bus.session.declare_subscriber(bus.keys.clock_ack("*"), self._on_ack)
        self._thread: threading.Thread | None = None

    @property
    def sim_s(self) -> float:
        return (self.t_ns - SIM_T0_NS) / 1e9

    @property
    def speed_factor(self) -> float:
        """Simulated seconds per real second so far."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0

    def _on_ack(self, sample: zenoh.Sample) -> None:
        body = unpack(sample.payload.to_bytes())
        with self._cv:
            if body.get("hello"):
                self._hellos[body["node"]] = (body["subscribes"], body.get("kept", []))
                self._cv.notify_all()
            else:
                self._acks[body["node"]] = body
                if body["node"] in self._unacked:
                    self._unacked.discard(body["node"])
                    if not self._unacked:            # the round's last: one wake-up a round, not one an ack
                        self._last = body["node"]
                        self._cv.notify_all()

    def stop_at(self, t_ns: int) -> None:
        """Run no round after simulated time ``t_ns`` (then ``finished`` is set)."""
        self.until_ns = t_ns if self.until_ns is None else min(self.until_ns, t_ns)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="sim-clock", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self.stopped.set()
        with self._cv:
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(5.0)
        try:
            self._sub.undeclare()
            for pub in self._gos.values():
                pub.undeclare()
        except zenoh.ZError:
            pass

    def _admit(self) -> list[str]:
        """The processes that said hello since the last round: they join this one."""
        with self._cv:
            new = {n: s for n, s in self._hellos.items() if n not in self._subs}
            self._hellos.clear()
        for name, (subs, kept) in new.items():
            self._subs[name] = [zenoh.KeyExpr(s) for s in subs]
            self._kept_subs[name] = [zenoh.KeyExpr(s) for s in kept]
            self._next_due[name] = self.t_ns
            self._deferred.pop(name, None)
            self._matches = {k: v for k, v in self._matches.items() if k[0] != name}
            log.info("sim clock: %s joins at t = %.3f s", name, self.sim_s)
        return list(new)

    def _run(self) -> None:
        t_wait = time.monotonic()
        while not self.stopped.is_set():            # everyone before the first round
            self._admit()
            if self.expected <= set(self._subs):
                break
            if time.monotonic() - t_wait > WARN_WAIT_S:
                t_wait = time.monotonic()
                log.warning("sim clock: waiting for %s", ", ".join(sorted(self.expected - set(self._subs))))
            with self._cv:
                self._cv.wait(0.1)
        wall0 = time.monotonic()
        cpu0 = self._cpu() if self._cpu is not None else {}
        ended = False
        try:
            ended = self._rounds(wall0)
        finally:
            if self._cpu is not None:
                self.cpu_s_of = cpu_spent(cpu0, self._cpu())
            if ended:
                self.finished.set()

    def _rounds(self, wall0: float) -> bool:
        """The rounds, until stopped (False) or past ``until_ns`` (True)."""
        while not self.stopped.is_set():
            self._admit()
            dues = [d for d in self._next_due.values() if d is not None]
            if not dues:
                log.error("sim clock: no node has a timer: time cannot move")
                return False
            t = min(dues)
            if self.until_ns is not None and t > self.until_ns:
                if self._expect:           # the last round's messages, handled at its instant: none left in flight
                    self._round(self.t_ns)
                    self.round += 1
                return True
            if self.speed > 0:                       # no faster than ``speed`` x real time
                ahead = (t - SIM_T0_NS) / 1e9 / self.speed - (time.monotonic() - wall0)
                if ahead > 0 and self.stopped.wait(ahead):
                    return False
            self.t_ns = t
            self._round(t)
            self.round += 1
            self.wall_s = time.monotonic() - wall0
        return False

    def _round(self, t: int) -> None:
        """Send round ``self.round``'s go to its members (each on its own key: the others sleep on) and
        collect their acknowledgements (a member that exits is dropped); what they published is the next
        round's ``_expect``."""
        members = {n: self._expect.get(n, 0) + self._deferred.pop(n, 0) for n, d in self._next_due.items()
                   if (d is not None and d <= t) or self._expect.get(n)}
        payload = pack({"round": self.round, "t_ns": t, "members": list(members), "expect": members})
        with self._cv:
            self._unacked, self._last = set(members), ""
        for name in members:
            pub = self._gos.get(name)
            if pub is None:
                pub = self._gos[name] = self.bus.session.declare_publisher(
                    self.bus.keys.clock_go(name), congestion_control=zenoh.CongestionControl.BLOCK)
            pub.put(payload)
        self.memberships.update(members.keys())
        acks = self._collect(members)
        published: collections.Counter = collections.Counter()
        for name, ack in acks.items():
            self._next_due[name] = ack["next_due_ns"]
            published.update(ack["published"])
        self._expect = {}
        for name in self._subs:
            heard = [self._heard(name, key) for key in published]
            n = sum(count * now for count, (now, _) in zip(published.values(), heard))
            if n:
                self._expect[name] = n
            later = sum(count * deferred for count, (_, deferred) in zip(published.values(), heard))
            if later:
                self._deferred[name] += later

    def _heard(self, name: str, key: str) -> tuple[int, int]:
        """How many of ``name``'s subscriptions a message on ``key`` reaches: its ordinary inputs (they make
        the next round one of its rounds) and its kept inputs (handled whenever its next round comes)."""
        got = self._matches.get((name, key))
        if got is None:
            ke = zenoh.KeyExpr(key)
            got = self._matches[(name, key)] = (sum(1 for s in self._subs[name] if s.intersects(ke)),
                                                sum(1 for s in self._kept_subs[name] if s.intersects(ke)))
        return got

    def _collect(self, members: dict[str, int]) -> dict[str, dict]:
        waiting, got = set(members), {}
        t0 = warned = time.monotonic()
        last = ""
        while waiting and not self.stopped.is_set():
            with self._cv:
                if self._unacked:
                    self._cv.wait(0.2)
                for name in list(waiting):
                    ack = self._acks.pop(name, None)
                    if ack is not None and ack.get("round") == self.round:
                        got[name] = ack
                        waiting.discard(name)
                last = self._last
            for name in list(waiting):
                if not self.alive(name):
                    log.warning("sim clock: %s exited: left out until it restarts", name)
                    waiting.discard(name)
                    with self._cv:
                        self._unacked.discard(name)
                    self._subs.pop(name, None)
                    self._deferred.pop(name, None)
                    self._next_due.pop(name, None)
            if waiting and time.monotonic() - warned > WARN_WAIT_S:
                warned = time.monotonic()
                log.warning("sim clock: t = %.3f s round %d: waiting %.0f s for %s", self.sim_s, self.round,
                            warned - t0, ", ".join(sorted(waiting)))
        if last:
            self.pacing[last] += time.monotonic() - t0
        return got


def cpu_spent(before: dict[str, tuple[int, float]], after: dict[str, tuple[int, float]]) -> dict[str, float]:
    """CPU seconds each process spent between two ``(pid, CPU s)`` snapshots (a process restarted
    meanwhile, a new pid: all of its own)."""
    out = {}
    for name, (pid, cpu) in after.items():
        pid0, cpu0 = before.get(name, (0, 0.0))
        out[name] = round(cpu - (cpu0 if pid0 == pid else 0.0), 2)
    return out
