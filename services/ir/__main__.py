"""The IR commander process: ``ir_cmd_<source>`` → :class:`~services.ir.node.IrNode` → ``ir_sent`` (and the IR codes).

Backends: ``sim`` (drives the world's humanoid), ``hardware`` (serial IR
transmitter, docs/protocols.md), ``replay`` (a recording's ``ir_sent`` codes at
the recorded pace, re-stamped onto the live clock: :mod:`shared.playback`). A
missing transmitter, or a recording without codes, at start is a clear error
(exit 2).
"""

from __future__ import annotations

from services.ir.backends import open_transmitter
from services.ir.config import IrConfig
from services.ir.node import IrNode
from shared import topics
from shared.errors import ConfigError, TandemError
from shared.node import Node
from shared.playback import PlaybackNode
from shared.runtime import Service
from shared.serving import run_service


def build(svc: Service) -> Node:
    """The service's node, from its settings (the process and in-process runs build it alike)."""
    cfg: IrConfig = svc.config
    if cfg.backend == "replay":
        return PlaybackNode("ir", topics.IR_SENT, cfg.replay)

    def transmitter(node):
        try:
            return open_transmitter(cfg, node)
        except TandemError as exc:
            raise ConfigError(str(exc)) from None

    return IrNode(cfg, transmitter)


if __name__ == "__main__":
    run_service("ir", IrConfig, build)
