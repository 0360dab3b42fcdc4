"""Config of the camera driver (``[services.camera]``).

The optics the system *assumes* are ``[model.camera]``; the simulated
camera's true optics, timing and image formation (noise, blur, latency...)
are the world's (``[world.camera]``, ``services/world/truth.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

from shared.config import NonNegative, Positive, PositiveInt, Range
from shared.playback import ReplaySettings


@dataclass(frozen=True)
class CameraConfig:
    backend: Literal["sim", "hardware", "replay"] = "sim"
    rate_hz: Positive = 15.0
    latency_offset_ms: Annotated[float, Range(ge=0, lt=2000)] = 0.0   # ms subtracted from the host receive time to stamp a frame (both backends):
    #                                  the driver's assumed exposure-to-delivery latency
    # sim backend
    supersample: PositiveInt = 3     # anti-aliasing factor of the renderer (a frame of one instant)
    exposure_samples: PositiveInt = 3    # render instants per frame when the true camera has exposure or readout time
    exposure_supersample: PositiveInt = 2    # anti-aliasing factor of each of those renders (2 is ~3x faster than 3)
    map_file: str = ""               # obstacles to render ("" = none)
    # hardware backend: anything cv2.VideoCapture opens
    source: str = "0"                # V4L2 index ("0"), a file path, or a stream URL
    loop_file: bool = False          # replay a video file from the start when it ends
    reconnect_s: NonNegative = 1.0   # wait before reopening a lost source
    # what travels on the bus (both backends): "jpeg" as a USB webcam's MJPEG mode delivers it (the
    # recording keeps these bytes as they are, so a replay is bit for bit), or raw "mono8" / "bgr8"
    encoding: Literal["mono8", "bgr8", "jpeg"] = "jpeg"
    jpeg_quality: Annotated[int, Range(ge=1, le=100)] = 85   # 640x480 grey: ~45 KB a frame, 0.7 MB/s at 15 Hz
    # replay backend: a recording's frames, as recorded, at the recorded pace, re-stamped (shared/playback.py)
    replay: ReplaySettings = field(default_factory=ReplaySettings)

    def validate(self) -> None:
        self.replay.require(self.backend)


CONFIG = CameraConfig
