"""Wheel driver backends. Each offers ``set_speeds``, ``poll`` and ``close``.

``poll(now_ns)`` returns the encoder readings since the last call as
``(stamp_ns, right_count, left_count)`` with cumulative counts. A backend may
say its own encoders' resolution in ``ticks_per_rev`` (the sim's true one);
otherwise the model's is reported.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from shared import topics
from shared.messages import Truth, WheelCmd
from shared.models import KarelModel
from shared.node import Node


class SimWheels:
    """Encoders from the simulator's true wheel rotation, quantized with the true resolution.

    ``truth`` is the ``[world]`` profile's :class:`~services.world.truth.KarelTruth`;
    its ``ticks_per_rev`` (not the model's) quantizes the counts and is reported.
    A truth message is read as it arrives (a real encoder is read when it is
    sampled, not up to a poll period later): ``on_reading``, set by the node,
    is called then, at most ``rate_hz`` times a second of truth stamps. A new
    set point goes to the world at once (a motor board applies it when it
    comes, not at the driver's next poll); ``poll`` only refreshes it.
    """

    DRIVE_REFRESH_S = 0.2

    def __init__(self, node: Node, truth, rate_hz: float):
        self.ticks_per_rev = int(truth.ticks_per_rev)
        self.on_reading: Callable[[], None] | None = None
        self._node = node
        self._min_gap_ns = int(0.9e9 / rate_hz)
        self._truth: Truth | None = None
        node.subscribe(topics.TRUTH_KAREL, self._on_truth, latest=True)
        self._drive = node.publisher(topics.SIM_KAREL_DRIVE)
        self._speeds = (0.0, 0.0)
        self._sent: tuple[float, float] | None = None      # the set points the world has, and when they were sent
        self._sent_ns = 0
        self._last_stamp = -(1 << 62)

    def _on_truth(self, msg: Truth) -> None:
        self._truth = msg
        if self.on_reading is not None and msg.stamp_ns - self._last_stamp >= self._min_gap_ns:
            self.on_reading()

    def set_speeds(self, right_radps: float, left_radps: float) -> None:
        self._speeds = (right_radps, left_radps)
        if self._speeds != self._sent:
            self._send(self._node.now_ns())

    def _send(self, now_ns: int) -> None:
        self._drive.put(WheelCmd(stamp_ns=now_ns, right_radps=self._speeds[0], left_radps=self._speeds[1]))
        self._sent, self._sent_ns = self._speeds, now_ns

    def poll(self, now_ns: int) -> list[tuple[int, int, int]]:
        """Refresh the set points (to the world); without ``on_reading``, the reading not yet taken, if any.

        The world holds the last set points, sent when they change; they are
        sent again every ``DRIVE_REFRESH_S`` (the world's actuator watchdog
        stops a Karel that hears nothing for longer).
        """
        if self._speeds != self._sent or now_ns - self._sent_ns >= self.DRIVE_REFRESH_S * 1e9:
            self._send(now_ns)
        return self.readings() if self.on_reading is None else []

    def readings(self) -> list[tuple[int, int, int]]:
        msg = self._truth
        if msg is None or msg.wheel_angles is None or msg.stamp_ns <= self._last_stamp:
            return []
        self._last_stamp = msg.stamp_ns
        per_tick = 2.0 * math.pi / self.ticks_per_rev
        right, left = (math.floor(a / per_tick) for a in msg.wheel_angles)
        return [(msg.stamp_ns, right, left)]

    def close(self) -> None:
        self.set_speeds(0.0, 0.0)


def open_backend(backend: str, node: Node, model: KarelModel, cfg, truth=None) -> object:
    """``truth``: the world's KarelTruth, needed by the ``sim`` backend (which declares its topics on ``node``)."""
    if backend == "sim":
        if truth is None:
            raise ValueError("the sim wheels need the world's KarelTruth")
        return SimWheels(node, truth, cfg.rate_hz)
    from services.wheels.hardware import SerialWheels

    return SerialWheels(cfg.hardware.port, model, **cfg.hardware.driver_kwargs())
