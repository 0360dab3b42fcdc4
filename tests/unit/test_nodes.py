"""Nodes: the same node on the in-process LocalBus (deterministic, simulated clock) and on real Zenoh sessions."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from shared import codec, topics
from shared.bus import Bus, BusConfig
from shared.dispatch import EventQueue
from shared.localbus import LocalBus
from shared.messages import IrCmd, PlanMsg, PlanRequest, Pose2D, WheelCmd
from shared.node import Node, Refused
from shared.runner import ZenohRunner
from tandem.launcher import free_port


class Source(Node):
    """Publishes a wheel command every 0.1 s, and one IR command 0.25 s after start."""

    def __init__(self):
        super().__init__("source")
        self.out = self.publisher(topics.WHEEL_CMD_EXECUTOR)
        self.ir = self.publisher(topics.IR_CMD_EXECUTOR)
        self.n = 0
        self.every(0.1, self.tick)

    def start(self):
        self.after(0.25, lambda: self.ir.put(IrCmd(stamp_ns=self.now_ns(), command="forward")))

    def tick(self, now_ns):
        self.n += 1
        self.out.put(WheelCmd(stamp_ns=now_ns, right_radps=float(self.n), left_radps=-float(self.n)))


class Sink(Node):
    def __init__(self):
        super().__init__("sink")
        self.got: list = []
        self.subscribe(topics.WHEEL_CMD_EXECUTOR, self.on_cmd)
        self.subscribe(topics.IR_CMD_EXECUTOR, self.on_ir)

    def on_cmd(self, msg: WheelCmd):
        if msg.right_radps == 3.0:
            raise RuntimeError("a handler bug")
        self.got.append(("cmd", msg.stamp_ns, msg.right_radps))

    def on_ir(self, msg: IrCmd):
        self.got.append(("ir", msg.stamp_ns, msg.command))


class Planner(Node):
    def __init__(self):
        super().__init__("planner")
        self.serve(topics.PLAN_REQUEST, self.on_request)

    def on_request(self, req: PlanRequest) -> PlanMsg:
        if req.humanoid_goal[0] < 0:
            raise Refused("goal outside the map")
        return PlanMsg.from_json(req.stamp_ns, {"status": "ok", "cost": float(req.humanoid_goal[0])})


class Asker(Node):
    def __init__(self):
        super().__init__("asker")
        self.answers: list = []
        self.plans = self.client(topics.PLAN_REQUEST, lambda r: self.answers.append({"status": r.status, "goal_x": r.cost}),
                                 lambda e: self.answers.append("error: " + e))

    def ask(self, x):
        self.plans.request(PlanRequest(stamp_ns=self.now_ns(), humanoid_goal=np.array([x, 0.0, 0.0])), 5.0)


def _run_local(wire):
    bus = LocalBus(wire=wire, raise_errors=False)
    src, sink = bus.add(Source()), bus.add(Sink())
    seen = []
    bus.tap(topics.WHEEL_CMD_EXECUTOR, lambda m: seen.append(m.right_radps))
    bus.run_for(0.55)
    return bus, src, sink, seen


def test_local_bus_runs_timers_one_shots_and_deliveries_on_its_clock():
    bus, src, sink, seen = _run_local(wire=False)
    t0 = bus.now_ns - int(0.55e9)
    cmds = [g for g in sink.got if g[0] == "cmd"]
    assert [c[2] for c in cmds] == [1.0, 2.0, 4.0, 5.0]          # the 3rd raised: counted, the node goes on
    assert [c[1] - t0 for c in cmds] == [100_000_000, 200_000_000, 400_000_000, 500_000_000]
    assert ("ir", t0 + 250_000_000, "forward") in sink.got
    assert sink.counters["handler_errors"] == 1 and seen == [1.0, 2.0, 3.0, 4.0, 5.0]


def test_local_bus_is_deterministic_and_wire_mode_changes_nothing():
    a, b = _run_local(wire=False)[2].got, _run_local(wire=True)[2].got
    assert a == b == _run_local(wire=False)[2].got


def test_a_port_takes_only_its_topic_type():
    bus = LocalBus()
    src = bus.add(Source())
    with pytest.raises(TypeError, match="WheelCmd"):
        src.out.put(IrCmd(stamp_ns=1, command="stop"))


def test_local_bus_answers_queries_and_refusals():
    bus = LocalBus(wire=True)
    bus.add(Planner())
    asker = bus.add(Asker())
    asker.ask(1.5)
    asker.ask(-1.0)
    bus.run_for(0.01)
    assert asker.answers == [{"status": "ok", "goal_x": 1.5}, "error: goal outside the map"]


# -- the same nodes on real Zenoh sessions (loopback) --------------------------------------------


class _Running:
    def __init__(self, node, cfg):
        self.stop = threading.Event()
        self.bus = Bus(cfg, node.name).__enter__()
        self.runner = ZenohRunner(node, self.bus, self.stop)
        self.thread = threading.Thread(target=self.runner.run, daemon=True)
        self.thread.start()

    def close(self):
        self.stop.set()
        self.thread.join(5.0)
        self.bus.close()


def _wait(cond, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


def test_nodes_on_zenoh_deliver_typed_messages_count_bad_payloads_and_answer_queries():
    port = free_port()
    hub_cfg = BusConfig(listen=[f"tcp/127.0.0.1:{port}"], connect=[])
    cfg = BusConfig(listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])
    hub = Bus(hub_cfg, "hub").__enter__()
    sink, asker = Sink(), Asker()
    running = [_Running(n, cfg) for n in (sink, Planner(), asker)]
    try:
        time.sleep(1.0)                                           # let the mesh connect
        src = _Running(Source(), cfg)
        running.append(src)
        assert _wait(lambda: len([g for g in sink.got if g[0] == "cmd"]) >= 5)
        assert _wait(lambda: any(g[0] == "ir" for g in sink.got))
        assert _wait(lambda: sink.counters.get("handler_errors", 0) >= 1)    # the 3rd command raised
        # a payload that does not decode as the topic's type is counted, and the node goes on
        pub = hub.session.declare_publisher(hub.keys.of(topics.WHEEL_CMD_EXECUTOR))
        pub.put(b"\x93garbage")
        pub.put(codec.encode_msg(Pose2D(stamp_ns=1, pose=np.zeros(3), cov=np.eye(3))))
        year_ahead = time.time_ns() + 365 * 86400 * 10**9                 # a valid message from the future
        pub.put(codec.encode_msg(WheelCmd(stamp_ns=year_ahead, right_radps=9.0, left_radps=9.0)))
        runner = running[0].runner
        assert _wait(lambda: runner.inputs["wheel_cmd_executor"].dropped_bad == 2)
        assert _wait(lambda: runner.inputs["wheel_cmd_executor"].dropped_future == 1)
        assert not any(g[1] == year_ahead for g in sink.got)
        n = len(sink.got)
        assert _wait(lambda: len(sink.got) > n)
        # queries: an answer and a refusal come back as events of the asking node
        asker.ask(2.0)
        asker.ask(-2.0)
        assert _wait(lambda: len(asker.answers) == 2)
        assert {"status": "ok", "goal_x": 2.0} in asker.answers
        assert any(isinstance(a, str) and a.startswith("error:") and "goal outside the map" in a for a in asker.answers)
        # health goes out on the service's status key
        status = []
        sub = hub.session.declare_subscriber(hub.keys.status_of("sink"),
                                             lambda s: status.append(codec.decode(s.payload.to_bytes())))
        assert _wait(lambda: status, 5.0)
        fields = status[-1]["fields"]
        assert fields["handler_errors"] >= 1 and fields["inboxes"]["wheel_cmd_executor"]["dropped_bad"] == 2
        sub.undeclare()
    finally:
        for r in running:
            r.close()
        hub.close()


def test_a_slow_timer_does_not_starve_the_messages_it_needs():
    """The dispatcher runs whatever came first: a message that arrived before a timer fell due goes first,
    even when the timer is always late (a camera whose render takes longer than its period)."""
    q = EventQueue()
    box = q.box(100)
    ran = []
    q.schedule(0.0, 0.01, lambda now: (ran.append("timer"), time.sleep(0.02)))   # always late
    waits = []
    for i in range(20):
        q.put(box, (ran.append, (f"msg{i}",)))
        before = 0                                             # run events until the message has run
        while True:
            fn, args = q.next_event(0.1)
            fn(*args)
            if ran[-1] == f"msg{i}" or before == 4:
                break
            before += 1
        waits.append(before)
    assert [r for r in ran if r != "timer"] == [f"msg{i}" for i in range(20)]
    assert max(waits) <= 2                     # at most the timer runs that fell due before the message came
    assert ran.count("timer") >= 10 and q.overruns > 0           # and the timer still runs, restarting late


def test_queries_of_a_higher_priority_go_first_and_a_full_queryable_box_refuses_the_newest():
    """The planner's executor key (priority 1) before its open key; a full box keeps what waits."""
    q = EventQueue()
    open_box, own_box = q.box(2), q.box(2, priority=1)
    ran = []
    assert q.offer(open_box, (ran.append, ("open 1",))) is None
    assert q.offer(open_box, (ran.append, ("open 2",))) is None
    assert q.offer(open_box, (ran.append, ("open 3",))) == 2          # refused: 2 waiting, none dropped
    assert q.offer(own_box, (ran.append, ("executor",))) is None       # arrived last
    while (event := q.next_event(0.05)) is not None:
        event[0](*event[1])
    assert ran == ["executor", "open 1", "open 2"]


def test_a_batched_box_wakes_the_dispatcher_once_its_oldest_item_has_waited(monkeypatch):
    """The recorder's box (``batch_s``): payloads coming every 1/256 s wake the sleeping dispatcher once per
    1/8 s, not once each, and go out in their order, before a timer that fell due after them; an item of an
    ordinary box wakes it at once."""
    clock = [100.0]                                    # steps that floats hold exactly
    monkeypatch.setattr(time, "monotonic", lambda: clock[0])
    q = EventQueue()
    batched, plain = q.box(1000, batch_s=0.125), q.box(10)
    wakes, handed = [], []
    q.cv.notify = lambda n=1: wakes.append(clock[0])

    def dispatch():                                    # what a woken dispatcher does: everything waiting
        while (event := q.next_event(0.0)) is not None:
            handed.append(event[1][0])

    for i in range(100):
        q.put(batched, (None, (i,)))
        if wakes and wakes[-1] == clock[0]:
            dispatch()
        clock[0] += 1 / 256
    assert [w - 100.0 for w in wakes] == [32 / 256, 65 / 256, 98 / 256]   # the oldest waited 1/8 s each time
    assert handed == list(range(99))                   # item 99 waits on
    q.schedule(0.0, None, lambda now: None)            # a timer falls due now, after item 99 came
    assert q.next_event(0.0)[1] == (99,)
    assert q.next_event(0.0)[0] is not None and not q._boxes[batched]
    q.put(plain, (None, ("plain",)))
    assert len(wakes) == 5                             # the timer's scheduling and the plain item: at once


def test_a_message_that_finds_the_node_idle_is_handled_at_once_and_never_beside_another_event():
    """run_now: on the caller's thread when nothing waits, no timer is due and no event runs; queued behind
    what waits otherwise; and while it runs the dispatcher hands out nothing (one event at a time)."""
    q = EventQueue()
    box = q.box(100)
    ran = []

    def call(fn, args):
        fn(*args)

    assert q.run_now(box, (ran.append, ("idle",)), call) and ran == ["idle"]        # at once, on this thread
    q.put(box, (ran.append, ("waiting",)))
    q.run_now(box, (ran.append, ("behind",)), call)                                 # something waits: queued
    assert ran == ["idle"]
    event = q.next_event(0.0)                                                        # the dispatcher takes one
    q.run_now(box, (ran.append, ("while dispatching",)), call)                      # and is handling it: queued
    event[0](*event[1])
    while (event := q.next_event(0.0)) is not None:
        event[0](*event[1])
    assert ran == ["idle", "waiting", "behind", "while dispatching"]
    q.schedule(0.0, None, lambda now: ran.append("timer"))                          # a timer is due: queued
    q.run_now(box, (ran.append, ("after the timer",)), call)
    while (event := q.next_event(0.0)) is not None:
        event[0](*event[1])
    assert ran[-2:] == ["timer", "after the timer"]

    closed = EventQueue(opened=False)            # the runner's, until its node has resumed its state and started
    early = closed.box(10)
    assert closed.run_now(early, (ran.append, ("before the start",)), call) and ran[-1] == "after the timer"
    closed.open()
    assert closed.next_event(0.0)[1] == ("before the start",)                       # queued, handled in turn

    inside, release, handed = threading.Event(), threading.Event(), []
    worker = threading.Thread(target=q.run_now, args=(box, (lambda: (inside.set(), release.wait(10)), ()), call))
    worker.start()
    assert inside.wait(10)                                                           # a handler runs at once...
    q.schedule(0.0, None, lambda now: handed.append("timer"))
    dispatcher = threading.Thread(target=lambda: handed.append(q.next_event(10)))
    dispatcher.start()
    dispatcher.join(0.2)
    assert handed == [] and dispatcher.is_alive()                                    # ...and nothing beside it
    release.set()
    worker.join(10)
    dispatcher.join(10)
    assert handed and handed[0] is not None                                          # then the timer goes
