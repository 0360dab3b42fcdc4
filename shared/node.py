"""A service's logic as a node: typed input handlers, timers, output ports, and no bus in it.

A node declares, in its constructor, what it reads and writes::

    class VisionNode(Node):
        def __init__(self, cfg, models):
            super().__init__("vision")
            self.lines = self.publisher(topics.LINES)
            self.subscribe(topics.IMAGE, self.on_image, depth=cfg.queue_frames)

        def on_image(self, msg: Image) -> None:
            ...
            self.lines.put(Lines(stamp_ns=msg.stamp_ns, ...))

A runner binds it: :func:`shared.serving.serve` to the Zenoh bus (one process,
``__main__.py``), :class:`shared.localbus.LocalBus` to an in-process bus on a
simulated clock (tests, experiments). Either way the node wakes only when a
message arrives, a timer is due or a query comes, one event at a time, and its
clock (:meth:`Node.now_ns`) is the runner's: wall time on the bus (or the
deployment's simulated time, ``shared.lockstep``), simulated time in process.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from shared.messages import Msg
from shared.topics import Query, Topic

M = TypeVar("M", bound=Msg)
R = TypeVar("R", bound=Msg)
T = TypeVar("T")
log = logging.getLogger(__name__)


class Refused(Exception):
    """Raised by a query handler: the request gets this error reply (a bad request, not a crash)."""


class Port(Generic[M]):
    """A node's output: ``put`` a message of the topic's type."""

    def __init__(self, topic: Topic[M]):
        self.topic = topic
        self.sent = 0
        self._sink: Callable[[M], None] | None = None

    def put(self, msg: M) -> None:
        if not isinstance(msg, self.topic.type):
            raise TypeError(f"{self.topic.name} carries {self.topic.type.__name__}, not {type(msg).__name__}")
        if self._sink is None:
            raise RuntimeError(f"port {self.topic.name} is not bound to a bus")
        self.sent += 1
        self._sink(msg)


@dataclass
class Input(Generic[M]):
    """A subscription: ``handler(msg)`` for every message (``latest``: only the newest waiting one; ``kept``:
    a latest input whose handler only keeps the message, see :meth:`Node.subscribe`)."""
    topic: Topic[M]
    handler: Callable[[M], None]
    latest: bool = False
    depth: int = 1000
    kept: bool = False


@dataclass
class RawInput:
    """Every payload under ``path`` (a key expression below the namespace), undecoded: ``handler(key, payload, recv_ns)``.

    ``batch_s`` > 0, for a node that need not answer at once (the recorder): a payload wakes the node only
    once the oldest one waiting has waited ``batch_s``; until then they wait for its next event (a timer's,
    say), and the node handles them one after another: one wake-up for many payloads, each woken process
    costing ~0.1 ms of CPU. Their order and receive times are the same."""
    path: str
    handler: Callable[[str, bytes, int], None]
    depth: int = 100_000
    batch_s: float = 0.0


@dataclass
class Timer:
    """``handler(now_ns)`` every ``period_s`` of the node's clock."""
    period_s: float
    handler: Callable[[int], None]


@dataclass
class Served(Generic[M, R]):
    """A queryable: ``handler(request) -> reply``; raising :class:`Refused` sends an error reply.

    At most ``depth`` queries wait; one more is refused at once (busy). Waiting queries of a higher
    ``priority`` are answered first (the node's other events keep their order)."""
    query: Query[M, R]
    handler: Callable[[M], R]
    depth: int = 16
    priority: int = 0


@dataclass
class Client(Generic[M, R]):
    """Asks a queryable; the answer comes back later as an event: ``on_reply(reply)`` or ``on_error(text)``, or
    ``on_unserved(text)`` when nobody serves the query (its service is down or restarting; default: on_error)."""
    query: Query[M, R]
    on_reply: Callable[[R], None]
    on_error: Callable[[str], None]
    on_unserved: Callable[[str], None] | None = None
    _send: Callable[[M, float], None] | None = field(default=None, repr=False)
    pending: int = 0

    def request(self, msg: M, timeout_s: float) -> None:
        if self._send is None:
            raise RuntimeError(f"client of {self.query.name} is not bound to a bus")
        self.pending += 1
        self._send(msg, timeout_s)


class Node:
    """A service's logic. Subclasses declare inputs, outputs and timers in ``__init__``."""

    def __init__(self, name: str):
        self.name = name
        self.inputs: list[Input] = []
        self.raw_inputs: list[RawInput] = []
        self.ports: list[Port] = []
        self.timers: list[Timer] = []
        self.served: list[Served] = []
        self.clients: list[Client] = []
        self.counters: dict[str, int] = {}
        self._clock: Callable[[], int] = time.time_ns
        self._after: Callable[[float, Callable[[], None]], None] | None = None
        self._work: Callable[[Callable[[], Any], Callable[[Any], None], float], None] | None = None
        self.saved_state: tuple[Callable[[], dict[str, Any]], float] | None = None   # (state(), every_s): keep()
        #: what this service's previous process kept (see :meth:`keep`), set by the runner before
        #: :meth:`start`; None on a first start and in process
        self.restored: dict[str, Any] | None = None

    # -- declarations (in __init__) --------------------------------------------------

    def publisher(self, topic: Topic[M]) -> Port[M]:
        port = Port(topic)
        self.ports.append(port)
        return port

    def subscribe(self, topic: Topic[M], handler: Callable[[M], None], *, latest: bool = False,
                  depth: int = 1000, kept: bool = False) -> None:
        """``handler(msg)`` for each message (``latest``: only the newest waiting; ``depth``: at most this many
        waiting). ``kept``: a latest input whose handler only keeps the message for the node's other events (it
        publishes nothing and schedules nothing); on the simulation clock its messages then wait for the node's
        next round instead of making one of their own (docs/clock.md §1)."""
        if kept and not latest:
            raise ValueError(f"{self.name}: a kept input is a latest input ({topic.name})")
        self.inputs.append(Input(topic, handler, latest, depth, kept))

    def subscribe_raw(self, path: str, handler: Callable[[str, bytes, int], None], depth: int = 100_000,
                      batch_s: float = 0.0) -> None:
        self.raw_inputs.append(RawInput(path, handler, depth, batch_s))

    def every(self, period_s: float, handler: Callable[[int], None]) -> None:
        if not period_s > 0:
            raise ValueError(f"{self.name}: a timer's period must be positive, got {period_s}")
        self.timers.append(Timer(period_s, handler))

    def serve(self, query: Query[M, R], handler: Callable[[M], R], *, depth: int = 16, priority: int = 0) -> None:
        self.served.append(Served(query, handler, depth, priority))

    def keep(self, state: Callable[[], dict[str, Any]], every_s: float = 1.0) -> None:
        """Save ``state()`` (plain JSON values) every ``every_s`` where a restarted process of this service
        finds it as :attr:`restored` (on the bus: the run folder's ``state/<service>.json``)."""
        self.saved_state = (state, every_s)

    def client(self, query: Query[M, R], on_reply: Callable[[R], None], on_error: Callable[[str], None],
               on_unserved: Callable[[str], None] | None = None) -> Client[M, R]:
        c = Client(query, on_reply, on_error, on_unserved)
        self.clients.append(c)
        return c

    # -- while running ------------------------------------------------------------------

    def now_ns(self) -> int:
        """The runner's clock: wall time (ns since the epoch) on the bus, simulated time in process."""
        return self._clock()

    def after(self, delay_s: float, fn: Callable[[], None]) -> None:
        """Call ``fn()`` once, ``delay_s`` from now on the node's clock (as an event of its own)."""
        if self._after is None:
            raise RuntimeError(f"{self.name}: not bound to a runner")
        self._after(max(0.0, delay_s), fn)

    def work(self, fn: Callable[[], T], then: Callable[[T], None], takes_s: float) -> None:
        """Compute ``fn()`` and hand its result to ``then(result)``: a handler's long computation.

        On the wall clock (and in process) it is done at once, on the handler's thread: it takes what it
        takes. On the simulation clock (:mod:`shared.lockstep`) ``fn`` runs on a worker thread beside the
        other processes' rounds, and ``then`` is called ``takes_s`` of simulated time later, its modelled
        duration (docs/clock.md §2). ``fn`` must not touch what the node's handlers change meanwhile: give
        it its inputs, and change the node's state in ``then``.
        """
        if self._work is None:
            then(fn())
        else:
            self._work(fn, then, max(0.0, takes_s))

    def count(self, what: str, n: int = 1) -> None:
        self.counters[what] = self.counters.get(what, 0) + n

    def health(self) -> dict[str, Any]:
        """Extra fields of the service's health status (the counters are always in it)."""
        return {}

    def start(self) -> None:
        """Called once the node is bound, before the first event (open devices, first commands)."""

    def stop(self) -> None:
        """Called at shutdown while the ports still work (final commands, close devices)."""
