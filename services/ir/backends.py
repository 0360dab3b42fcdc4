"""IR transmitter backends: anything with ``send(code) -> bool``.

* :class:`SimTransmitter` hands the command to the simulated humanoid
  (``sim/actuator/humanoid``), as the real transmitter hands it to the toy.
* the ``hardware`` backend is :class:`services.ir.protocol.IrTransmitter`.
"""

from __future__ import annotations

import time

from shared.bus import Bus
from shared.ir_codes import command_for_code


class SimTransmitter:
    def __init__(self, bus: Bus):
        self._pub = bus.publisher(bus.keys.sim_humanoid_drive, "humanoid.ir_cmd", "humanoid")

    def send(self, code: int) -> bool:
        self._pub.put({"command": command_for_code(code).value}, time.time_ns())
        return True

    def close(self) -> None:
        pass


def open_transmitter(cfg, bus: Bus):
    if cfg.backend == "sim":
        return SimTransmitter(bus)
    from services.ir.protocol import IrTransmitter

    return IrTransmitter(cfg.port, **cfg.transmitter_kwargs())
