"""Config of the simulator (``[services.world]``).

Only *how the simulation runs* lives here (rate, starts, map, actuator
timeout, the slip-zone experiment). *What the robots really are* (wheel
sizes, slip, motor lag, gait, IR losses) is the ``[world]`` profile:
``services/world/truth.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Disturbance:
    """A zone where Karel's wheels slip much more (docs/thesis.md §5 robustness test).

    Inside the disc, the variance of both of the truth's slip terms
    (``slip_per_step_frac``, ``slip_frac_of_distance``) is multiplied by
    ``slip_variance_factor`` (their standard deviations by its square root).
    """
    centre_m: tuple[float, float] = (6.5, 4.5)
    radius_m: float = 0.0            # 0: no disturbance
    slip_variance_factor: float = 10.0

    def validate(self) -> None:
        if self.radius_m < 0 or self.slip_variance_factor < 0:
            raise ValueError("disturbance radius_m and slip_variance_factor must be non-negative")


@dataclass(frozen=True)
class WorldConfig:
    rate_hz: float = 100.0
    karel_start: tuple[float, float, float] = (1.5, 1.5, 0.0)       # x m, y m, theta deg
    humanoid_start: tuple[float, float, float] = (1.9, 1.5, 0.0)
    map_file: str = ""               # obstacles and border (planner map TOML); "" = floor grid area, no obstacles
    actuator_timeout_ms: float = 600.0
    disturbance: Disturbance = field(default_factory=Disturbance)

    def validate(self) -> None:
        if self.rate_hz <= 0:
            raise ValueError("rate_hz must be positive")
        if self.actuator_timeout_ms <= 0:
            raise ValueError("actuator_timeout_ms must be positive")


CONFIG = WorldConfig
