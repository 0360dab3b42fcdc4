"""Config of the wheel driver (``[services.wheels]``; serial settings under ``hardware``).

The command mux (shared/mux.py): the driver obeys the ``sources`` listed, in
priority order teleop > executor > mission, each on its own key
(``karel/wheels/cmd/<source>``) and fresh for its timeout after its newest
command (``source_timeout_ms``, a source not named there: ``cmd_timeout_ms``).
When no source is fresh the wheels stop at that instant: within 0.5 s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

from services.wheels.hardware_config import WheelsHardwareConfig
from shared.config import Positive, Range
from shared.mux import MAX_TIMEOUT_MS, source_timeouts_ms
from shared.playback import ReplaySettings
from shared.topics import COMMAND_SOURCES


@dataclass(frozen=True)
class WheelsConfig:
    backend: Literal["sim", "hardware", "replay"] = "sim"
    rate_hz: Positive = 50.0
    sources: tuple[str, ...] = COMMAND_SOURCES    # the command sources obeyed, highest priority first
    cmd_timeout_ms: Annotated[float, Range(gt=0, le=MAX_TIMEOUT_MS)] = 450.0
    # a source is fresh this long after its newest command; none fresh stops the wheels at that instant:
    # within 0.5 s, and before the motor board's own watchdog (500 ms, docs/protocols.md)
    source_timeout_ms: dict[str, float] = field(default_factory=dict)   # per source, e.g. {teleop = 300.0}
    max_wheel_radps: Positive = 12.0     # a set point beyond this is clamped to it (counted: clamped)
    hardware: WheelsHardwareConfig = field(default_factory=WheelsHardwareConfig)
    # replay: a recording's ticks at the recorded pace, re-stamped (shared/playback.py); no command is obeyed
    replay: ReplaySettings = field(default_factory=ReplaySettings)

    def validate(self) -> None:
        self.replay.require(self.backend)
        timeouts = self.timeouts_ms()
        if self.backend == "hardware" and self.hardware.cmd_timeout_ms < max(timeouts.values()):
            raise ValueError(f"hardware.cmd_timeout_ms ({self.hardware.cmd_timeout_ms:g}) must not be below a "
                             f"source's timeout ({max(timeouts.values()):g} ms): the serial driver's own watchdog "
                             "is the backstop behind the command mux, not a shorter stop")

    def timeouts_ms(self) -> dict[str, float]:
        """Each configured source's timeout (ValueError for a bad ``sources`` or ``source_timeout_ms``)."""
        return source_timeouts_ms(self.sources, self.source_timeout_ms, self.cmd_timeout_ms)


CONFIG = WheelsConfig
