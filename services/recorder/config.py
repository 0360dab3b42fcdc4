"""Config of the recorder (``[services.recorder]``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

from shared.config import NonNegative, Positive, PositiveInt, Range


@dataclass(frozen=True)
class RecorderConfig:
    rrd_name: str = "run.rrd"
    bus_log_name: str = "bus.mcap"
    # how bus.mcap keeps a RAW camera frame (mono8, bgr8): "as_sent", "png" (lossless, ~2/3 of the size: a
    # replay is still bit for bit) or "jpeg" (lossy, at jpeg_quality: a replay is not). A compressed frame
    # (the camera's default JPEG) is always kept as sent.
    bus_log_frames: Literal["as_sent", "png", "jpeg"] = "as_sent"
    jpeg_quality: Annotated[int, Range(ge=1, le=100)] = 50   # raw frames are drawn as JPEG (JPEG frames as they came)
    # decimation, opt-in (0 = every message; the bus log keeps every message whatever these are):
    image_hz: NonNegative = 0.0      # camera frames drawn at most this often, with their detections
    pose_hz: NonNegative = 0.0       # every other stream drawn at most this often per entity
    flush_s: Positive = 1.0          # everything gathered is written this often (poses, numbers and commands go to
                                     # Rerun as columns, the bus log's chunk is closed, Rerun's chunks are cut):
                                     # a killed recorder loses at most this much
    map_file: str = ""               # arena drawn in the map view ("" = floor area)
    depth: PositiveInt = 20000       # inbox bound; overflow is counted
    batch_s: NonNegative = 0.1       # the payloads are handled in batches this far apart (a wake-up per payload,
                                     # ~400 a second, cost the recorder ~5 % of a core); 0: each at once


CONFIG = RecorderConfig
