"""The camera node: a frame from the backend every ``1/rate_hz`` s → ``image``.

Out:  ``image`` (karel.image, ``encoding``: JPEG by default), each frame stamped by the backend: host
      receive time − ``latency_offset_ms`` (the sim backend stamps its frames
      the same way). A frame not newer than the last one is not sent again.
Backends (``backends.py``): ``sim`` renders the world's truth (it subscribes to
      ``truth_karel`` and ``truth_humanoid`` on this node), ``hardware`` reads
      an OpenCV source and reopens a lost one every ``reconnect_s``.
"""

from __future__ import annotations

from services.camera.config import CameraConfig
from shared import topics
from shared.images import image_body
from shared.messages import Image
from shared.node import Node


class CameraNode(Node):
    def __init__(self, cfg: CameraConfig, open_backend):
        """``open_backend(node)`` opens the camera; a sim backend declares its inputs on the node."""
        super().__init__("camera")
        self.cfg = cfg
        self.images = self.publisher(topics.IMAGE)
        self.cam = open_backend(self)
        self._last_stamp = -1
        self.every(1.0 / cfg.rate_hz, self.grab)

    def grab(self, now_ns: int) -> None:
        frame = self.cam.grab(now_ns)
        if frame is not None and frame[0] > self._last_stamp:
            self._last_stamp = frame[0]
            body = frame[1] if isinstance(frame[1], dict) else image_body(frame[1], self.cfg.encoding,
                                                                          self.cfg.jpeg_quality)
            self.images.put(Image(stamp_ns=frame[0], **body))
            self.count("frames")

    def health(self) -> dict:
        status = getattr(self.cam, "status", None)          # the backend's own fields, as the wheels node does
        return status() if callable(status) else {}

    def stop(self) -> None:
        self.cam.close()
