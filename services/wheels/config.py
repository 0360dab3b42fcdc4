"""Config of the wheel driver (``[services.wheels]``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class WheelsConfig:
    backend: Literal["sim", "hardware"] = "sim"
    rate_hz: float = 50.0
    cmd_timeout_ms: float = 500.0
    port: str = "/dev/ttyACM0"       # hardware: serial device or pyserial URL
    baud: int = 115200

    def validate(self) -> None:
        if self.rate_hz <= 0 or self.cmd_timeout_ms <= 0:
            raise ValueError("rate_hz and cmd_timeout_ms must be positive")


CONFIG = WheelsConfig
