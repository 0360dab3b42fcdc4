"""The camera process: a backend → :class:`~services.camera.node.CameraNode` → ``image``.

Backends: ``sim`` (renders ``truth_*`` through the run's true camera,
``[world.camera]``: the scene as it was at exposure time, with the true latency,
drops, blur, rolling shutter, gain, vignetting, shadows and noise), ``hardware``
(OpenCV device, file or URL), ``replay`` (a recording's frames at the recorded
pace, re-stamped onto the live clock: :mod:`shared.playback`). A source or a
recording that cannot open at start is a clear error (exit 2).
"""

from __future__ import annotations

from services.camera.backends import CameraError, CvCamera, SimCamera
from services.camera.config import CameraConfig
from services.camera.node import CameraNode
from services.world.truth import realize_deployment
from shared import topics
from shared.errors import ConfigError
from shared.node import Node
from shared.playback import PlaybackNode
from shared.runtime import Service
from shared.serving import run_service


def build(svc: Service) -> Node:
    """The service's node, from its settings (the process and in-process runs build it alike)."""
    cfg: CameraConfig = svc.config
    if cfg.backend == "replay":
        return PlaybackNode("camera", topics.IMAGE, cfg.replay)

    def open_backend(node):
        if cfg.backend == "sim":
            return SimCamera(node, svc.models, svc.arena(cfg.map_file), cfg, svc.seed,
                             realize_deployment(svc.deployment))
        try:
            return CvCamera(cfg, svc.models)
        except CameraError as exc:
            raise ConfigError(str(exc)) from None

    return CameraNode(cfg, open_backend)


if __name__ == "__main__":
    run_service("camera", CameraConfig, build)
