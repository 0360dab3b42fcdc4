"""An open-loop closed-loop route: legs of straight driving and quarter turns."""

from __future__ import annotations

import math

from services.mission.config import LoopConfig


class SquareLoop:
    """Body velocity (v, w) as a function of time along a square loop."""

    def __init__(self, cfg: LoopConfig):
        self.cfg = cfg
        self.t_leg = cfg.side_m / cfg.speed_mps
        self.w = math.radians(cfg.turn_rate_degps) * (1 if cfg.turn_left else -1)
        self.t_turn = (math.pi / 2) / abs(self.w)
        self.t_lap = 4 * (self.t_leg + self.t_turn)

    def command(self, t_s: float) -> tuple[float, float, int, int]:
        """(v, w, leg index, lap index) at ``t_s`` seconds after the start."""
        t = t_s - self.cfg.start_delay_s
        if t < 0:
            return 0.0, 0.0, -1, 0
        lap, t = divmod(t, self.t_lap)
        leg, t = divmod(t, self.t_leg + self.t_turn)
        if t < self.t_leg:
            return self.cfg.speed_mps, 0.0, int(leg), int(lap)
        return 0.0, self.w, int(leg), int(lap)
