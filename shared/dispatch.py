"""One node's events in one place: its inputs' bounded boxes and its timers, handed out one at a time.

:class:`EventQueue` is the wall-clock runner's (``shared.runner.ZenohRunner``)
dispatcher: what comes first in time goes first, a message may be handled at
once on the thread it came on when nothing else waits, and the dispatching
thread blocks in between (no polling period).
"""

from __future__ import annotations

import collections
import heapq
import itertools
import math
import threading
import time
from collections.abc import Callable
from typing import Any


class EventQueue:
    """Per-source bounded deques and the timers, with one condition to wait on.

    ``next_event`` hands out whatever comes first in time: the oldest waiting
    message (by arrival) or the earliest due timer, so that a slow timer (a
    camera's render) cannot starve the messages it needs, nor a flood of
    messages a timer. ``run_now`` handles a message at once on the thread it
    came on, when it is what the dispatcher would hand out next and the
    dispatcher is idle: one event at a time still, in the same order, without
    waking the dispatcher's thread for it (each wake-up of a process's thread
    costs ~0.1 ms of CPU on a loaded host, and the time it takes).
    """

    def __init__(self, opened: bool = True) -> None:
        """``opened`` False: :meth:`run_now` queues everything until :meth:`open` (the runner opens the
        queue once its node has restored its state and started)."""
        self.cv = threading.Condition()
        self.opened = opened
        self._boxes: list[collections.deque] = []
        self._priority: list[int] = []
        self._batch_s: list[float] = []
        self._timers: list = []                 # heap of (due monotonic s, order, period s or None, fn)
        self._order = itertools.count()
        self.stopped = False
        self.overruns = 0
        self._dispatching = False               # the dispatcher is handling an event it handed out
        self._direct = False                    # an event is being handled at once (run_now)
        self._held = False                      # the dispatcher waits for that one to end

    def box(self, depth: int, priority: int = 0, batch_s: float = 0.0) -> int:
        """A new box of at most ``depth`` items; a non-empty box of a higher ``priority`` goes first; with
        ``batch_s`` > 0 an item wakes the dispatcher only once the box's oldest has waited that long (else the
        next timer, or another box's item, does): the items then go one after another, for one wake-up."""
        self._boxes.append(collections.deque(maxlen=depth))
        self._priority.append(priority)
        self._batch_s.append(batch_s)
        return len(self._boxes) - 1

    def put(self, box: int, item: Any) -> bool:
        """Queue ``item``; False when the box was full (its oldest item dropped)."""
        with self.cv:
            q = self._boxes[box]
            full = len(q) == q.maxlen
            now = time.monotonic()
            q.append((now, next(self._order), item))
            if now - q[0][0] >= self._batch_s[box]:
                self.cv.notify()
            return not full

    def run_now(self, box: int, item: tuple[Callable, tuple], call: Callable[[Callable, tuple], None]) -> bool:
        """``call(*item)`` at once on this thread if nothing waits, no timer is due and no event is being
        handled (the dispatcher would hand it out next); else queue it as :meth:`put` does (its result)."""
        with self.cv:
            if (not self.opened or self.stopped or self._dispatching or self._direct or any(self._boxes)
                    or (self._timers and self._timers[0][0] <= time.monotonic())):
                return self.put(box, item)
            self._direct = True
        try:
            call(*item)
        finally:
            with self.cv:
                self._direct = False
                if self._held or any(self._boxes) or (self._timers and self._timers[0][0] <= time.monotonic()):
                    self.cv.notify()            # the dispatcher has work, or waits for this event's end
        return True

    def open(self) -> None:
        with self.cv:
            self.opened = True

    def offer(self, box: int, item: Any) -> int | None:
        """Queue ``item`` unless the box is full; None when queued, else how many items wait there."""
        with self.cv:
            q = self._boxes[box]
            if len(q) == q.maxlen:
                return len(q)
            q.append((time.monotonic(), next(self._order), item))
            self.cv.notify()
            return None

    def schedule(self, delay_s: float, period_s: float | None, fn: Callable[[int], None]) -> None:
        with self.cv:
            heapq.heappush(self._timers, (time.monotonic() + delay_s, next(self._order), period_s, fn))
            self.cv.notify()

    def next_event(self, max_wait_s: float = 0.5) -> tuple[Callable, tuple] | None:
        """The next thing to run, ``(fn, args)``; None after ``max_wait_s`` of nothing, or once stopped."""
        with self.cv:
            self._dispatching = False
            deadline = time.monotonic() + max_wait_s
            while not self.stopped:
                now = time.monotonic()
                if self._direct:                # one event at a time: wait for the one run_now handles
                    if now >= deadline:
                        return None
                    self._held = True
                    self.cv.wait(deadline - now)
                    self._held = False
                    continue
                heads = [(-p, q[0][:2], q) for p, q in zip(self._priority, self._boxes) if q]
                oldest = min(heads, key=lambda h: h[:2])[2] if heads else None
                due = self._timers[0][0] if self._timers else math.inf
                if oldest is not None and oldest[0][0] <= due:
                    self._dispatching = True
                    return oldest.popleft()[2]
                if due <= now:
                    due, _, period, fn = heapq.heappop(self._timers)
                    if period is not None:
                        nxt = due + period
                        if now - nxt > period:          # more than a period late: restart the schedule, no burst
                            self.overruns += 1
                            nxt = now + period
                        heapq.heappush(self._timers, (nxt, next(self._order), period, fn))
                    self._dispatching = True
                    return fn, (time.time_ns(),)
                if now >= deadline:
                    return None
                self.cv.wait(min(due, deadline) - now)
            return None

    def stop(self) -> None:
        with self.cv:
            self.stopped = True
            self.cv.notify_all()

    def drain(self) -> list:
        """Every message still waiting, in arrival order (at shutdown, once stopped: after the event that
        ``run_now`` may be handling)."""
        with self.cv:
            self.cv.wait_for(lambda: not self._direct)
            items = sorted((entry for q in self._boxes for entry in q), key=lambda e: e[:2])
            for q in self._boxes:
                q.clear()
        return [item for _, _, item in items]
