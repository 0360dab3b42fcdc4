"""Config of the recorder (``[services.recorder]``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RecorderConfig:
    rrd_name: str = "run.rrd"
    bus_log_name: str = "bus.mcap"
    jpeg_quality: int = 50
    image_every: int = 10            # log every n-th camera frame to Rerun, with its detections (the bus log keeps all)
    flush_s: float = 5.0             # Rerun chunks gather this long (bigger chunks, smaller files)
    pose_hz: float = 10.0            # poses drawn at most this often per entity (the bus log keeps all)
    map_file: str = ""               # arena drawn in the map view ("" = floor area)
    depth: int = 20000               # inbox bound; overflow is counted

    def validate(self) -> None:
        if not 1 <= self.jpeg_quality <= 100 or self.image_every < 1 or self.pose_hz <= 0 or self.flush_s <= 0:
            raise ValueError("jpeg_quality must be 1..100, image_every >= 1, pose_hz and flush_s > 0")


CONFIG = RecorderConfig
