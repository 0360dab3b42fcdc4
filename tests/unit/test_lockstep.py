"""shared.lockstep over real Zenoh sessions on loopback: rounds, delivery at the next instant, tags."""

from __future__ import annotations

import threading

import numpy as np

from shared import codec, topics
from shared.bus import Bus, BusConfig
from shared.lockstep import SIM_T0_NS, LockstepRunner
from shared.messages import Pose2D
from shared.node import Node
from shared.sim_clock import Coordinator
from tandem.launcher import free_port
from tests.integration.harness import wait_for


def pose(stamp_ns: int, x: float) -> Pose2D:
    return Pose2D(stamp_ns=stamp_ns, pose=np.array([x, 0.0, 0.0]), cov=np.eye(3))


class Source(Node):
    """Every 0.1 s a pose on karel/pose."""

    def __init__(self):
        super().__init__("source")
        self.out = self.publisher(topics.KAREL_POSE)
        self.every(0.1, lambda now: self.out.put(pose(now, (now - SIM_T0_NS) / 1e9)))


class Relay(Node):
    """Each karel/pose doubled on humanoid/pose, as it is handled."""

    def __init__(self):
        super().__init__("relay")
        self.out = self.publisher(topics.HUMANOID_POSE)
        self.got: list[tuple[int, int]] = []            # (handled at, stamp), simulated ns from the start
        self.subscribe(topics.KAREL_POSE, self.on)
        self.every(0.05, lambda now: None)              # instants between the source's

    def on(self, m: Pose2D) -> None:
        self.got.append((self.now_ns() - SIM_T0_NS, m.stamp_ns - SIM_T0_NS))
        self.out.put(pose(self.now_ns(), 2 * m.pose[0]))


class Sink(Node):
    def __init__(self):
        super().__init__("sink")
        self.got: list[tuple[int, float]] = []
        self.subscribe(topics.HUMANOID_POSE, lambda m: self.got.append((self.now_ns() - SIM_T0_NS, m.pose[0])))


class Worker(Node):
    """Every 0.1 s a computation that Node.work models as taking 30 ms; its result goes out on humanoid/pose."""

    def __init__(self):
        super().__init__("worker")
        self.out = self.publisher(topics.HUMANOID_POSE)
        self.done: list[tuple[int, int, str]] = []      # (started at, then called at, the computing thread)
        self.every(0.1, self.tick)
        self.every(0.01, lambda now: None)             # the world's step: instants in between

    def tick(self, now: int) -> None:
        started = now - SIM_T0_NS
        self.work(lambda: (started, threading.current_thread().name), self.then, 0.03)

    def then(self, result: tuple[int, str]) -> None:
        self.done.append((result[0], self.now_ns() - SIM_T0_NS, result[1]))
        self.out.put(pose(self.now_ns(), result[0] / 1e9))


class Glancer(Node):
    """Keeps only the newest karel/pose (a kept input) and looks at it every 0.35 s."""

    def __init__(self):
        super().__init__("glancer")
        self.newest: float | None = None
        self.handled = 0
        self.seen: list[tuple[int, float | None]] = []
        self.subscribe(topics.KAREL_POSE, self.on, latest=True, kept=True)
        self.every(0.35, lambda now: self.seen.append((now - SIM_T0_NS, self.newest)))

    def on(self, m: Pose2D) -> None:
        self.newest = float(m.pose[0])
        self.handled += 1


def run_rounds(seconds: float, forge=None, nodes: list[Node] | None = None) -> tuple[list[Node], Coordinator]:
    port = free_port()
    stop = threading.Event()
    with Bus(BusConfig(listen=[f"tcp/127.0.0.1:{port}"], connect=[]), "launcher") as hub:
        nodes, buses, threads = nodes or [Source(), Relay(), Sink()], [], []
        for n in nodes:
            bus = Bus(BusConfig(listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"]), n.name).__enter__()
            buses.append(bus)
            threads.append(threading.Thread(target=LockstepRunner(n, bus, stop).run, daemon=True))
            threads[-1].start()
        clock = Coordinator(hub, [n.name for n in nodes], alive=lambda _n: True,
                            until_ns=SIM_T0_NS + int(seconds * 1e9))
        clock.start()
        if forge is not None:
            forge(hub)
        assert clock.finished.wait(60), "the rounds did not reach their end"
        stop.set()
        clock.stop()
        for th in threads:
            th.join(10)
        for bus in buses:
            bus.__exit__(None, None, None)
    return nodes, clock


def test_a_message_is_handled_at_the_next_instant_in_order_and_nothing_is_lost():
    (source, relay, sink), clock = run_rounds(2.0)
    # the source publishes at 0.1, 0.2, ... s; the relay handles each at the next instant (its own 50 ms tick)
    # (the one published in the last round, at 2.0 s, is handled in one more round at that instant: none lost)
    assert relay.got == [(t + 50_000_000, t) for t in range(100_000_000, 2_000_000_000, 100_000_000)] + [
        (2_000_000_000, 2_000_000_000)], relay.got
    # and the sink the relay's 50 ms later again (the source's next instant or the relay's)
    assert [t for t, _ in sink.got[:19]] == [t + 100_000_000 for t in range(100_000_000, 1_900_000_001, 100_000_000)]
    assert [x for _, x in sink.got[:19]] == [2 * round(0.1 * k, 1) for k in range(1, 20)]
    # the start at 0, one per 50 ms instant, and one more at 2.0 s for what the round at 2.0 s published
    assert clock.sim_s == 2.0 and clock.round == 42


def test_a_message_from_outside_or_with_a_forged_tag_is_heard_between_rounds_and_counted():
    def forge(hub: Bus) -> None:
        pub = hub.session.declare_publisher(hub.keys.of(topics.KAREL_POSE))
        assert wait_for(lambda: pub.matching_status.matching, 5)   # a put before the match can be lost
        payload = codec.encode_msg(pose(SIM_T0_NS, 99.0))
        pub.put(payload, attachment=b"\xc1not a tag")
        pub.put(payload)
    (source, relay, sink), _ = run_rounds(1.0, forge)
    assert relay.counters.get("bad_tags") == 1
    outside = [stamp for _, stamp in relay.got if stamp == 0]
    assert len(outside) == 2                                 # both heard, neither lost, no round waited for them
    assert len(relay.got) == 10 + 2                          # the source's ten (the last at the stop) and these


def test_work_runs_off_the_rounds_and_hands_its_result_over_its_modelled_time_later():
    (worker, sink), _ = run_rounds(1.0, nodes=[Worker(), Sink()])
    main = {t.name for t in threading.enumerate()}
    assert [(a, b) for a, b, _ in worker.done] == [(t, t + 30_000_000) for t in range(100_000_000, 1_000_000_000,
                                                                                       100_000_000)]
    assert all(name.startswith("worker-work") for *_, name in worker.done) and not main & {worker.done[0][2]}
    # published when handed over, heard at the next instant (the worker's 10 ms step)
    assert [t for t, _ in sink.got] == [t + 40_000_000 for t in range(100_000_000, 1_000_000_000, 100_000_000)]


def test_work_is_done_at_once_on_the_handler_thread_in_process():
    from shared.localbus import LocalBus
    bus = LocalBus(t0_ns=SIM_T0_NS)
    worker = bus.add(Worker())
    bus.run_until(SIM_T0_NS + 250_000_000)
    assert [(a, b) for a, b, _ in worker.done] == [(100_000_000, 100_000_000), (200_000_000, 200_000_000)]
    assert worker.done[0][2] == threading.current_thread().name


def test_a_kept_input_waits_for_the_nodes_next_round_and_is_then_what_it_would_have_been():
    (source, glancer), clock = run_rounds(2.0, nodes=[Source(), Glancer()])
    # at each look, the newest pose published before that instant (every 0.1 s, x = its time), as if each
    # had been handled in the round after it
    assert glancer.seen == [(t, round(((t - 1) // 100_000_000) * 0.1, 1))
                            for t in range(350_000_000, 2_000_000_000, 350_000_000)]
    # the glancer was in no round for a pose alone: the start, its 5 looks and its status's 1 s timer (of 24
    # rounds), and in each it handled at most two (the newest of the rounds before, the newest of the last)
    members = clock.memberships["glancer"]
    assert members <= 1 + 5 + 2 + 1 and clock.round == 24, (members, clock.round)
    assert glancer.handled <= 2 * members < 20


def test_the_coordinator_counts_the_cpu_each_process_spent_while_the_rounds_ran():
    """``cpu()`` snapshots at the first round and after the last: ``cpu_s_of`` is their difference (all of a
    process's own when its pid changed: a restart), set before ``finished``."""
    snaps = iter([{"a": (10, 1.0), "b": (11, 2.0)}, {"a": (10, 1.75), "b": (12, 0.5), "c": (13, 0.25)}])
    port = free_port()
    stop = threading.Event()
    with Bus(BusConfig(listen=[f"tcp/127.0.0.1:{port}"], connect=[]), "launcher") as hub:
        node = Source()
        bus = Bus(BusConfig(listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"]), node.name).__enter__()
        th = threading.Thread(target=LockstepRunner(node, bus, stop).run, daemon=True)
        th.start()
        clock = Coordinator(hub, [node.name], alive=lambda _n: True, until_ns=SIM_T0_NS + 300_000_000,
                            cpu=lambda: next(snaps))
        clock.start()
        assert clock.finished.wait(60)
        assert clock.cpu_s_of == {"a": 0.75, "b": 0.5, "c": 0.25}
        stop.set()
        clock.stop()
        th.join(10)
        bus.__exit__(None, None, None)
