"""The loop mission process: :class:`~services.mission.node.MissionNode` → ``wheel_cmd_mission``."""

from __future__ import annotations

from services.mission.config import LoopConfig
from services.mission.node import MissionNode
from shared.node import Node
from shared.runtime import Service
from shared.serving import run_service


def build(svc: Service) -> Node:
    """The service's node, from its settings (the process and in-process runs build it alike)."""
    cfg: LoopConfig = svc.config
    return MissionNode(cfg, svc.models.karel)


if __name__ == "__main__":
    run_service("mission", LoopConfig, build)
