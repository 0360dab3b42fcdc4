"""Config of the camera driver (``[services.camera]``); the optics are ``[model.camera]``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class CameraConfig:
    backend: Literal["sim", "hardware"] = "sim"
    rate_hz: float = 15.0
    # sim backend
    noise_std: float = 4.0           # grey levels (a webcam's sensor noise)
    blur_px: float = 0.8             # Gaussian lens blur, sigma in pixels
    supersample: int = 3             # anti-aliasing factor of the renderer
    map_file: str = ""               # obstacles to render ("" = none)
    # hardware backend: anything cv2.VideoCapture opens
    source: str = "0"                # V4L2 index ("0"), a file path, or a stream URL
    loop_file: bool = False          # replay a video file from the start when it ends
    reconnect_s: float = 1.0         # wait before reopening a lost source
    encoding: Literal["mono8", "bgr8", "jpeg"] = "mono8"

    def validate(self) -> None:
        if self.rate_hz <= 0 or self.reconnect_s < 0 or self.supersample < 1 or self.noise_std < 0 or self.blur_px < 0:
            raise ValueError("rate_hz > 0, reconnect_s >= 0, supersample >= 1, noise_std >= 0, blur_px >= 0")


CONFIG = CameraConfig
