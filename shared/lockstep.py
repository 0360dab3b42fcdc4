"""The simulation clock over the bus: every process of a deployment in lockstep (``[run] clock = "sim"``).

With the wall clock a node's timers, stamps and staleness checks follow the
host's clock, and which message a service sees first depends on thread timing
and CPU load. With the simulation clock one coordinator (the launcher's
:class:`Coordinator`) owns simulated time and every service process runs its
node on a :class:`LockstepRunner`, in rounds (docs/clock.md):

* **A round is one instant** t of simulated time. Every node that was sent
  messages in the round before handles all of them first, sorted by (sender,
  the sender's sequence number), never by arrival; then every node with a
  timer due at t fires it (in due order, then the order it was scheduled).
  What a round's handlers publish is the next round's input: a message
  published at t is handled at the next instant t' > t at which any node has
  a timer, so it takes at most the finest timer period of the deployment (the
  world's physics step, 10 ms at 100 Hz) to travel and be handled, as a
  message on a real bus takes its milliseconds. Then t moves to the earliest
  timer due anywhere.
* **Nothing is dropped and nothing is waited for by guess**: each message a
  node publishes in a round carries a Zenoh attachment, its tag ``(round,
  sender, seq)``; each node's acknowledgement of a round carries how many
  messages it published on each key and when its next timer is due; the
  coordinator, knowing every node's subscriptions, sends each node of the
  next round the number of messages it must have before it starts. A node
  waits for exactly that many.
* **The same deploy file and seed give the same run**, at any speed and under
  any load: every handler runs at a simulated instant and sees its inputs in
  an order that no thread or CPU decides (``tests/integration/test_sim_clock.py``).
* **Speed**: the coordinator holds simulated time to ``speed`` × real time
  (0: as fast as the slowest node of each round allows). One round costs a
  go message and one acknowledgement per node in it, whatever it computes.

A query of a node to another (the executor's plan request) travels as two
tagged messages (``<query key>/ask/<asker>``, ``<query key>/answer/<asker>``),
so it is answered within two instants; the queryable stays declared
for askers from outside (``tandem plan`` on a live run). What comes from
outside the deployment (an untagged message, a query of a live tool) is
handled between rounds, at the current simulated time.
"""

from __future__ import annotations

import collections
import heapq
import itertools
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import zenoh

from shared import codec
from shared.bus import Bus
from shared.errors import DecodeError
from shared.messages import Msg
from shared.node import Client, Node, Refused, Served
from shared.runner import MAX_FUTURE_NS, ZenohRunner, _Counters, health_fields

log = logging.getLogger(__name__)

#: simulated time starts at 2000-01-01T00:00:00Z in every run (a fixed origin: stamps are identical run to run)
SIM_T0_NS = 946_684_800 * 1_000_000_000
WARN_WAIT_S = 10.0           # a round waited this long for its messages (or its nodes) is logged, and again


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def unpack(data: bytes) -> Any:
    return msgpack.unpackb(data, raw=False, strict_map_key=False)


@dataclass
class _Round:
    """What a node published in one round, for its acknowledgement."""
    round: int
    published: collections.Counter = field(default_factory=collections.Counter)


class _TaggedPublisher:
    """A publisher whose puts in a round carry the round's tag and are counted for its acknowledgement."""

    def __init__(self, runner: LockstepRunner, session: zenoh.Session, key: str, schema: str, frame: str):
        self.runner, self.session, self.key, self.schema, self.frame = runner, session, key, schema, frame
        self._pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._seq = itertools.count(1)

    def put(self, body: dict[str, Any], stamp_ns: int) -> None:
        self.put_payload(codec.encode(self.schema, body, stamp_ns, self.frame, next(self._seq)))

    def put_payload(self, payload: bytes, suffix: str = "") -> None:
        """``payload`` on the key (``suffix``: on ``key/suffix``)."""
        key = f"{self.key}/{suffix}" if suffix else self.key
        rnd = self.runner._round
        tag = None
        if rnd is not None:                   # outside a round (a stop's last command): heard as from outside
            self.runner._seq += 1
            tag = pack([rnd.round, self.runner.node.name, self.runner._seq])
            rnd.published[key] += 1
        if suffix:
            self.session.put(key, payload, attachment=tag, congestion_control=zenoh.CongestionControl.BLOCK)
        else:
            self._pub.put(payload, attachment=tag)


class LockstepRunner(ZenohRunner):
    """Binds one node to an open :class:`Bus` and runs its events in the coordinator's rounds."""

    def __init__(self, node: Node, bus: Bus, stop: threading.Event, state_dir: Path | None = None):
        self.t_ns = SIM_T0_NS
        self._cv = threading.Condition()
        self._timers: list = []             # heap of (due ns, order, period ns or None, fn)
        self._order = itertools.count()
        self._gos: collections.deque = collections.deque()
        self._tagged: dict[int, list] = collections.defaultdict(list)   # per round: (sender, seq, slot, fn, args)
        self._outside: collections.deque = collections.deque()   # (fn, args) from outside the deployment
        self._round: _Round | None = None
        self._awaiting: int | None = None    # the round whose messages the node waits for (else none wakes it)
        self._seq = 0
        self._joined = False
        self._subscribed: list[str] = []
        self._subscribed_kept: list[str] = []     # kept inputs' keys: their messages make no round of their own
        self._latest_inputs: set[int] = set()
        self._pending: dict[int, collections.deque] = {}    # per client: its questions not yet answered
        self._worker: ThreadPoolExecutor | None = None       # Node.work's
        super().__init__(node, bus, stop, state_dir)

    # -- binding ---------------------------------------------------------------------

    def _bind(self) -> None:
        node, bus, session = self.node, self.bus, self.bus.session
        assert session is not None, "open the bus first"
        keys = bus.keys
        node._clock = lambda: self.t_ns
        node._after = lambda delay_s, fn: self._schedule(int(delay_s * 1e9), None, lambda _now: fn())
        node._work = self._offload
        for port in node.ports:
            pub = self._publisher(keys.of(port.topic), port.topic.type.SCHEMA, port.topic.frame)
            port._sink = lambda msg, pub=pub: pub.put(msg.body(), msg.stamp_ns)
        for n, inp in enumerate(node.inputs):
            key = keys.of(inp.topic)
            counters = self.inputs.setdefault(inp.topic.name, _Counters())
            if inp.latest:
                self._latest_inputs.add(n)
            self._listen(key, self._decoder(inp.topic.type, inp.handler, n, counters), kept=inp.kept)
        for raw in node.raw_inputs:
            counters = self.inputs.setdefault(raw.path, _Counters())
            self._listen(f"{keys.namespace}/{raw.path}", self._raw(raw.handler, counters))
        for served in node.served:
            key = keys.of(served.query)
            self._subs.append(session.declare_queryable(key, lambda q, s=served: self._from_outside(self._answer, s, q)))
            self._listen(f"{key}/ask/*", self._asked(served))
        for client in node.clients:
            key = keys.of(client.query)
            ask = self._publisher(f"{key}/ask/{node.name}")
            self._listen(f"{key}/answer/{node.name}", self._answered(client))
            self._pending[id(client)] = collections.deque()
            client._send = lambda msg, timeout_s, c=client, a=ask: self._ask(c, a, msg, timeout_s)
        self._answers = {s.query.path: self._publisher(f"{keys.of(s.query)}/answer") for s in node.served}
        for t in node.timers:
            self._schedule(int(t.period_s * 1e9), int(t.period_s * 1e9), t.handler)
        status_key = keys.status_of(node.name)
        self._health = self._publisher(status_key, "status")
        self._declared = self._declarations(status_key)
        self._latest_health = ({"state": "starting", "fields": health_fields(node, 0, self.inputs, self._declared)},
                               self.t_ns)
        self._status_key = status_key
        self._subs.append(session.declare_queryable(status_key, self._on_health_query))
        self._schedule(1_000_000_000, 1_000_000_000, self._publish_health)
        self._subs.append(session.declare_subscriber(keys.clock_go(node.name), self._on_go))
        self._acks = session.declare_publisher(keys.clock_ack(node.name),
                                               congestion_control=zenoh.CongestionControl.BLOCK)

    def _publisher(self, key: str, schema: str = "", frame: str = "") -> _TaggedPublisher:
        assert self.bus.session is not None
        return _TaggedPublisher(self, self.bus.session, key, schema, frame)

    def _listen(self, key: str, on_sample: Callable[[zenoh.Sample], None], kept: bool = False) -> None:
        assert self.bus.session is not None
        (self._subscribed_kept if kept else self._subscribed).append(key)
        self._subs.append(self.bus.session.declare_subscriber(key, on_sample))

    def _tag(self, sample: zenoh.Sample) -> tuple | None:
        """``(round, sender, seq)`` of a message published in a round; None for one from outside, or one whose
        attachment is not a tag (counted ``bad_tags``, and heard as from outside)."""
        att = sample.attachment
        if att is None:
            return None
        try:
            r, sender, seq = unpack(att.to_bytes())
            if isinstance(r, int) and isinstance(sender, str) and isinstance(seq, int):
                return r, sender, seq
        except (ValueError, TypeError, msgpack.UnpackException):
            pass
        self.node.count("bad_tags")
        return None

    def _deliver(self, sample: zenoh.Sample, fn: Callable, args: tuple, counters: _Counters | None = None,
                 slot: int = -1) -> None:
        """Into its round's batch when tagged, else among the events from outside; counted as received when
        handled (what has arrived of a round still going on is no one's business)."""
        tag = self._tag(sample)
        if counters is not None:
            fn = _counted(fn, counters)
        with self._cv:
            if tag is None:
                self._outside.append((fn, args))
                self._cv.notify()
            else:
                r, sender, seq = tag
                self._tagged[r].append((sender, seq, slot, fn, args))
                if self._awaiting is not None and r <= self._awaiting:    # only a round's batch waits for these
                    self._cv.notify()

    def _decoder(self, cls: type[Msg], handler: Callable, slot: int, counters: _Counters) -> Callable:
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                msg = codec.decode_as(sample.payload.to_bytes(), cls)
            except DecodeError as exc:
                counters.bad(str(sample.key_expr), exc)
                msg = None
            if msg is not None and sample.attachment is None and msg.stamp_ns > self.t_ns + MAX_FUTURE_NS:
                counters.dropped_future += 1
                msg = None
            # a bad payload still counts as delivered (its round must not wait for it), handled as nothing
            self._deliver(sample, handler if msg is not None else _nothing, (msg,), counters, slot)
        return on_sample

    def _raw(self, handler: Callable, counters: _Counters) -> Callable:
        clock_keys = (self.bus.keys.clock, self.bus.keys.clock + "/")

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            if key == clock_keys[0] or key.startswith(clock_keys[1]):   # the lockstep's own traffic
                return
            self._deliver(sample, lambda k, b: handler(k, b, self.t_ns), (key, sample.payload.to_bytes()), counters)
        return on_sample

    def _asked(self, served: Served) -> Callable:
        def on_sample(sample: zenoh.Sample) -> None:
            asker = str(sample.key_expr).rsplit("/", 1)[-1]
            self._deliver(sample, self._answer_tagged, (served, asker, sample.payload.to_bytes()))
        return on_sample

    def _answered(self, client: Client) -> Callable:
        def on_sample(sample: zenoh.Sample) -> None:
            self._deliver(sample, self._on_answer, (client, sample.payload.to_bytes()))
        return on_sample

    # -- queries between nodes: two tagged messages ---------------------------------------

    def _ask(self, client: Client, ask: _TaggedPublisher, msg: Msg, timeout_s: float) -> None:
        waiting = [True]                      # until answered, or expired in simulated time
        self._pending[id(client)].append(waiting)
        ask.put_payload(codec.encode_msg(msg))

        def expire() -> None:
            if waiting[0]:
                waiting[0] = False
                self._replied(client, None, f"{client.query.name}: no reply within {timeout_s:g} s")
        self._schedule(int(timeout_s * 1e9), None, lambda _now: expire())

    def _answer_tagged(self, served: Served, asker: str, payload: bytes) -> None:
        try:
            req = codec.decode_as(payload, served.query.request)
            reply = codec.encode_msg(served.handler(req))
        except (DecodeError, Refused) as exc:
            reply = _error(str(exc), self.t_ns)
        except Exception as exc:              # a bug: the asker hears of it, the process goes on
            self.node.count("handler_errors")
            log.exception("%s: answering %s failed", self.node.name, served.query.name)
            reply = _error(f"{self.node.name} failed: {exc}", self.t_ns)
        self._answers[served.query.path].put_payload(reply, asker)

    def _on_answer(self, client: Client, payload: bytes) -> None:
        pending = self._pending[id(client)]
        if not pending:
            return
        waiting = pending.popleft()           # answers come in the order of the questions
        if not waiting[0]:                    # its timeout has answered it already
            return
        waiting[0] = False
        try:
            msg = codec.decode(payload)
            if msg.schema == "status":
                self._replied(client, None, str(msg.body["fields"].get("error", "refused")))
                return
            cls = client.query.reply
            if msg.schema != cls.SCHEMA:
                raise DecodeError(f"{client.query.name}: a {msg.schema!r} reply, not {cls.SCHEMA!r}")
            self._replied(client, cls.from_body(msg.stamp_ns, msg.body), None)
        except DecodeError as exc:
            self._replied(client, None, str(exc))

    # -- time ------------------------------------------------------------------------------

    def _schedule(self, delay_ns: int, period_ns: int | None, fn: Callable[[int], None]) -> None:
        heapq.heappush(self._timers, (self.t_ns + max(0, delay_ns), next(self._order), period_ns, fn))

    def _every(self, period_s: float, fn: Callable[[int], None]) -> None:
        self._schedule(int(period_s * 1e9), int(period_s * 1e9), fn)

    def _offload(self, fn: Callable[[], Any], then: Callable[[Any], None], takes_s: float) -> None:
        """``Node.work``: ``fn`` on the worker thread now, ``then`` with its result ``takes_s`` later."""
        if self._worker is None:
            self._worker = ThreadPoolExecutor(1, thread_name_prefix=f"{self.node.name}-work")
        done = self._worker.submit(fn)
        self._schedule(int(round(takes_s * 1e9)), None, lambda _now: then(done.result()))

    def _next_due(self) -> int | None:
        return self._timers[0][0] if self._timers else None

    def _from_outside(self, fn: Callable, *args: Any) -> None:
        with self._cv:
            self._outside.append((fn, args))
            self._cv.notify()

    def _on_go(self, sample: zenoh.Sample) -> None:
        with self._cv:
            self._gos.append(unpack(sample.payload.to_bytes()))
            self._cv.notify()

    def _ack(self, body: dict) -> None:
        self._acks.put(pack({"node": self.node.name, **body}))

    # -- running -------------------------------------------------------------------------

    def run(self) -> None:
        self._restore()
        watcher = threading.Thread(target=lambda: (self.stop_flag.wait(), self._wake()), daemon=True)
        watcher.start()
        try:
            hello_due = 0.0
            while not self.stop_flag.is_set():
                if not self._joined and time.monotonic() >= hello_due:
                    # until the coordinator names it in a round (a put right after connecting can be lost)
                    self._ack({"hello": True, "subscribes": self._subscribed, "kept": self._subscribed_kept})
                    hello_due = time.monotonic() + 0.5
                go = self._next_go(timeout_s=0.5)
                if go is not None and self.node.name in go["members"]:
                    self._step(go)
        finally:
            self._round = None
            if self._worker is not None:
                self._worker.shutdown(wait=True)
            with self._cv:
                left = [(fn, args) for batch in self._tagged.values() for *_, fn, args in sorted(batch)]
                left += list(self._outside)
                self._tagged.clear()
                self._outside.clear()
            self._finish(left)

    def _wake(self) -> None:
        with self._cv:
            self._cv.notify_all()

    def _next_go(self, timeout_s: float) -> dict | None:
        """The next go of the coordinator; meanwhile what comes from outside is handled, at the current time
        (once the node has started, in its first round)."""
        deadline = time.monotonic() + timeout_s
        while not self.stop_flag.is_set():
            with self._cv:
                if not self._gos and not (self._outside and self._joined):
                    self._cv.wait(max(0.0, deadline - time.monotonic()))
                if self._gos:
                    return self._gos.popleft()
                outside = list(self._outside) if self._joined else []
                if self._joined:
                    self._outside.clear()
            for fn, args in outside:
                self._call(fn, args)
            if time.monotonic() >= deadline:
                return None
        return None

    def _step(self, go: dict) -> None:
        """One round: the messages of the round before, then the timers due."""
        r, t = go["round"], go["t_ns"]
        self.t_ns = t
        self._round = _Round(r)
        if not self._joined:                 # the first round it is in: timers count from now, then it starts
            self._joined = True
            self._timers = [(t + (due - SIM_T0_NS), o, per, fn) for due, o, per, fn in self._timers]
            heapq.heapify(self._timers)
            self._call(self.node.start, ())
        for fn, args in self._batch(r - 1, go["expect"][self.node.name]):
            self._call(fn, args)
        while self._timers and self._timers[0][0] <= t:
            due, _, period, fn = heapq.heappop(self._timers)
            if period is not None:
                heapq.heappush(self._timers, (due + period, next(self._order), period, fn))
            self._call(fn, (t,))
        rnd, self._round = self._round, None
        self._ack({"round": r, "published": dict(rnd.published), "next_due_ns": self._next_due()})

    def _batch(self, r: int, expected: int) -> list[tuple[Callable, tuple]]:
        """The ``expected`` messages of round ``r`` and before, once all are in: a kept input's from rounds
        before ``r`` (they wait for the node's next round), its newest only, first; then round ``r``'s by
        sender and sequence, a latest input's newest only."""
        t0 = warned = time.monotonic()
        with self._cv:
            self._awaiting = r
            while self._held(r) < expected and not self.stop_flag.is_set():
                self._cv.wait(0.5)
                if time.monotonic() - warned > WARN_WAIT_S:
                    warned = time.monotonic()
                    log.warning("%s: round %d: %d of %d messages after %.0f s", self.node.name, r,
                                self._held(r), expected, warned - t0)
            self._awaiting = None
            earlier = [e for k in sorted(k for k in self._tagged if k < r)      # round by round
                       for e in sorted(self._tagged.pop(k), key=lambda e: e[:2])]
            batch = sorted(self._tagged.pop(r, ()), key=lambda e: e[:2])
        return _newest_of_latest(earlier, self._latest_inputs) + _newest_of_latest(batch, self._latest_inputs)

    def _held(self, r: int) -> int:
        return sum(len(v) for k, v in self._tagged.items() if k <= r)


def _newest_of_latest(batch: list[tuple], latest: set[int]) -> list[tuple[Callable, tuple]]:
    """``(fn, args)`` of a sorted batch of ``(sender, seq, slot, fn, args)``, a latest slot's last only."""
    newest = {slot: i for i, (_, _, slot, _, _) in enumerate(batch) if slot in latest}
    return [(fn, args) for i, (_, _, slot, fn, args) in enumerate(batch) if slot not in latest or newest[slot] == i]


def _counted(fn: Callable, counters: _Counters) -> Callable:
    def handle(*args: Any) -> None:
        counters.received += 1
        fn(*args)
    return handle


def _nothing(*_args: Any) -> None:
    """A message that did not decode: it was counted, and its round has it."""


def _error(reason: str, stamp_ns: int) -> bytes:
    return codec.encode("status", {"state": "error", "fields": {"error": reason}}, stamp_ns)
