"""The planner process: ``plan_request`` and the estimates → :class:`~services.planner.node.PlannerNode` → plans."""

from __future__ import annotations

from services.planner.config import PlannerServiceConfig
from services.planner.node import PlannerNode
from services.planner.scenario import load_scenario
from shared.node import Node
from shared.runtime import Service
from shared.serving import run_service


def build(svc: Service) -> Node:
    """The service's node, from its settings (the process and in-process runs build it alike)."""
    cfg: PlannerServiceConfig = svc.config
    scenario = load_scenario(svc.scenario_path(cfg.scenario))
    return PlannerNode(cfg, scenario)


if __name__ == "__main__":
    run_service("planner", PlannerServiceConfig, build)
