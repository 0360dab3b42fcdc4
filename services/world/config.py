"""Config of the simulator (``[services.world]``).

Only *how the simulation runs* lives here (rate, starts, map, actuator
timeout, the slip-zone experiment). *What the robots really are* (wheel
sizes, slip, motor lag, gait, IR losses) is the ``[world]`` profile:
``services/world/truth.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from shared.config import NonNegative, Positive


@dataclass(frozen=True)
class Disturbance:
    """A zone where Karel's wheels slip much more (docs/thesis.md §5 robustness test).

    Inside the disc, the variance of both of the truth's slip terms
    (``slip_per_step_frac``, ``slip_frac_of_distance``) is multiplied by
    ``slip_variance_factor`` (their standard deviations by its square root).
    """
    centre_m: tuple[float, float] = (6.5, 4.5)
    radius_m: NonNegative = 0.0      # 0: no disturbance
    slip_variance_factor: NonNegative = 10.0


@dataclass(frozen=True)
class WorldConfig:
    rate_hz: Positive = 100.0        # physics steps per second
    truth_hz: Positive = 50.0        # truth messages per second (at most one per step): the camera
                                     # interpolates between them, the sim wheels sample the newest
    karel_start: tuple[float, float, float] = (1.5, 1.5, 0.0)       # x m, y m, theta deg
    humanoid_start: tuple[float, float, float] = (1.9, 1.5, 0.0)
    map_file: str = ""               # obstacles and border (planner map TOML); "" = floor grid area, no obstacles
    actuator_timeout_ms: Positive = 600.0
    disturbance: Disturbance = field(default_factory=Disturbance)


CONFIG = WorldConfig
