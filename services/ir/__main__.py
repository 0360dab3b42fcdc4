"""Wiring of the IR commander.

Keys in:  ``humanoid/ir/cmd`` (humanoid.ir_cmd) from the executor or mission.
Keys out: ``humanoid/ir/sent`` (humanoid.ir_cmd): every code actually emitted,
          stamped when it went out: the humanoid filter predicts from these.
Backends: ``sim`` (drives the world's humanoid), ``hardware`` (serial IR
          transmitter, docs/protocols.md).
Failure:  unknown command names are counted and dropped; commands older than
          ``stale_ms`` make the humanoid stop; a missing transmitter at start
          is a clear error (exit 2).
"""

from __future__ import annotations

import logging
import time

from services.ir.backends import open_transmitter
from services.ir.commander import IrCommander
from services.ir.config import IrConfig
from shared.errors import ConfigError, TandemError
from shared.ir_codes import UnknownCommandError
from shared.runtime import Service, StatusPublisher, run

log = logging.getLogger("ir")


def main() -> None:
    svc = Service("ir", IrConfig)
    cfg: IrConfig = svc.config
    with svc.bus() as bus:
        try:
            tx = open_transmitter(cfg, bus)
        except TandemError as exc:
            raise ConfigError(str(exc)) from None
        commander = IrCommander(tx, **cfg.commander_kwargs())
        cmds = bus.subscribe(bus.keys.ir_cmd, "humanoid.ir_cmd")
        sent = bus.publisher(bus.keys.ir_sent, "humanoid.ir_cmd", "humanoid")
        status = StatusPublisher(svc, bus, commander.status)
        try:
            for _ in svc.loop(cfg.rate_hz):
                for msg in cmds.messages():
                    try:
                        commander.command(msg["command"])
                    except UnknownCommandError as exc:
                        log.warning("%s", exc)
                went_out = commander.tick()
                if went_out is not None:
                    sent.put({"command": went_out.value}, time.time_ns())
                status.maybe_publish()
        finally:
            stopped = commander.shutdown()
            if stopped:
                sent.put({"command": "stop"}, time.time_ns())
            close = getattr(tx, "close", None)
            if close:
                close()


if __name__ == "__main__":
    run(main)
