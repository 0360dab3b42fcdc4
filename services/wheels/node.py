"""The wheel driver node; see the package docstring for the contract.

In:   ``wheel_cmd_<source>`` for each source of :data:`shared.topics.COMMAND_SOURCES`
      → the command mux (shared/mux.py): the newest command of the
      highest-priority fresh configured source → the backend's set points, each
      clamped to ±``max_wheel_radps`` (counted, ``clamped``). No source fresh
      stops the wheels at that instant (counted, ``watchdog_stops``).
Out:  ``ticks`` (cumulative encoder counts and the encoders' resolution), every
      reading the backend has, polled every ``1/rate_hz`` s (the serial board:
      every ``1/hardware.poll_rate_hz`` s, 100 Hz); a backend that
      says when it has a reading (``on_reading``, the sim) is read at once.
"""

from __future__ import annotations

import math

from services.wheels.config import WheelsConfig
from shared import topics
from shared.messages import Ticks, WheelCmd
from shared.mux import CommandMux
from shared.node import Node


class WheelsNode(Node):
    def __init__(self, cfg: WheelsConfig, ticks_per_rev: int, open_backend):
        """``open_backend(node)`` opens the driver; the sim one declares its topics on the node."""
        super().__init__("wheels")
        self.max_radps = cfg.max_wheel_radps
        self.ticks = self.publisher(topics.TICKS)
        self.backend = open_backend(self)
        self.ticks_per_rev = getattr(self.backend, "ticks_per_rev", ticks_per_rev)
        if hasattr(self.backend, "on_reading"):
            self.backend.on_reading = lambda: self._publish(self.backend.readings())
        self.mux = CommandMux(self, topics.WHEEL_CMDS, cfg.timeouts_ms(), self._apply, self._valid)
        # the serial board is polled at its own rate: a report's arrival (its host stamp) is known to a poll period
        rate = cfg.hardware.poll_rate_hz if cfg.backend == "hardware" else cfg.rate_hz
        self.every(1.0 / rate, self.poll)

    @staticmethod
    def _valid(msg: WheelCmd) -> bool:
        return math.isfinite(msg.right_radps) and math.isfinite(msg.left_radps)

    def _apply(self, source: str | None, msg: WheelCmd | None) -> None:
        """The mux's choice: a command to set, or (None) no fresh source: stop now."""
        if msg is None:
            self.backend.set_speeds(0.0, 0.0)
            self.count("watchdog_stops")
            return
        right, left = (max(-self.max_radps, min(self.max_radps, v)) for v in (msg.right_radps, msg.left_radps))
        if (right, left) != (msg.right_radps, msg.left_radps):
            self.count("clamped")
        self.backend.set_speeds(right, left)

    def poll(self, now_ns: int) -> None:
        self._publish(self.backend.poll(now_ns))

    def _publish(self, readings: list[tuple[int, int, int]]) -> None:
        for stamp, right, left in readings:
            self.ticks.put(Ticks(stamp_ns=stamp, right=right, left=left, ticks_per_rev=self.ticks_per_rev))

    def health(self) -> dict:
        status = getattr(self.backend, "status", None)
        return {**(status() if callable(status) else {}), **self.mux.health()}

    def stop(self) -> None:
        self.backend.close()
