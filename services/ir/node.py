"""The IR commander node.

In:   ``ir_cmd_<source>`` for each source of :data:`shared.topics.COMMAND_SOURCES`
      (a command name) → the command mux (shared/mux.py): every command of the
      highest-priority fresh configured source → the commander's desired
      command; an unknown name is counted (``unknown_commands``) and dropped.
      No source fresh: the commander's stop, sent at that instant (a one-shot
      timer on the node's clock, not the next tick), within 0.5 s of the last
      command; no code but stop goes out within ``min_gap_ms`` before it, so
      the gap never holds the stop back.
Out:  ``ir_sent``: every code actually emitted, stamped when its frame ended
      (the transmitter's ``emitted_age_s``: the write plus the frame's length,
      not the ``OK``'s arrival; the humanoid filter predicts from these). The commander sends on change (at
      once, the gap allowing) and as a refresh; it runs every ``1/rate_hz`` s on
      the node's clock.
"""

from __future__ import annotations

import logging

from services.ir.commander import IrCommander
from services.ir.config import IrConfig
from shared import topics
from shared.ir_codes import UnknownCommandError, parse_command
from shared.messages import IrCmd
from shared.mux import CommandMux
from shared.node import Node

log = logging.getLogger("ir")


class IrNode(Node):
    def __init__(self, cfg: IrConfig, open_transmitter):
        """``open_transmitter(node)`` opens the transmitter; the sim one declares its topic on the node."""
        super().__init__("ir")
        self.sent = self.publisher(topics.IR_SENT)
        self.tx = open_transmitter(self)
        # the mux decides when commands are stale: the commander has no staleness of its own
        self.commander = IrCommander(self.tx, clock=lambda: self.now_ns() * 1e-9,
                                     **{**cfg.commander_kwargs(), "stale_s": None})
        self.mux = CommandMux(self, topics.IR_CMDS, cfg.timeouts_ms(), self._apply, self._valid)
        self.every(1.0 / cfg.rate_hz, self.tick)

    def _valid(self, msg: IrCmd) -> bool:
        try:
            parse_command(msg.command)
            return True
        except UnknownCommandError as exc:
            self.count("unknown_commands")
            log.warning("%s", exc)
            return False

    def _apply(self, source: str | None, msg: IrCmd | None) -> None:
        """The mux's choice: a command (until the instant no source is fresh), or (None) stop now."""
        if msg is None:
            self.commander.expire()
        else:
            stop_at = self.mux.stop_at_ns()
            self.commander.command(msg.command, stop_at=None if stop_at is None else stop_at * 1e-9)
        self.tick(self.now_ns())

    def tick(self, _now_ns: int) -> None:
        went_out = self.commander.tick()
        if went_out is not None:
            self._sent(went_out.value)
        self.tx.keep_alive()                              # the serial link's idle check

    def _sent(self, command: str) -> None:
        """Publish a code that went out, stamped when its frame ended (as far as the transmitter knows)."""
        age = self.tx.emitted_age_s()
        stamp = self.now_ns() - (0 if age is None else int(age * 1e9))
        self.sent.put(IrCmd(stamp_ns=stamp, command=command))

    def health(self) -> dict:
        return {**self.commander.status(), **self.tx.status(), **self.mux.health()}   # tx_*: the serial link's

    def stop(self) -> None:
        if self.commander.shutdown():
            self._sent("stop")
        self.tx.close()
