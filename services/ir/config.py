"""Config of the ``ir`` service (the ``[services.ir]`` table of a deploy file).

Units are in the field names. ``validate()`` raises ``ValueError`` for values
that cannot work; :func:`shared.config.load` turns that into a ``ConfigError``
naming the file and section. Example::

    [services.ir]
    backend = "hardware"
    port = "/dev/ttyACM0"
    min_gap_ms = 200
    stale_ms = 450
    sources = ["teleop", "executor"]
    source_timeout_ms = {teleop = 300}

The command mux (shared/mux.py): the driver obeys the ``sources`` listed, in
priority order teleop > executor > mission, each on its own key
(``humanoid/ir/cmd/<source>``) and fresh for its timeout after its newest
command (``source_timeout_ms``; a source not named there: ``stale_ms``). When
no source is fresh the humanoid gets the stop code at that instant: within
0.5 s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

from shared.config import NonNegative, Positive, Range
from shared.mux import MAX_TIMEOUT_MS, source_timeouts_ms
from shared.playback import ReplaySettings
from shared.topics import COMMAND_SOURCES

STANDARD_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)


@dataclass(frozen=True)
class IrConfig:
    backend: Literal["sim", "hardware", "replay"] = "sim"
    # commander (all backends)
    min_gap_ms: NonNegative = 200.0          # least time between two IR codes
    sources: tuple[str, ...] = COMMAND_SOURCES    # the command sources obeyed, highest priority first
    stale_ms: Annotated[float, Range(gt=0, le=MAX_TIMEOUT_MS)] = 450.0   # a source is fresh this long after its
                                       # newest command; none fresh -> stop at that instant (within 0.5 s)
    source_timeout_ms: dict[str, float] = field(default_factory=dict)   # per source, e.g. {teleop = 300.0}
    rate_hz: Annotated[float, Range(gt=0, le=1000)] = 50.0              # how often the service ticks the commander
    stop_at_start: bool = True         # send stop on the first tick
    refresh_ms: NonNegative = 1000.0         # re-send the current code this often (IR is unacknowledged); 0: never
    repeats: Annotated[int, Range(ge=0, le=5)] = 0                   # send each new code this many more times, min_gap_ms apart (lost codes)
    # hardware backend: the serial IR transmitter (docs/protocols.md §1)
    port: str = "/dev/ttyACM0"         # device path or pyserial URL (socket://, rfc2217://)
    baud: int = 115200
    ack_timeout_ms: Annotated[float, Range(gt=0, le=5000)] = 150.0      # wait for OK/ERR after each IR line
    retries: Annotated[int, Range(ge=0, le=5)] = 1                   # re-sends after a missing answer
    handshake_timeout_ms: Positive = 2500.0  # PING/PONG at open (board reset on open ~2 s)
    # an idle link is checked (PING) this often; the firmware stops the toy after 1000 ms without a line
    keepalive_ms: Annotated[float, Range(gt=0, le=400)] = 250.0
    # replay backend: a recording's ir_sent codes at the recorded pace, re-stamped (shared/playback.py); no
    # command is obeyed and nothing is emitted
    replay: ReplaySettings = field(default_factory=ReplaySettings)

    def validate(self) -> None:
        self.replay.require(self.backend)
        shortest = min(self.timeouts_ms().values())
        if self.min_gap_ms >= shortest:
            raise ValueError(f"min_gap_ms ({self.min_gap_ms:g}) must be below every source's timeout "
                             f"({shortest:g} ms), or a stale stop could wait longer than the staleness itself")
        if 0 < self.refresh_ms < self.min_gap_ms:
            raise ValueError(f"refresh_ms must be 0 (never) or at least min_gap_ms, got {self.refresh_ms}")
        if 1000.0 / self.rate_hz > self.stale_ms / 2:
            raise ValueError(f"rate_hz {self.rate_hz} is too slow for stale_ms {self.stale_ms}: "
                             "tick at least twice per stale period")
        if self.backend == "hardware" and not self.port.strip():
            raise ValueError("port must name the IR transmitter's serial device for the hardware backend")
        if self.baud not in STANDARD_BAUDS:
            raise ValueError(f"baud must be one of {list(STANDARD_BAUDS)}, got {self.baud}")

    def timeouts_ms(self) -> dict[str, float]:
        """Each configured source's timeout (ValueError for a bad ``sources`` or ``source_timeout_ms``)."""
        return source_timeouts_ms(self.sources, self.source_timeout_ms, self.stale_ms)

    @property
    def min_gap_s(self) -> float:
        return self.min_gap_ms / 1000.0

    @property
    def stale_s(self) -> float:
        return self.stale_ms / 1000.0

    def transmitter_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``IrTransmitter(self.port, **kwargs)``."""
        return {
            "baud": self.baud,
            "min_gap_s": self.min_gap_s,
            "ack_timeout_s": self.ack_timeout_ms / 1000.0,
            "retries": self.retries,
            "handshake_timeout_s": self.handshake_timeout_ms / 1000.0,
            "keepalive_s": self.keepalive_ms / 1000.0,
        }

    def commander_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``IrCommander(transmitter, **kwargs)``."""
        return {"min_gap_s": self.min_gap_s, "stale_s": self.stale_s, "stop_at_start": self.stop_at_start,
                "refresh_s": self.refresh_ms / 1000.0, "repeats": self.repeats}


CONFIG = IrConfig
