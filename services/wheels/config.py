"""Config of the wheel driver (``[services.wheels]``; serial settings under ``hardware``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from services.wheels.hardware_config import WheelsHardwareConfig


@dataclass(frozen=True)
class WheelsConfig:
    backend: Literal["sim", "hardware"] = "sim"   # replay: `tandem replay` takes the driver's place
    rate_hz: float = 50.0
    cmd_timeout_ms: float = 500.0
    hardware: WheelsHardwareConfig = field(default_factory=WheelsHardwareConfig)

    def validate(self) -> None:
        if self.rate_hz <= 0 or self.cmd_timeout_ms <= 0:
            raise ValueError("rate_hz and cmd_timeout_ms must be positive")


CONFIG = WheelsConfig
