"""Config of the recorder (``[services.recorder]``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from shared.config import Positive, PositiveInt, Range


@dataclass(frozen=True)
class RecorderConfig:
    rrd_name: str = "run.rrd"
    bus_log_name: str = "bus.mcap"
    jpeg_quality: Annotated[int, Range(ge=1, le=100)] = 50
    image_hz: Positive = 1.5         # camera frames drawn in Rerun at most this often, with their detections
                                     # (the bus log keeps every frame)
    flush_s: Positive = 5.0          # Rerun chunks gather this long (bigger chunks, smaller files)
    pose_hz: Positive = 5.0          # poses drawn at most this often per entity (the bus log keeps all)
    map_file: str = ""               # arena drawn in the map view ("" = floor area)
    depth: PositiveInt = 20000       # inbox bound; overflow is counted


CONFIG = RecorderConfig
