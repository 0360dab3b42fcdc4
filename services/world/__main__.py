"""The simulator process: the sim actuators → :class:`~services.world.node.WorldNode` → ``truth_*``."""

from __future__ import annotations

import dataclasses

from services.world.config import WorldConfig
from services.world.core import World
from services.world.node import WorldNode
from services.world.truth import realize_deployment
from shared.node import Node
from shared.runtime import Service
from shared.serving import run_service


def build(svc: Service) -> Node:
    """The service's node, from its settings (the process and in-process runs build it alike)."""
    cfg: WorldConfig = svc.config
    if svc.scenario is not None:       # a scenario sets where both robots start
        sc = svc.scenario
        cfg = dataclasses.replace(cfg, karel_start=(sc.karel_start.x_m, sc.karel_start.y_m, sc.karel_start.theta_deg),
                                  humanoid_start=(sc.humanoid_start.x_m, sc.humanoid_start.y_m,
                                                  sc.humanoid_start.theta_deg))
    world = World(cfg, realize_deployment(svc.deployment), svc.arena(cfg.map_file), svc.seed)
    return WorldNode(cfg, world)


if __name__ == "__main__":
    run_service("world", WorldConfig, build)
