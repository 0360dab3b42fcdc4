"""The loop mission on the LocalBus: it drives the square, and a restarted mission goes on where it was."""

from __future__ import annotations

from services.mission.config import LoopConfig
from services.mission.node import MissionNode
from shared import topics
from shared.localbus import LocalBus
from shared.models import KarelModel


def drive(seconds: float, restored: dict | None = None) -> tuple[MissionNode, list]:
    bus = LocalBus()
    node = MissionNode(LoopConfig(), KarelModel())
    node.restored = restored
    bus.add(node)
    cmds = []
    bus.tap(topics.WHEEL_CMD_MISSION, lambda m: cmds.append((m.right_radps, m.left_radps)))
    bus.run_for(seconds)
    return node, cmds


def test_a_restarted_mission_goes_on_along_its_route_not_from_the_start():
    first, _ = drive(14.0)
    kept = first.state()
    assert 13.5 <= kept["route_s"] <= 14.0 and (first.lap, first.leg) > (0, 0)
    resumed, cmds = drive(0.5, restored=kept)
    fresh, fresh_cmds = drive(0.5)
    assert (resumed.lap, resumed.leg) == (first.lap, first.leg) and resumed.counters["resumed"] == 1
    assert resumed.state()["route_s"] > kept["route_s"]
    assert fresh_cmds[0] == (0.0, 0.0) and cmds[0] != (0.0, 0.0)      # a fresh start waits its start delay
