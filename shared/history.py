"""A short, time-ordered buffer of filter inputs with the posterior after each.

Used by both filters for out-of-order measurements: an event stamped older than
the newest one is inserted at its place in time, the filter restores the
snapshot just before it, applies it, and replays every later event. Events
carry an opaque ``payload`` and the filter's opaque ``snapshot`` after it.

Ordering key: (stamp_ns, arrival sequence). An event is inserted *after* every
event with a stamp ≤ its own ("the last state at or before the stamp"), so a
replayed run applies events exactly in the order an in-order run would have.

Pruning keeps every event newer than ``newest_stamp − span_ns``; the snapshot
after the last pruned event becomes the ``base`` — the oldest state one can
roll back to. An event stamped before the base stamp is too old (stale).
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass
class Event:
    stamp_ns: int
    kind: str
    payload: Any
    snapshot: Any = None


class History:
    def __init__(self, span_ns: int):
        self.span_ns = int(span_ns)
        self.base_stamp_ns: int | None = None
        self.base_snapshot: Any = None
        self.events: list[Event] = []

    def reset(self, stamp_ns: int, snapshot: Any) -> None:
        """Forget everything; ``snapshot`` is the state at ``stamp_ns``."""
        self.base_stamp_ns = int(stamp_ns)
        self.base_snapshot = snapshot
        self.events.clear()

    @property
    def newest_stamp_ns(self) -> int | None:
        return self.events[-1].stamp_ns if self.events else self.base_stamp_ns

    def is_stale(self, stamp_ns: int) -> bool:
        """True if ``stamp_ns`` is older than the oldest state kept."""
        return self.base_stamp_ns is None or stamp_ns < self.base_stamp_ns

    def insertion_index(self, stamp_ns: int) -> int:
        """Index after every event with stamp ≤ ``stamp_ns``."""
        return bisect_right(self.events, stamp_ns, key=lambda e: e.stamp_ns)

    def snapshot_before(self, index: int) -> Any:
        """The state just before events[index] (the base for index 0)."""
        return self.events[index - 1].snapshot if index > 0 else self.base_snapshot

    def split(self, index: int) -> list[Event]:
        """Remove and return events[index:] (to be replayed)."""
        later = self.events[index:]
        del self.events[index:]
        return later

    def append(self, event: Event) -> None:
        self.events.append(event)

    def insert_late(self, event: Event, apply: Callable[[Event, bool], Any], snapshot: Callable[[], Any],
                    restore: Callable[[Any], None]) -> tuple[Any, int]:
        """Apply an event older than the newest one at its stamp.

        Roll the state back to just before it (``restore``), ``apply(event,
        True)``, then re-apply every later event (``apply(old, False)``),
        recording the state after each. Returns (the event's result, how many
        events were re-applied).
        """
        idx = self.insertion_index(event.stamp_ns)
        restore(self.snapshot_before(idx))
        later = self.split(idx)
        result = apply(event, True)
        event.snapshot = snapshot()
        self.append(event)
        for old in later:
            apply(old, False)
            old.snapshot = snapshot()
            self.append(old)
        return result, len(later)

    def prune(self) -> None:
        """Drop events older than newest − span; the base moves forward."""
        if not self.events:
            return
        horizon = self.events[-1].stamp_ns - self.span_ns
        n = 0
        while n < len(self.events) - 1 and self.events[n].stamp_ns < horizon:
            n += 1
        if n:
            last = self.events[n - 1]
            self.base_stamp_ns, self.base_snapshot = last.stamp_ns, last.snapshot
            del self.events[:n]
