"""Config of the loop mission (``[services.mission]``)."""

from __future__ import annotations

from dataclasses import dataclass

from shared.config import NonNegative, Positive


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: Positive = 20.0
    side_m: Positive = 2.0
    speed_mps: Positive = 0.25
    turn_rate_degps: Positive = 45.0
    turn_left: bool = True
    start_delay_s: NonNegative = 1.0


CONFIG = LoopConfig
