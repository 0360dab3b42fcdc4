"""Drivers that steer the simulated robots along a route from their true pose.

The experiments need the *same* trajectory for every estimator they compare,
so the route is driven from ground truth, as a careful human operator would.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from shared import topics
from shared.geometry import wrap_scalar
from shared.messages import Truth, WheelCmd
from shared.models import KarelModel
from shared.node import Node


class WaypointDriver:
    """Turn in place toward the next waypoint, then drive to it with heading correction."""

    def __init__(self, waypoints: Sequence[tuple[float, float]], speed_mps: float = 0.3,
                 turn_rate_radps: float = 0.8, reach_m: float = 0.05, loop: bool = False):
        self.waypoints = list(waypoints)
        self.speed, self.turn_rate, self.reach, self.loop = speed_mps, turn_rate_radps, reach_m, loop
        self.index = 0

    @property
    def done(self) -> bool:
        return self.index >= len(self.waypoints)

    def command(self, pose) -> tuple[float, float]:
        """Body velocities (v m/s, w rad/s) from the true pose."""
        if self.done:
            return 0.0, 0.0
        x, y, th = pose
        gx, gy = self.waypoints[self.index]
        dist = math.hypot(gx - x, gy - y)
        if dist < self.reach:
            self.index += 1
            if self.done and self.loop:
                self.index = 0
            return self.command(pose) if not self.done else (0.0, 0.0)
        err = wrap_scalar(math.atan2(gy - y, gx - x) - th)
        w = max(-self.turn_rate, min(self.turn_rate, 3.0 * err))
        if abs(err) > math.radians(15):
            return 0.0, w
        return min(self.speed, 1.5 * dist + 0.05), w


class RouteNode(Node):
    """The careful operator as a node: a wheel command from every true pose of Karel (``truth_karel``)."""

    def __init__(self, driver: WaypointDriver, karel: KarelModel):
        super().__init__("route")
        self.driver, self.karel = driver, karel
        self.cmd = self.publisher(topics.WHEEL_CMD_MISSION)   # drives as the mission source would
        self.subscribe(topics.TRUTH_KAREL, self.on_truth)

    def on_truth(self, msg: Truth) -> None:
        right, left = self.karel.wheel_speeds(*self.driver.command(msg.pose))
        self.cmd.put(WheelCmd(stamp_ns=msg.stamp_ns, right_radps=right, left_radps=left))
