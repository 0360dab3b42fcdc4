"""A node on the Zenoh bus, on the wall clock: how a service process runs (``shared.serving``).

``ZenohRunner(node, bus, stop).run()`` declares a subscriber,
publisher or queryable per declaration of the node, then dispatches events one
at a time on the calling thread until SIGINT/SIGTERM:

* a subscriber's callback (Zenoh's thread) decodes the payload into the
  topic's message type and queues it; a payload that does not decode is
  counted (``inputs.<topic>.dropped_bad``) and dropped; a full queue drops its
  oldest message (``dropped_overflow``); ``latest`` inputs keep only the newest;
  a message that finds the node idle (nothing waiting, no timer due, no event
  being handled) is handled at once on that callback's thread instead, unless
  its input keeps only the newest (``latest``, or a box of one): the same
  order, one event at a time, a thread's wake-up saved;
* the dispatcher runs whatever comes first in time: the oldest waiting
  message (arrival order across inputs) or the timer that fell due before it
  arrived (queries of a queryable served with a higher ``priority`` go before
  the other waiting messages); it blocks in between, so a message is handled as soon as it
  arrives, never on a polling period, and a slow timer cannot starve the
  messages (nor they the timer);
* a handler that raises is logged and counted (``handler_errors``); the
  process goes on;
* a query that finds its queryable's queue full (``depth``) gets a busy error
  reply at once (``queries_refused_busy``);
* at SIGINT/SIGTERM the events already queued are still handled, then the
  node's ``stop`` runs (final commands, closing files) while its ports work;
* every second the service's health (the node's counters and
  :meth:`Node.health`, the inputs' counters, timer overruns, and what the node
  declared: the keys it publishes, subscribes, serves and asks) goes out on
  ``service/<name>/status``; a query on that key gets the latest of them at
  once, from Zenoh's thread (``tandem list`` and ``tandem info`` ask it);
* a typed message stamped more than 2 s ahead of this host's clock is
  dropped and counted (``dropped_future``), as a payload that does not decode is
  (``dropped_bad``);
* what a node keeps (:meth:`Node.keep`) is written to the run folder's
  ``state/<service>.json`` at its period, and a restarted process of the same
  service finds it as ``node.restored`` before ``start``.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from shared import codec
from shared.bus import Bus, NotServed
from shared.dispatch import EventQueue
from shared.errors import DecodeError
from shared.messages import Msg
from shared.node import Client, Node, Refused, Served
from shared.topics import status_of

log = logging.getLogger(__name__)


#: a message stamped further ahead of this host's clock is refused (a clock gone wrong, a hostile sender);
#: the hosts of a deployment agree far better than this
MAX_FUTURE_NS = 2_000_000_000


class _Counters:
    def __init__(self) -> None:
        self.received = self.dropped_bad = self.dropped_overflow = self.dropped_future = 0
        self._last_warn = 0.0

    def bad(self, key: str, exc: Exception) -> None:
        self.dropped_bad += 1
        now = time.monotonic()
        if now - self._last_warn > 5.0:
            self._last_warn = now
            log.warning("dropped bad payload on %s (%d so far): %s", key, self.dropped_bad, exc)

    def as_dict(self) -> dict[str, int]:
        return {"received": self.received, "dropped_bad": self.dropped_bad, "dropped_overflow": self.dropped_overflow,
                "dropped_future": self.dropped_future}


def health_fields(node: Node, overruns: int, inputs: dict[str, _Counters],
                  declared: dict[str, list[str]]) -> dict[str, Any]:
    """The ``fields`` of a service's health status (service/<name>/status; docs/bus.md, Status topics)."""
    return {**node.counters, **node.health(), "overruns": overruns,
            "inboxes": {name: c.as_dict() for name, c in inputs.items()}, "declared": declared}


class ZenohRunner:
    """Binds one node to an open :class:`Bus` and runs its events; see the module docstring."""

    def __init__(self, node: Node, bus: Bus, stop: threading.Event, state_dir: Path | None = None):
        """``state_dir``: where the node's :meth:`~shared.node.Node.keep` state is saved and found again."""
        self.node, self.bus, self.stop_flag = node, bus, stop
        self.state_path = None if state_dir is None else Path(state_dir) / f"{node.name}.json"
        self.queue = EventQueue(opened=False)   # nothing is handled before the node has resumed and started
        self.inputs: dict[str, _Counters] = {}
        self._subs: list = []
        self._bind()
        bus.announce()         # alive once every input is declared: the launcher starts the next stage then

    # -- binding ---------------------------------------------------------------------

    def _bind(self) -> None:
        node, bus, session = self.node, self.bus, self.bus.session
        assert session is not None, "open the bus first"
        node._clock = time.time_ns
        node._after = lambda delay_s, fn: self.queue.schedule(delay_s, None, lambda _now: fn())
        for port in node.ports:
            pub = bus.publisher(bus.keys.of(port.topic), port.topic.type.SCHEMA, port.topic.frame)
            port._sink = lambda msg, pub=pub: pub.put(msg.body(), msg.stamp_ns)
        for inp in node.inputs:
            key = bus.keys.of(inp.topic)
            counters = self.inputs.setdefault(inp.topic.name, _Counters())
            box = self.queue.box(1 if inp.latest else inp.depth)
            self._subs.append(session.declare_subscriber(
                key, self._decoder(inp.topic.type, inp.handler, box, counters, inp.latest, inp.depth)))
        for raw in node.raw_inputs:
            counters = self.inputs.setdefault(raw.path, _Counters())
            box = self.queue.box(raw.depth, batch_s=raw.batch_s)
            self._subs.append(session.declare_subscriber(f"{bus.keys.namespace}/{raw.path}",
                                                         self._raw(raw.handler, box, counters)))
        for served in node.served:
            box = self.queue.box(served.depth, served.priority)
            self._subs.append(session.declare_queryable(bus.keys.of(served.query),
                                                        lambda q, s=served, b=box: self._on_query(s, b, q)))
        for client in node.clients:
            box = self.queue.box(16)
            client._send = lambda msg, timeout_s, c=client, b=box: self._request(c, b, msg, timeout_s)
        for t in node.timers:
            self.queue.schedule(t.period_s, t.period_s, t.handler)
        status_key = bus.keys.of(status_of(node.name))
        self._health = bus.publisher(status_key, "status")
        self._declared = self._declarations(status_key)
        self._latest_health = ({"state": "starting", "fields": health_fields(node, 0, self.inputs, self._declared)},
                               time.time_ns())
        self._status_key = status_key
        self._subs.append(session.declare_queryable(status_key, self._on_health_query))
        self.queue.schedule(1.0, 1.0, self._publish_health)

    def _declarations(self, status_key: str) -> dict[str, list[str]]:
        """The key expressions this node publishes, subscribes, serves and asks (for ``tandem info``)."""
        node, keys = self.node, self.bus.keys
        return {"publishes": sorted({keys.of(p.topic) for p in node.ports} | {status_key}),
                "subscribes": sorted({keys.of(i.topic) for i in node.inputs}
                                     | {f"{keys.namespace}/{r.path}" for r in node.raw_inputs}),
                "serves": sorted({keys.of(s.query) for s in node.served}),
                "asks": sorted({keys.of(c.query) for c in node.clients})}

    def _decoder(self, cls: type[Msg], handler: Callable, box: int, counters: _Counters,
                 latest: bool, depth: int) -> Callable:
        """The subscription's callback: decode, then handle at once if the node is idle (``run_now``), else
        queue. An input that keeps only its newest message (``latest``, or a box of one: vision's frames)
        always queues, so that a slower node drops what waits instead of falling behind."""
        def on_sample(sample: zenoh.Sample) -> None:
            counters.received += 1
            try:
                msg = codec.decode_as(sample.payload.to_bytes(), cls)
            except DecodeError as exc:
                counters.bad(str(sample.key_expr), exc)
                return
            if msg.stamp_ns > time.time_ns() + MAX_FUTURE_NS:       # it would stall every later message
                counters.dropped_future += 1
                return
            item = (handler, (msg,))
            if latest:                                   # a latest input keeps only the newest
                self.queue.put(box, item)
            elif not (self.queue.run_now(box, item, self._call) if inline else self.queue.put(box, item)):
                counters.dropped_overflow += 1
        inline = not latest and depth > 1
        return on_sample

    def _raw(self, handler: Callable, box: int, counters: _Counters) -> Callable:
        def on_sample(sample: zenoh.Sample) -> None:
            counters.received += 1
            if not self.queue.put(box, (handler, (str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))):
                counters.dropped_overflow += 1
        return on_sample

    def _on_query(self, served: Served, box: int, query: zenoh.Query) -> None:
        waiting = self.queue.offer(box, (self._answer, (served, query)))
        if waiting is not None:                  # full: the newest is refused at once, no waiting one dropped
            self.node.count("queries_refused_busy")
            with query:
                query.reply_err(f"{self.node.name} busy: {waiting} queries waiting on {query.key_expr}")

    def _answer(self, served: Served, query: zenoh.Query) -> None:
        try:
            try:
                req = codec.decode_as(query.payload.to_bytes() if query.payload else b"", served.query.request)
            except DecodeError as exc:
                self.node.count("bad_requests")
                query.reply_err(f"bad {served.query.name.replace('_', ' ')}: {exc}")
                return
            try:
                reply = served.handler(req)
            except Refused as exc:
                query.reply_err(str(exc))
                return
            except Exception as exc:             # a bug: the asker hears of it, the process goes on
                self.node.count("handler_errors")
                log.exception("%s: answering %s failed", self.node.name, served.query.name)
                query.reply_err(f"{self.node.name} failed: {exc}")
                return
            query.reply(query.key_expr, codec.encode_msg(reply))
        finally:
            query.drop()

    def _request(self, client: Client, box: int, msg: Msg, timeout_s: float) -> None:
        """Ask in a thread (a plan may take seconds); the answer is queued as an event of the node."""
        def ask() -> None:
            try:
                reply = self.bus.request(self.bus.keys.of(client.query), msg.SCHEMA, msg.body(), timeout_s)
                cls = client.query.reply
                if reply.schema != cls.SCHEMA:
                    raise DecodeError(f"{client.query.name}: a {reply.schema!r} reply, not {cls.SCHEMA!r}")
                self.queue.put(box, (self._replied, (client, cls.from_body(reply.stamp_ns, reply.body), None)))
            except NotServed as exc:
                self.queue.put(box, (self._replied, (client, None, str(exc), True)))
            except Exception as exc:  # RequestError, DecodeError: the node hears of it
                self.queue.put(box, (self._replied, (client, None, str(exc))))

        threading.Thread(target=ask, name=f"ask-{client.query.name}", daemon=True).start()

    @staticmethod
    def _replied(client: Client, reply: Msg | None, error: str | None, unserved: bool = False) -> None:
        client.pending -= 1
        if reply is not None:
            client.on_reply(reply)
        elif unserved and client.on_unserved is not None:
            client.on_unserved(error or "nobody serves it")
        else:
            client.on_error(error or "no reply")

    # -- running -------------------------------------------------------------------------

    def _publish_health(self, now_ns: int) -> None:
        body = {"state": "running", "fields": health_fields(self.node, self.queue.overruns, self.inputs, self._declared)}
        self._health.put(body, now_ns)
        self._latest_health = (body, now_ns)      # a new tuple each time: the query thread reads it whole

    def _on_health_query(self, query: zenoh.Query) -> None:
        body, stamp_ns = self._latest_health
        with query:
            query.reply(self._status_key, codec.encode("status", body, stamp_ns))

    def _call(self, fn: Callable, args: tuple) -> None:
        try:
            fn(*args)
        except Exception:
            self.node.count("handler_errors")
            log.exception("%s: a handler failed", self.node.name)

    def _restore(self) -> None:
        if self.node.saved_state is None or self.state_path is None:
            return
        if self.state_path.exists():
            try:
                self.node.restored = json.loads(self.state_path.read_text())
                log.info("%s: resuming from the state its previous process kept", self.node.name)
            except (OSError, ValueError) as exc:
                log.warning("%s: cannot read %s (%s): starting afresh", self.node.name, self.state_path, exc)
        state, every_s = self.node.saved_state
        self._every(every_s, lambda _now: self._save(state))

    def _every(self, period_s: float, fn: Callable[[int], None]) -> None:
        self.queue.schedule(period_s, period_s, fn)

    def _save(self, state: Callable[[], dict]) -> None:
        """Written whole or not at all (a process killed while writing leaves the previous state)."""
        assert self.state_path is not None
        try:
            self.state_path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.state_path.with_suffix(".tmp")
            tmp.write_text(json.dumps(state()))
            os.replace(tmp, self.state_path)
        except (OSError, TypeError, ValueError) as exc:
            self.node.count("state_save_errors")
            log.warning("%s: cannot save its state: %s", self.node.name, exc)

    def run(self) -> None:
        self._restore()
        self.node.start()
        self.queue.open()
        watcher = threading.Thread(target=lambda: (self.stop_flag.wait(), self.queue.stop()), daemon=True)
        watcher.start()
        try:
            while not self.stop_flag.is_set():
                event = self.queue.next_event()
                if event is not None:
                    self._call(*event)
        finally:
            self._finish(self.queue.drain())

    def _finish(self, left: list[tuple[Callable, tuple]]) -> None:
        """At the stop: what arrived before it is still handled (no data lost), then the node's ``stop``."""
        for item in left:
            self._call(*item)
        self._call(self.node.stop, ())
        for sub in self._subs:
            try:
                sub.undeclare()
            except zenoh.ZError:
                pass
