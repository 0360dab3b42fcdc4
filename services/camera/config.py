"""Config of the camera driver (``[services.camera]``).

The optics the system *assumes* are ``[model.camera]``; the simulated
camera's true optics, timing and image formation (noise, blur, latency...)
are the world's (``[world.camera]``, ``services/world/truth.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class CameraConfig:
    backend: Literal["sim", "hardware"] = "sim"
    rate_hz: float = 15.0
    latency_offset_ms: float = 0.0   # ms subtracted from the host receive time to stamp a frame (both backends):
    #                                  the driver's assumed exposure-to-delivery latency
    # sim backend
    supersample: int = 3             # anti-aliasing factor of the renderer (a frame of one instant)
    exposure_samples: int = 3        # render instants per frame when the true camera has exposure or readout time
    exposure_supersample: int = 2    # anti-aliasing factor of each of those renders (2 is ~3x faster than 3)
    map_file: str = ""               # obstacles to render ("" = none)
    # hardware backend: anything cv2.VideoCapture opens
    source: str = "0"                # V4L2 index ("0"), a file path, or a stream URL
    loop_file: bool = False          # replay a video file from the start when it ends
    reconnect_s: float = 1.0         # wait before reopening a lost source
    encoding: Literal["mono8", "bgr8", "jpeg"] = "mono8"

    def validate(self) -> None:
        if (self.rate_hz <= 0 or self.reconnect_s < 0 or self.supersample < 1 or self.exposure_samples < 1
                or self.exposure_supersample < 1 or not 0 <= self.latency_offset_ms < 2000):
            raise ValueError("rate_hz > 0, reconnect_s >= 0, supersample, exposure_samples and exposure_supersample "
                             ">= 1, 0 <= latency_offset_ms < 2000")


CONFIG = CameraConfig
