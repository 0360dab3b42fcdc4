"""The wheel driver node; see the package docstring for the contract.

In:   ``wheel_cmd`` → the backend's set points, each clamped to
      ±``max_wheel_radps`` (counted, ``clamped``). No command for
      ``cmd_timeout_ms`` stops the wheels (counted, ``watchdog_stops``).
Out:  ``ticks`` (cumulative encoder counts and the encoders' resolution), every
      reading the backend has, polled every ``1/rate_hz`` s; a backend that
      says when it has a reading (``on_reading``, the sim) is read at once.
"""

from __future__ import annotations

from services.wheels.config import WheelsConfig
from shared import topics
from shared.messages import Ticks, WheelCmd
from shared.node import Node


class WheelsNode(Node):
    def __init__(self, cfg: WheelsConfig, ticks_per_rev: int, open_backend):
        """``open_backend(node)`` opens the driver; the sim one declares its topics on the node."""
        super().__init__("wheels")
        self.timeout_ns, self.max_radps = int(cfg.cmd_timeout_ms * 1e6), cfg.max_wheel_radps
        self.ticks = self.publisher(topics.TICKS)
        self.backend = open_backend(self)
        self.ticks_per_rev = getattr(self.backend, "ticks_per_rev", ticks_per_rev)
        if hasattr(self.backend, "on_reading"):
            self.backend.on_reading = lambda: self._publish(self.backend.readings())
        self._last_cmd_ns, self._stopped, self._watching = 0, True, False
        self.subscribe(topics.WHEEL_CMD, self.on_cmd)
        self.every(1.0 / cfg.rate_hz, self.poll)

    def on_cmd(self, msg: WheelCmd) -> None:
        right, left = (max(-self.max_radps, min(self.max_radps, v)) for v in (msg.right_radps, msg.left_radps))
        if (right, left) != (msg.right_radps, msg.left_radps):
            self.count("clamped")
        self.backend.set_speeds(right, left)
        self._last_cmd_ns, self._stopped = self.now_ns(), False
        if not self._watching:
            self._watching = True
            self.after(self.timeout_ns * 1e-9, self._watchdog)

    def _watchdog(self) -> None:
        """At the timeout after the last command exactly (not at the next poll): stop."""
        left_ns = self._last_cmd_ns + self.timeout_ns - self.now_ns()
        if left_ns > 0:                           # a command came meanwhile: wait for its own timeout
            self.after(left_ns * 1e-9, self._watchdog)
            return
        self._watching = False
        if not self._stopped:
            self.backend.set_speeds(0.0, 0.0)
            self._stopped = True
            self.count("watchdog_stops")

    def poll(self, now_ns: int) -> None:
        self._publish(self.backend.poll(now_ns))

    def _publish(self, readings: list[tuple[int, int, int]]) -> None:
        for stamp, right, left in readings:
            self.ticks.put(Ticks(stamp_ns=stamp, right=right, left=left, ticks_per_rev=self.ticks_per_rev))

    def health(self) -> dict:
        status = getattr(self.backend, "status", None)
        return status() if callable(status) else {}

    def stop(self) -> None:
        self.backend.close()
