"""IR transmitter backends, each a :class:`services.ir.commander.Transmitter`.

* :class:`SimTransmitter` hands the command to the simulated humanoid
  (``sim/actuator/humanoid``), as the real transmitter hands it to the toy.
* the ``hardware`` backend is :class:`services.ir.protocol.IrTransmitter`.
"""

from __future__ import annotations

from services.ir.commander import Transmitter
from shared import topics
from shared.ir_codes import command_for_code
from shared.messages import IrCmd
from shared.node import Node


class SimTransmitter(Transmitter):
    def __init__(self, node: Node):
        self._node = node
        self._pub = node.publisher(topics.SIM_HUMANOID_DRIVE)

    def send(self, code: int) -> bool:
        self._pub.put(IrCmd(stamp_ns=self._node.now_ns(), command=command_for_code(code).value))
        return True


def open_transmitter(cfg, node: Node):
    """The configured transmitter; the sim one declares its topic on ``node``."""
    if cfg.backend == "sim":
        return SimTransmitter(node)
    from services.ir.protocol import IrTransmitter

    return IrTransmitter(cfg.port, **cfg.transmitter_kwargs())
