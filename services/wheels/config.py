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
    cmd_timeout_ms: Positive = 500.0
    max_wheel_radps: Positive = 12.0     # a set point beyond this is clamped to it (counted: clamped)
    hardware: WheelsHardwareConfig = field(default_factory=WheelsHardwareConfig)


CONFIG = WheelsConfig
