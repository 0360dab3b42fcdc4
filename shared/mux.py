"""The command mux of an actuator driver: which source drives the robot.

Every command source publishes on a key of its own (``karel/wheels/cmd/<source>``,
``humanoid/ir/cmd/<source>``, :data:`shared.messages.COMMAND_SOURCES`), so the key
says who commands: an access-control list on the bus can decide who may
publish as what, where a source field in the message could be forged by
anyone. A driver is configured with the sources it obeys (``sources``) and a
timeout for each (``source_timeout_ms``); a source is *fresh* for its timeout
after its newest command. The priority is fixed: teleop > executor > mission.

* The driver applies every command of the highest-priority fresh source (the
  *active* one); the commands of a lower one meanwhile are kept and counted
  (``shadowed``), not applied. A higher source's command preempts at once.
* When the active source goes quiet past its timeout, control falls to the
  next fresh source: its newest command is applied at that instant.
* When no source is fresh the driver stops the robot, at the instant the
  last fresh source's timeout ends: a one-shot timer on the node's clock
  (:meth:`shared.node.Node.after`), never the next tick of a poll.
* A command on the key of a source the driver is not configured with is
  counted (``unconfigured_sources``) and ignored; one the driver finds invalid
  (``accept`` returns False) is counted (``rejected``) and does not refresh
  its source.

The mux is bus-free logic on a :class:`~shared.node.Node`; it declares the
subscriptions on it and reports itself in the node's health (:meth:`health`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Generic, TypeVar

from shared.messages import Msg
from shared.node import Node
from shared.topics import COMMAND_SOURCES, Topic

M = TypeVar("M", bound=Msg)
log = logging.getLogger(__name__)

#: the longest timeout a source may have: a stale source stops the robot within 0.5 s
MAX_TIMEOUT_MS = 500.0


def source_timeouts_ms(sources: Sequence[str], overrides: Mapping[str, float], default_ms: float) -> dict[str, float]:
    """Each configured source's timeout (``overrides``, else ``default_ms``), in priority order.

    Raises ``ValueError`` (one line) for an unknown source, a repeated one, sources out of priority order, a
    timeout for a source not configured, or a timeout outside (0, 500] ms.
    """
    known = ", ".join(COMMAND_SOURCES)
    for name in (*sources, *overrides):
        if name not in COMMAND_SOURCES:
            raise ValueError(f"unknown command source {name!r} (known: {known})")
    if not sources:
        raise ValueError(f"sources must name at least one command source ({known})")
    if len(set(sources)) != len(sources):
        raise ValueError(f"sources lists a source twice: {list(sources)}")
    if list(sources) != [s for s in COMMAND_SOURCES if s in sources]:
        raise ValueError(f"sources must be in priority order ({' > '.join(COMMAND_SOURCES)}), got {list(sources)}")
    stray = [s for s in overrides if s not in sources]
    if stray:
        raise ValueError(f"source_timeout_ms names {stray[0]!r}, which is not in sources {list(sources)}")
    out = {s: float(overrides.get(s, default_ms)) for s in sources}
    for s, ms in out.items():
        if not 0 < ms <= MAX_TIMEOUT_MS:
            raise ValueError(f"the timeout of source {s!r} must be > 0 and <= {MAX_TIMEOUT_MS:g} ms "
                             f"(a stale source stops the robot within 0.5 s), got {ms:g}")
    return out


class CommandMux(Generic[M]):
    """Arbitrates the command topics ``topics`` (source -> topic) of ``node``; see the module docstring.

    ``apply(source, msg)`` is called for every command the driver must apply, and ``apply(None, None)`` when
    no source is fresh any more (stop the robot). ``timeouts_ms``: the configured sources, highest priority
    first, and their timeouts (:func:`source_timeouts_ms`).
    """

    def __init__(self, node: Node, topics: Mapping[str, Topic[M]], timeouts_ms: Mapping[str, float],
                 apply: Callable[[str | None, M | None], None], accept: Callable[[M], bool] | None = None):
        self.node, self.apply, self.accept = node, apply, accept
        self.sources = [s for s in COMMAND_SOURCES if s in timeouts_ms]
        self.timeout_ns = {s: int(round(timeouts_ms[s] * 1e6)) for s in self.sources}
        self.active: str | None = None
        self.stops = 0                       # times no source was fresh any more (the driver stopped)
        self.counts = {s: {"received": 0, "applied": 0, "shadowed": 0, "rejected": 0} for s in self.sources}
        self.unconfigured = {s: 0 for s in topics if s not in self.timeout_ns}
        self._last: dict[str, tuple[int, M]] = {}        # source -> (arrival ns, newest command)
        self._timers: list[int] = []                     # instants of the one-shot timers pending
        for source, topic in topics.items():
            node.subscribe(topic, lambda msg, s=source: self._on_command(s, msg))

    # -- state ------------------------------------------------------------------------------

    def fresh(self, source: str, now_ns: int) -> bool:
        """Did ``source``'s newest valid command come less than its timeout before ``now_ns``?"""
        seen = self._last.get(source)
        return seen is not None and now_ns - seen[0] < self.timeout_ns[source]

    def choose(self, now_ns: int) -> str | None:
        """The highest-priority fresh source at ``now_ns``, or None."""
        return next((s for s in self.sources if self.fresh(s, now_ns)), None)

    def stop_at_ns(self) -> int | None:
        """The instant no source is fresh any more (if nothing else comes), or None when none is now."""
        now = self.node.now_ns()
        ends = [t + self.timeout_ns[s] for s, (t, _) in self._last.items() if self.fresh(s, now)]
        return max(ends) if ends else None

    def health(self) -> dict[str, Any]:
        """For the driver's service status: the active source, the stops, per-source counts."""
        return {"active_source": self.active, "source_stops": self.stops,
                "sources": {s: dict(c) for s, c in self.counts.items()},
                "unconfigured_sources": dict(self.unconfigured)}

    # -- events -------------------------------------------------------------------------------

    def _on_command(self, source: str, msg: M) -> None:
        if source not in self.timeout_ns:
            self.unconfigured[source] += 1
            self.node.count("unconfigured_commands")
            return
        counts = self.counts[source]
        counts["received"] += 1
        if self.accept is not None and not self.accept(msg):
            counts["rejected"] += 1
            return
        now = self.node.now_ns()
        self._last[source] = (now, msg)
        chosen = self.choose(now)
        if chosen == source:
            self._switch(source, now)
            counts["applied"] += 1
            self.apply(source, msg)
        else:                                            # a higher source is fresh: kept for a fall back
            counts["shadowed"] += 1
        self._arm(now)

    def _on_timer(self, due_ns: int) -> None:
        """A one-shot timer for the instant ``due_ns`` (the clock may read a hair before it)."""
        self._timers.remove(due_ns)
        now = max(self.node.now_ns(), due_ns)
        chosen = self.choose(now)
        if chosen != self.active:
            if chosen is None:
                log.info("%s: no command source is fresh: stopping", self.node.name)
                self.active = None
                self.stops += 1
                self.apply(None, None)
            else:
                self._switch(chosen, now)
                self.counts[chosen]["applied"] += 1
                self.apply(chosen, self._last[chosen][1])
        self._arm(now)

    def _switch(self, source: str, now_ns: int) -> None:
        if source != self.active:
            log.info("%s: command source %s -> %s", self.node.name, self.active, source)
            self.active = source

    def _arm(self, now_ns: int) -> None:
        """A timer at the next instant the choice can change without a command: the active source's end."""
        if self.active is None:
            return
        due = self._last[self.active][0] + self.timeout_ns[self.active]
        if any(t <= due for t in self._timers):          # an earlier one re-arms when it fires
            return
        self._timers.append(due)
        self.node.after((due - now_ns) * 1e-9, lambda: self._on_timer(due))
