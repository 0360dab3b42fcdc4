"""The vision process: ``image`` → :class:`~services.vision.node.VisionNode` → ``lines``, ``marker``."""

from __future__ import annotations

from services.vision.config import VisionConfig
from services.vision.node import VisionNode
from shared.node import Node
from shared.runtime import Service
from shared.serving import run_service


def build(svc: Service) -> Node:
    """The service's node, from its settings (the process and in-process runs build it alike)."""
    cfg: VisionConfig = svc.config
    return VisionNode(cfg, svc.models)


if __name__ == "__main__":
    run_service("vision", VisionConfig, build)
