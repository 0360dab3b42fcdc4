"""The wheel driver process: ``wheel_cmd_<source>`` → :class:`~services.wheels.node.WheelsNode` → ``ticks``.

Backends: ``sim`` (the world's true wheels, quantized with the true encoder
resolution), ``hardware`` (the motor MCU on a serial line, docs/protocols.md),
``replay`` (a recording's ticks at the recorded pace, re-stamped onto the live
clock: :mod:`shared.playback`). A missing or silent motor board, or a recording
without ticks, at start is a clear error (exit 2).
"""

from __future__ import annotations

from services.wheels.backends import open_backend
from services.wheels.config import WheelsConfig
from services.wheels.node import WheelsNode
from services.world.truth import load_truth
from shared import topics
from shared.errors import ConfigError, TandemError
from shared.node import Node
from shared.playback import PlaybackNode
from shared.runtime import Service
from shared.serving import run_service


def build(svc: Service) -> Node:
    """The service's node, from its settings (the process and in-process runs build it alike)."""
    cfg: WheelsConfig = svc.config
    if cfg.backend == "replay":
        return PlaybackNode("wheels", topics.TICKS, cfg.replay)

    def backend(node):
        try:
            truth = None
            if cfg.backend == "sim":        # the simulated encoders are the world's true ones
                truth = load_truth(svc.deployment.world, svc.deployment.path).karel
            return open_backend(cfg.backend, node, svc.models.karel, cfg, truth)
        except TandemError as exc:  # a missing or silent motor board
            raise ConfigError(str(exc)) from None

    return WheelsNode(cfg, svc.models.karel.ticks_per_rev, backend)


if __name__ == "__main__":
    run_service("wheels", WheelsConfig, build)
