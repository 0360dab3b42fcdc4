"""Config of the simulator (``[services.world]``)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Disturbance:
    """A zone where Karel's wheels slip much more (THESIS.md §5 robustness test)."""
    centre_m: tuple[float, float] = (6.5, 4.5)
    radius_m: float = 0.0            # 0: no disturbance
    slip_variance_factor: float = 10.0


@dataclass(frozen=True)
class WorldConfig:
    rate_hz: float = 100.0
    karel_start: tuple[float, float, float] = (1.5, 1.5, 0.0)       # x m, y m, theta deg
    humanoid_start: tuple[float, float, float] = (1.9, 1.5, 0.0)
    map_file: str = ""               # obstacles and border (planner map TOML); "" = floor grid area, no obstacles
    # Karel: true wheel radii differ from the nominal model (systematic error, THESIS.md §3)
    wheel_radius_error_right: float = 0.004    # fraction: true = nominal * (1 + error)
    wheel_radius_error_left: float = -0.003
    slip_std: float = 0.03           # per-step wheel slip, fraction of the increment (non-systematic error)
    # humanoid gait noise (a toy walks unevenly)
    walk_speed_std_frac: float = 0.05    # per-command gain drawn once per command
    turn_rate_std_frac: float = 0.05
    gait_jitter_std_frac: float = 0.10   # per-step jitter
    actuator_timeout_ms: float = 600.0
    disturbance: Disturbance = field(default_factory=Disturbance)

    def validate(self) -> None:
        if self.rate_hz <= 0:
            raise ValueError("rate_hz must be positive")
        if min(self.slip_std, self.walk_speed_std_frac, self.turn_rate_std_frac, self.gait_jitter_std_frac) < 0:
            raise ValueError("noise levels must be non-negative")


CONFIG = WorldConfig
