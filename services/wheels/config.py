"""Config of the wheel driver (``[services.wheels]``; serial settings under ``hardware``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from services.wheels.hardware_config import WheelsHardwareConfig
from shared.config import Positive


@dataclass(frozen=True)
class WheelsConfig:
    backend: Literal["sim", "hardware"] = "sim"   # replay: `tandem replay` takes the driver's place
    rate_hz: Positive = 50.0
    cmd_timeout_ms: Positive = 450.0     # no command for this long stops the wheels: within 0.5 s at the wheels,
                                         # and before the motor board's own watchdog (500 ms, docs/protocols.md)
    max_wheel_radps: Positive = 12.0     # a set point beyond this is clamped to it (counted: clamped)
    hardware: WheelsHardwareConfig = field(default_factory=WheelsHardwareConfig)


CONFIG = WheelsConfig
