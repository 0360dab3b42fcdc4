"""Config of the vision process (``[services.vision]``); the optics are ``[model.camera]``."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class VisionConfig:
    queue_frames: int = 4            # frames waiting beyond this are dropped (oldest first), counted
    max_range_m: float = 2.0         # floor lines are searched this far ahead (near floor only)

    def validate(self) -> None:
        if self.max_range_m <= 0.3 or self.queue_frames < 1:
            raise ValueError("max_range_m must be above 0.3 m and queue_frames at least 1")


CONFIG = VisionConfig
