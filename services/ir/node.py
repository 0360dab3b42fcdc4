"""The IR commander node.

In:   ``ir_cmd`` (a command name from the executor or mission) → the commander's
      desired command; an unknown name is counted (``unknown_commands``) and dropped.
Out:  ``ir_sent``: every code actually emitted, stamped when it went out (the
      humanoid filter predicts from these). The commander sends on change, as a
      refresh, and stops the humanoid when commands go stale (``stale_ms``);
      it runs every ``1/rate_hz`` s on the node's clock.
"""

from __future__ import annotations

import logging

from services.ir.commander import IrCommander
from services.ir.config import IrConfig
from shared import topics
from shared.ir_codes import UnknownCommandError
from shared.messages import IrCmd
from shared.node import Node

log = logging.getLogger("ir")


class IrNode(Node):
    def __init__(self, cfg: IrConfig, open_transmitter):
        """``open_transmitter(node)`` opens the transmitter; the sim one declares its topic on the node."""
        super().__init__("ir")
        self.sent = self.publisher(topics.IR_SENT)
        self.tx = open_transmitter(self)
        self.commander = IrCommander(self.tx, clock=lambda: self.now_ns() * 1e-9, **cfg.commander_kwargs())
        self.subscribe(topics.IR_CMD, self.on_cmd)
        self.every(1.0 / cfg.rate_hz, self.tick)

    def on_cmd(self, msg: IrCmd) -> None:
        try:
            self.commander.command(msg.command)
        except UnknownCommandError as exc:
            self.count("unknown_commands")
            log.warning("%s", exc)

    def tick(self, _now_ns: int) -> None:
        went_out = self.commander.tick()
        if went_out is not None:
            self.sent.put(IrCmd(stamp_ns=self.now_ns(), command=went_out.value))

    def health(self) -> dict:
        return self.commander.status()

    def stop(self) -> None:
        if self.commander.shutdown():
            self.sent.put(IrCmd(stamp_ns=self.now_ns(), command="stop"))
        close = getattr(self.tx, "close", None)
        if close:
            close()
