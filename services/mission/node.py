"""The loop mission node: Karel drives the configured square, open loop.

Out:  ``wheel_cmd_mission`` every ``1/rate_hz`` s; zero speeds at the end. The leg and
      the lap go into the service's health status.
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

    def start(self) -> None:
        self._t0_ns = self.now_ns()

    def drive(self, now_ns: int) -> None:
        v, w, self.leg, self.lap = self.route.command((now_ns - self._t0_ns) * 1e-9)
        right, left = self.karel.wheel_speeds(v, w)
        self.cmd.put(WheelCmd(stamp_ns=now_ns, right_radps=right, left_radps=left))

    def health(self) -> dict:
        return {"leg": self.leg, "lap": self.lap}

    def stop(self) -> None:
        self.cmd.put(WheelCmd(stamp_ns=self.now_ns(), right_radps=0.0, left_radps=0.0))
