"""Wheel driver backends. Each offers ``set_speeds``, ``poll`` and ``close``.

``poll(now_ns)`` returns the encoder readings since the last call as
``(stamp_ns, right_count, left_count)`` with cumulative counts. A backend may
say its own encoders' resolution in ``ticks_per_rev`` (the sim's true one);
otherwise the model's is reported.
"""

from __future__ import annotations

import math

from shared.bus import Bus
from shared.models import KarelModel


class SimWheels:
    """Encoders from the simulator's true wheel rotation, quantized with the true resolution.

    ``truth`` is the ``[world]`` profile's :class:`~services.world.truth.KarelTruth`;
    its ``ticks_per_rev`` (not the model's) quantizes the counts and is reported.
    """

    def __init__(self, bus: Bus, truth):
        self.ticks_per_rev = int(truth.ticks_per_rev)
        self._truth = bus.subscribe(bus.keys.truth_karel, "sim.truth", latest=True)
        self._drive = bus.publisher(bus.keys.sim_karel_drive, "karel.wheel_cmd", "karel")
        self._speeds = (0.0, 0.0)
        self._last_stamp = -1

    def set_speeds(self, right_radps: float, left_radps: float) -> None:
        self._speeds = (right_radps, left_radps)

    def poll(self, now_ns: int) -> list[tuple[int, int, int]]:
        self._drive.put({"right_radps": self._speeds[0], "left_radps": self._speeds[1]}, now_ns)
        msg = self._truth.latest()
        if msg is None or "wheel_angles" not in msg.body or msg.stamp_ns <= self._last_stamp:
            return []
        self._last_stamp = msg.stamp_ns
        per_tick = 2.0 * math.pi / self.ticks_per_rev
        right, left = (math.floor(a / per_tick) for a in msg["wheel_angles"])
        return [(msg.stamp_ns, right, left)]

    def close(self) -> None:
        self._speeds = (0.0, 0.0)


def open_backend(backend: str, bus: Bus, model: KarelModel, cfg, truth=None) -> object:
    """``truth``: the world's KarelTruth, needed by the ``sim`` backend."""
    if backend == "sim":
        if truth is None:
            raise ValueError("the sim wheels need the world's KarelTruth")
        return SimWheels(bus, truth)
    from services.wheels.hardware import SerialWheels

    return SerialWheels(cfg.hardware.port, model, **cfg.hardware.driver_kwargs())
