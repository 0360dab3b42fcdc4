"""Config of the wheels service's ``hardware`` backend (the serial motor MCU).

Meant to sit in the wheels service config as a sub-table, e.g.
``hardware: WheelsHardwareConfig`` loaded from::

    [services.wheels.hardware]
    port = "/dev/ttyACM1"
    cmd_timeout_ms = 450

The physical numbers (ticks per revolution, speed limit) come from
``[model.karel]`` (:class:`shared.models.KarelModel`), not from here.
``validate()`` raises ``ValueError``; :func:`shared.config.load` reports it
with the file and section.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

from shared.config import NonNegative, Positive, Range

STANDARD_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
BOARD_WATCHDOG_MS = 500.0     # the motor board's own watchdog (docs/protocols.md §2.3)
LATENCY_MARGIN_MS = 100.0     # host scheduling and USB latency the keep-alive must leave room for


@dataclass(frozen=True)
class WheelsHardwareConfig:
    port: str = "/dev/ttyACM0"       # device path or pyserial URL (socket://, rfc2217://)
    baud: int = 115200
    # no set_speeds for this long -> zeros: the backstop behind the driver's command mux, which stops the wheels
    # 450 ms after the last fresh command (so not below a source's timeout: checked by the wheels config), and
    # before the MCU's own 500 ms watchdog (docs/protocols.md §2.3)
    cmd_timeout_ms: Annotated[float, Range(gt=0, le=10_000)] = 450.0
    # a line (the set points, zeros once stopped) at least this often: one lost line plus the latency margin
    # stays within the board's watchdog, 2 x keepalive_ms + 100 <= 500
    keepalive_ms: Positive = 200.0
    silence_ms: Positive = 200.0        # no encoder report for this long: the board is reported silent
    ready_timeout_ms: NonNegative = 3000.0  # first encoder report expected within this at open; 0 = don't wait
    clock_drift_ppm: Annotated[float, Range(ge=0, le=100_000)] = 1000.0  # bound on MCU vs host clock drift, for host stamps
    poll_rate_hz: Annotated[float, Range(gt=0, le=1000)] = 100.0      # how often the service polls and ticks the driver

    def validate(self) -> None:
        if not self.port.strip():
            raise ValueError("port must name the motor MCU's serial device")
        if self.baud not in STANDARD_BAUDS:
            raise ValueError(f"baud must be one of {list(STANDARD_BAUDS)}, got {self.baud}")
        if not self.keepalive_ms <= self.cmd_timeout_ms:
            raise ValueError(f"keepalive_ms must be at most cmd_timeout_ms, got {self.keepalive_ms}")
        if 2 * self.keepalive_ms + LATENCY_MARGIN_MS > BOARD_WATCHDOG_MS:
            raise ValueError(f"keepalive_ms {self.keepalive_ms:g} is too long for the board's {BOARD_WATCHDOG_MS:g} ms "
                             f"watchdog: one lost line plus {LATENCY_MARGIN_MS:g} ms must fit (at most "
                             f"{(BOARD_WATCHDOG_MS - LATENCY_MARGIN_MS) / 2:g} ms)")
        if 1000.0 / self.poll_rate_hz > self.cmd_timeout_ms / 2:
            raise ValueError(f"poll_rate_hz {self.poll_rate_hz} is too slow for cmd_timeout_ms "
                             f"{self.cmd_timeout_ms}: tick at least twice per timeout")

    def driver_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``SerialWheels(self.port, model, **kwargs)``."""
        return {
            "cmd_timeout_s": self.cmd_timeout_ms / 1000.0,
            "baud": self.baud,
            "keepalive_s": self.keepalive_ms / 1000.0,
            "ready_timeout_s": self.ready_timeout_ms / 1000.0 if self.ready_timeout_ms > 0 else None,
            "clock_drift_ppm": self.clock_drift_ppm,
            "silence_s": self.silence_ms / 1000.0,
        }
