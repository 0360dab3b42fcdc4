"""The loop mission node: Karel drives the configured square, open loop.

Out:  ``wheel_cmd_mission`` every ``1/rate_hz`` s; zero speeds at the end. The leg and
      the lap go into the service's health status.
Restart: the time along the route is kept every 0.2 s (``Node.keep``); a
      restarted mission goes on from there (Karel stood still meanwhile).
"""

from __future__ import annotations

from services.mission.config import LoopConfig
from services.mission.core import SquareLoop
from shared import topics
from shared.messages import WheelCmd
from shared.models import KarelModel
from shared.node import Node


class MissionNode(Node):
    def __init__(self, cfg: LoopConfig, karel: KarelModel):
        super().__init__("mission")
        self.route, self.karel = SquareLoop(cfg), karel
        self.cmd = self.publisher(topics.WHEEL_CMD_MISSION)
        self.leg, self.lap = -1, 0
        self._t0_ns = 0
        self.every(1.0 / cfg.rate_hz, self.drive)
        self.keep(self.state, every_s=0.2)

    def start(self) -> None:
        route_s = float((self.restored or {}).get("route_s", 0.0))
        self._t0_ns = self.now_ns() - int(route_s * 1e9)
        if self.restored:
            self.count("resumed")

    def state(self) -> dict:
        return {"route_s": (self.now_ns() - self._t0_ns) * 1e-9}

    def drive(self, now_ns: int) -> None:
        v, w, self.leg, self.lap = self.route.command((now_ns - self._t0_ns) * 1e-9)
        right, left = self.karel.wheel_speeds(v, w)
        self.cmd.put(WheelCmd(stamp_ns=now_ns, right_radps=right, left_radps=left))

    def health(self) -> dict:
        return {"leg": self.leg, "lap": self.lap}

    def stop(self) -> None:
        self.cmd.put(WheelCmd(stamp_ns=self.now_ns(), right_radps=0.0, left_radps=0.0))
