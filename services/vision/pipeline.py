"""One frame through both detectors, in the order the vision service runs them.

The marker is found first; the image box of the humanoid behind it is then
masked out of the floor-line search (the line detector rejects the rhombus
and the body on its own, the mask only saves time and removes any doubt).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.vision.lines import FloorLine, detect_floor_lines
from services.vision.marker import MarkerDetection, detect_marker, exclusion_box
from services.vision.subpixel import as_gray
from shared.models import Models


@dataclass(frozen=True)
class FrameResult:
    """What one frame gives: floor lines in Karel's frame, the marker (or None), the mask used."""
    lines: list[FloorLine]
    marker: MarkerDetection | None
    exclude: list[tuple[int, int, int, int]]


def process_frame(image: np.ndarray, models: Models, *, max_range_m: float = 2.0) -> FrameResult:
    """Detect the marker and the floor lines in a grey or BGR frame (pure; see the two detectors)."""
    gray = as_gray(image)
    marker = detect_marker(gray, models.camera, models.marker)
    exclude = [] if marker is None else [exclusion_box(marker, models.camera, models.marker, models.humanoid)]
    lines = detect_floor_lines(gray, models.camera, line_width_m=models.floor.line_width_m,
                               max_range_m=max_range_m, exclude=exclude)
    return FrameResult(lines=lines, marker=marker, exclude=exclude)
