"""One frame through both detectors, in the order the vision service runs them.

The marker is found first; the image box of the humanoid behind it is then
masked out of the floor-line search (the line detector rejects the rhombus
and the body on its own, the mask only saves time and removes any doubt).

Lens. Both detectors assume an ideal pinhole (``CameraModel``'s K). When the
calibration has distortion coefficients (k1, k2, p1, p2, k3 ≠ 0), the frame is
first resampled into that ideal pinhole with the same K (OpenCV's
``initUndistortRectifyMap``, built once per camera and cached; ``remap``
bilinear, fixed-point maps): each output pixel u takes the grey value at
distort(u). Lines are then straight and the §6 features are those of the
pinhole model. Without coefficients the frame is used as it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from services.vision.lines import FloorLine, detect_floor_lines
from services.vision.marker import MarkerDetection, detect_marker, exclusion_box
from services.vision.subpixel import as_gray
from shared.models import CameraModel, Models


@dataclass(frozen=True)
class FrameResult:
    """What one frame gives: floor lines in Karel's frame, the marker (or None), the mask used."""
    lines: list[FloorLine]
    marker: MarkerDetection | None
    exclude: list[tuple[int, int, int, int]]


def find_marker(gray: np.ndarray, models: Models) -> MarkerDetection | None:
    """The marker in an undistorted grey frame (:func:`undistort`), or None."""
    return detect_marker(gray, models.camera, models.marker)


def find_marker_near(raw: np.ndarray, models: Models, box: tuple[int, int, int, int]) -> MarkerDetection | None:
    """The marker searched only inside ``box`` (u0, v0, u1, v1) of the ideal-pinhole frame, from the frame as
    it came (grey, distorted): only the box is undistorted (exactly :func:`undistort`'s pixels there)."""
    return detect_marker(undistort(raw, models.camera, box), models.camera, models.marker, origin=box[:2],
                         frame_shape=raw.shape[:2])


def search_window(det: MarkerDetection, shape: tuple[int, int], grow: float = 0.5, pad_px: int = 24
                  ) -> tuple[int, int, int, int] | None:
    """Where to look for the marker first in the next frame: its vertices' box grown by ``grow`` of its size
    and ``pad_px`` on every side (a frame at 15 Hz moves it ~20 px while Karel turns at 0.5 rad/s), within
    the frame of ``shape`` (rows, cols); None when that is most of the frame anyway."""
    pts = det.points()
    (umin, vmin), (umax, vmax) = pts.min(axis=0), pts.max(axis=0)
    gu, gv = grow * (umax - umin) + pad_px, grow * (vmax - vmin) + pad_px
    rows, cols = shape
    box = (max(0, int(umin - gu)), max(0, int(vmin - gv)), min(cols, int(math.ceil(umax + gu))),
           min(rows, int(math.ceil(vmax + gv))))
    return None if (box[2] - box[0]) * (box[3] - box[1]) > 0.5 * rows * cols else box


def find_lines(gray: np.ndarray, models: Models, marker: MarkerDetection | None, *, max_range_m: float = 2.0
               ) -> tuple[list[FloorLine], list[tuple[int, int, int, int]]]:
    """The floor lines of an undistorted grey frame, the humanoid behind ``marker`` masked; (lines, mask)."""
    exclude = [] if marker is None else [exclusion_box(marker, models.camera, models.marker, models.humanoid)]
    lines = detect_floor_lines(gray, models.camera, line_width_m=models.floor.line_width_m,
                               max_range_m=max_range_m, exclude=exclude)
    return lines, exclude


def process_frame(image: np.ndarray, models: Models, *, max_range_m: float = 2.0) -> FrameResult:
    """Detect the marker and the floor lines in a grey or BGR frame (pure; see the two detectors).

    The frame is undistorted first when the camera has distortion coefficients;
    every pixel in the result (line segments, marker points) is an ideal
    (undistorted) pixel of ``models.camera``. (The vision node runs the same
    steps, publishing the marker before it searches for the lines.)
    """
    gray = undistort(as_gray(image), models.camera)
    marker = find_marker(gray, models)
    lines, exclude = find_lines(gray, models, marker, max_range_m=max_range_m)
    return FrameResult(lines=lines, marker=marker, exclude=exclude)


@lru_cache(maxsize=4)
def _undistort_maps(camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Fixed-point remap tables from the ideal pinhole (same K) to the distorted frame."""
    K = camera.K
    return cv2.initUndistortRectifyMap(K, camera.distortion, None, K, (camera.width_px, camera.height_px),
                                       cv2.CV_16SC2)


def undistort(gray: np.ndarray, camera: CameraModel, box: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """The frame as the ideal pinhole K of ``camera`` would see it; unchanged without distortion. ``box``
    (u0, v0, u1, v1): only that part of the ideal frame (the same pixels as the whole one's there)."""
    u0, v0, u1, v1 = box or (0, 0, camera.width_px, camera.height_px)
    if not camera.has_distortion:
        return gray if box is None else gray[v0:v1, u0:u1]
    if gray.shape != (camera.height_px, camera.width_px):
        raise ValueError(f"frame {gray.shape[::-1]} does not match the camera's {camera.width_px}x{camera.height_px}")
    m1, m2 = _undistort_maps(camera)
    return cv2.remap(gray, m1[v0:v1, u0:u1], m2[v0:v1, u0:u1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
