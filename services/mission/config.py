"""Config of the loop mission (``[services.mission]``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: float = 20.0
    side_m: float = 2.0
    speed_mps: float = 0.25
    turn_rate_degps: float = 45.0
    turn_left: bool = True
    start_delay_s: float = 1.0

    def validate(self) -> None:
        if self.side_m <= 0 or self.speed_mps <= 0 or self.turn_rate_degps <= 0 or self.rate_hz <= 0:
            raise ValueError("side_m, speed_mps, turn_rate_degps and rate_hz must be positive")


CONFIG = LoopConfig
