"""Merge several streams into stamp order, deterministically.

Estimators must see their inputs in stamp order, whatever order the bus
delivered them in, so that a live run and its replay give the same estimates.
An event is released when every *gating* stream has been seen at or past its
stamp (each stream arrives in stamp order), or when it has waited
``max_wait_ns`` of wall time (a stalled stream does not stall the filter).
Ties are released in the order the streams were named.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from typing import Any


class Sequencer:
    def __init__(self, streams: list[str], gating: list[str] | None = None, max_wait_ns: int = 300_000_000):
        self.rank = {s: i for i, s in enumerate(streams)}
        self.gating = list(streams if gating is None else gating)
        self.max_wait_ns = max_wait_ns
        self.watermark: dict[str, int] = {}
        self._heap: list = []
        self._count = itertools.count()
        self.released_by_timeout = 0

    def push(self, stream: str, stamp_ns: int, item: Any, now_ns: int) -> None:
        self.advance(stream, stamp_ns)
        heapq.heappush(self._heap, (stamp_ns, self.rank[stream], next(self._count), now_ns, stream, item))

    def advance(self, stream: str, stamp_ns: int) -> None:
        """Note that ``stream`` has been seen up to ``stamp_ns`` (for streams consumed elsewhere)."""
        self.watermark[stream] = max(self.watermark.get(stream, stamp_ns), stamp_ns)

    def _gated(self, stamp_ns: int, stream: str) -> bool:
        return all(self.watermark.get(s, -1) >= stamp_ns for s in self.gating if s != stream)

    def pop_ready(self, now_ns: int) -> list[tuple[int, str, Any]]:
        """Events that may be processed now, oldest first: (stamp_ns, stream, item)."""
        out = []
        while self._heap:
            stamp, _, _, arrived, stream, item = self._heap[0]
            if not self._gated(stamp, stream):
                if now_ns - arrived < self.max_wait_ns:
                    break
                self.released_by_timeout += 1
            heapq.heappop(self._heap)
            out.append((stamp, stream, item))
        return out

    def __len__(self) -> int:
        return len(self._heap)


class NodeSequencer:
    """A :class:`Sequencer` inside a node: what is ready goes to ``apply(stamp_ns, stream, item)`` at once;
    an input still held is released at the latest ``max_wait_ms`` later, by a one-shot timer of the node."""

    def __init__(self, node: Any, streams: list[str], gating: list[str], max_wait_ms: float,
                 apply: Callable[[int, str, Any], None]):
        self.node, self.apply, self.max_wait_s = node, apply, max_wait_ms * 1e-3
        self.seq = Sequencer(streams, gating=gating, max_wait_ns=int(max_wait_ms * 1e6))
        self._wakeup = False

    def push(self, stream: str, stamp_ns: int, item: Any) -> None:
        self.seq.push(stream, stamp_ns, item, self.node.now_ns())
        self.release()

    def advance(self, stream: str, stamp_ns: int) -> None:
        self.seq.advance(stream, stamp_ns)
        self.release()

    def release(self) -> None:
        for stamp, stream, item in self.seq.pop_ready(self.node.now_ns()):
            self.apply(stamp, stream, item)
        if len(self.seq) and not self._wakeup:
            self._wakeup = True
            self.node.after(self.max_wait_s, self._timeout)

    def _timeout(self) -> None:
        self._wakeup = False
        self.release()
