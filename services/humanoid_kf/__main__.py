"""The humanoid localization process: ``marker``, ``ir_sent``, Karel's poses → :class:`~services.humanoid_kf.node.HumanoidKfNode` → ``humanoid_pose`` (+ relative, baseline, status)."""

from __future__ import annotations

from services.humanoid_kf.config import HumanoidServiceConfig
from services.humanoid_kf.node import HumanoidKfNode
from shared.node import Node
from shared.runtime import Service
from shared.serving import run_service


def build(svc: Service) -> Node:
    """The service's node, from its settings (the process and in-process runs build it alike)."""
    cfg: HumanoidServiceConfig = svc.config
    return HumanoidKfNode(cfg, svc.models)


if __name__ == "__main__":
    run_service("humanoid_kf", HumanoidServiceConfig, build)
