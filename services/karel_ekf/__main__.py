"""Karel's localization process: ``ticks``, ``lines`` → :class:`~services.karel_ekf.node.KarelEkfNode` → ``karel_pose`` (+ baselines)."""

from __future__ import annotations

from services.karel_ekf.config import EstimatorConfig
from services.karel_ekf.node import KarelEkfNode
from shared.node import Node
from shared.runtime import Service
from shared.serving import run_service


def build(svc: Service) -> Node:
    """The service's node, from its settings (the process and in-process runs build it alike)."""
    cfg: EstimatorConfig = svc.config
    start = svc.scenario.karel_start if svc.scenario is not None else None
    return KarelEkfNode(cfg, svc.models, start)


if __name__ == "__main__":
    run_service("karel_ekf", EstimatorConfig, build)
