"""Where the robots may be: a border rectangle and rectangular obstacles.

Shared by the simulator (collisions), the camera renderer (obstacle boxes),
the recorder (map view) and the planner (its map files, ``deploy/maps/``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Rect:
    x0: float
    x1: float
    y0: float
    y1: float
    name: str = ""

    def distance(self, x: float, y: float) -> float:
        """Distance from a point to the rectangle (0 inside)."""
        dx = max(self.x0 - x, 0.0, x - self.x1)
        dy = max(self.y0 - y, 0.0, y - self.y1)
        return math.hypot(dx, dy)


@dataclass(frozen=True)
class Arena:
    border: Rect
    obstacles: tuple[Rect, ...] = ()
    obstacle_height_m: float = 0.5

    def disc_free(self, x: float, y: float, r: float) -> bool:
        """True when a disc of radius r at (x, y) is inside the border and off every obstacle."""
        b = self.border
        if x - r < b.x0 or x + r > b.x1 or y - r < b.y0 or y + r > b.y1:
            return False
        return all(o.distance(x, y) >= r for o in self.obstacles)
