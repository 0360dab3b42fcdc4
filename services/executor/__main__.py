"""The executor process: the estimates and the plans → :class:`~services.executor.node.ExecutorNode` → ``ir_cmd_executor``, ``wheel_cmd_executor``."""

from __future__ import annotations

from services.executor.config import ExecutorServiceConfig
from services.executor.node import ExecutorNode
from shared.node import Node
from shared.runtime import Service
from shared.scenario import load_setting
from shared.serving import run_service


def build(svc: Service) -> Node:
    """The service's node, from its settings (the process and in-process runs build it alike)."""
    cfg: ExecutorServiceConfig = svc.config
    goal = load_setting(svc.scenario_path(cfg.scenario)).humanoid_goal
    return ExecutorNode(cfg, svc.models, goal)


if __name__ == "__main__":
    run_service("executor", ExecutorServiceConfig, build)
