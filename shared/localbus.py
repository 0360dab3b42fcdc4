"""Nodes in one process on a simulated clock: the bus of the tests and the experiments.

``LocalBus`` has the same contract as the Zenoh runner (:mod:`shared.runner`):
a node's handlers run one event at a time, a published message reaches every
subscriber of its topic, timers fire on the node's clock, queries are answered
by the serving node. It is deterministic: events run in (time, order of
scheduling) order, a message published at simulated time t is delivered at t
after the events already scheduled for t, and nothing depends on the wall
clock. ``wire=True`` sends every message through the codec (encode, validate,
decode), as the bus does.

    bus = LocalBus()
    bus.add(VisionNode(cfg, models)); bus.add(KarelEkfNode(...))
    bus.tap(topics.KAREL_POSE, poses.append)
    bus.publish(topics.IMAGE, Image(stamp_ns=..., ...))   # or a simulated driver node
    bus.run_until(t_end_ns)
"""

from __future__ import annotations

import heapq
import itertools
import logging
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from shared import codec
from shared.errors import DecodeError
from shared.messages import Msg
from shared.node import Client, Node, Refused, Served
from shared.topics import Topic

log = logging.getLogger(__name__)
T0_NS = 1_000_000_000_000        # the simulated clock's default origin (any positive stamp would do)


class LocalBus:
    def __init__(self, t0_ns: int = T0_NS, wire: bool = False, raise_errors: bool = True):
        self.now_ns = int(t0_ns)
        self.wire = wire
        self.raise_errors = raise_errors        # a failing handler stops the run (tests); else counted
        self.nodes: list[Node] = []
        self._events: list = []                 # heap of (time ns, order, fn, args)
        self._order = itertools.count()
        self._subs: dict[str, list[Callable[[Msg], None]]] = defaultdict(list)
        self._served: dict[str, Served] = {}
        self.delivered = 0

    # -- setting up ------------------------------------------------------------------

    def add(self, node: Node) -> Node:
        node._clock = lambda: self.now_ns
        node._after = lambda delay_s, fn, n=node: self.at(self.now_ns + int(delay_s * 1e9), self._guarded(n, fn))
        for port in node.ports:
            port._sink = lambda msg, t=port.topic: self.publish(t, msg)
        for inp in node.inputs:
            self._subs[inp.topic.path].append(self._guarded(node, inp.handler))
        if node.raw_inputs:
            raise ValueError(f"{node.name}: raw inputs need the real bus")
        for served in node.served:
            self._served[served.query.path] = served
        for client in node.clients:
            client._send = lambda msg, timeout_s, c=client, n=node: self._ask(n, c, msg)
        for t in node.timers:
            self._periodic(node, t.period_s, t.handler, self.now_ns + int(t.period_s * 1e9))
        self.nodes.append(node)
        self.at(self.now_ns, self._guarded(node, node.start))
        return node

    def tap(self, topic: Topic, fn: Callable[[Any], None]) -> None:
        """Observe a topic from outside (an experiment collecting the estimates)."""
        self._subs[topic.path].append(fn)

    # -- running ---------------------------------------------------------------------

    def at(self, t_ns: int, fn: Callable[..., None], *args: Any) -> None:
        """Schedule ``fn(*args)`` at simulated time ``t_ns`` (not before now)."""
        heapq.heappush(self._events, (max(int(t_ns), self.now_ns), next(self._order), fn, args))

    def publish(self, topic: Topic, msg: Msg) -> None:
        """Deliver ``msg`` to every subscriber of ``topic``, now (after the events already due now)."""
        if self.wire:
            msg = codec.decode_as(codec.encode_msg(msg, topic.frame), topic.type)
        for fn in self._subs.get(topic.path, ()):
            self.at(self.now_ns, fn, msg)

    def run_until(self, t_ns: int) -> None:
        """Run every event due at or before ``t_ns``; the clock ends at ``t_ns``."""
        while self._events and self._events[0][0] <= t_ns:
            t, _, fn, args = heapq.heappop(self._events)
            self.now_ns = t
            fn(*args)
            self.delivered += 1
        self.now_ns = max(self.now_ns, int(t_ns))

    def run_for(self, seconds: float) -> None:
        self.run_until(self.now_ns + int(seconds * 1e9))

    def stop(self) -> None:
        """Each node's ``stop`` (final commands go out and are delivered)."""
        for node in self.nodes:
            self._guarded(node, node.stop)()
        self.run_until(self.now_ns)

    # -- internals ---------------------------------------------------------------------

    def _guarded(self, node: Node, fn: Callable[..., None]) -> Callable[..., None]:
        def call(*args: Any) -> None:
            try:
                fn(*args)
            except Exception:
                if self.raise_errors:
                    raise
                node.count("handler_errors")
                log.exception("%s: a handler failed", node.name)
        return call

    def _periodic(self, node: Node, period_s: float, handler: Callable[[int], None], due_ns: int) -> None:
        def fire() -> None:
            self._guarded(node, handler)(self.now_ns)
            self._periodic(node, period_s, handler, due_ns + int(period_s * 1e9))
        self.at(due_ns, fire)

    def _ask(self, node: Node, client: Client, msg: Msg) -> None:
        served = self._served.get(client.query.path)

        def answer() -> None:
            client.pending -= 1
            if served is None:
                self._guarded(node, client.on_unserved or client.on_error)(f"{client.query.name}: nobody serves it")
                return
            try:
                req = codec.decode_as(codec.encode_msg(msg), client.query.request) if self.wire else msg
                reply = served.handler(req)
            except (Refused, DecodeError) as exc:
                self._guarded(node, client.on_error)(str(exc))
                return
            self._guarded(node, client.on_reply)(reply)
        self.at(self.now_ns, answer)

