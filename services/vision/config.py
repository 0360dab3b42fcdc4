"""Config of the vision process (``[services.vision]``); the optics are ``[model.camera]``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from shared.config import PositiveInt, Range


@dataclass(frozen=True)
class VisionConfig:
    queue_frames: PositiveInt = 4    # frames waiting beyond this are dropped (oldest first), counted
    max_range_m: Annotated[float, Range(gt=0.3)] = 2.0    # floor lines are searched this far ahead (near floor only)


CONFIG = VisionConfig
