"""The vision node: every camera frame → the floor lines and the marker, stamped with the frame's stamp.

In:   ``image`` (karel.image), a short queue (``queue_frames``): when vision
      falls behind, the oldest frames are dropped (counted by the runner).
Out:  ``marker`` (found or not; the five points and the features h_I, u_I,
      l1, l2), published as soon as it is found (searched first in a window
      round the last frame's marker, undistorting only that window; the
      whole frame when it is not there: ``window_hits``/``window_misses``), then ``lines`` (floor lines
      (ρ, α) in Karel's frame, their image segments and covariances), one each
      per frame. On the simulation clock each of the two takes a modelled time (``sim_marker_ms``,
      ``sim_lines_ms``) and runs beside the other processes' rounds (``Node.work``).
Bad:  an image that does not decode, or not of the camera model's size (checked on its header before
      its pixels are decoded: a compressed frame cannot unpack into more), is counted (``bad_images``)
      and skipped. More lines than a lines message carries (``MAX_LINES``): the first ones go, the rest
      are counted (``lines_cut``).
"""

from __future__ import annotations

import logging

import numpy as np

from services.vision.config import VisionConfig
from services.vision.pipeline import find_lines, find_marker, find_marker_near, search_window, undistort
from services.vision.subpixel import as_gray
from shared import topics
from shared.images import decode_image
from shared.messages import MAX_LINES, Image, Lines, Marker
from shared.models import Models
from shared.node import Node

log = logging.getLogger("vision")


class VisionNode(Node):
    def __init__(self, cfg: VisionConfig, models: Models):
        super().__init__("vision")
        self.cfg, self.models = cfg, models
        self.lines = self.publisher(topics.LINES)
        self.marker = self.publisher(topics.MARKER)
        self.subscribe(topics.IMAGE, self.on_image, depth=cfg.queue_frames)
        self._window: tuple[int, int, int, int] | None = None    # where to look for the marker first

    def on_image(self, msg: Image) -> None:
        window = self._window
        self.work(lambda: self._marker_of(msg, window), self._found_marker, self.cfg.sim_marker_ms * 1e-3)

    def _marker_of(self, msg: Image, window):
        """(msg, grey frame, undistorted frame or None, marker or None, where it was looked for), or the
        reason the image is bad (a str). Pure: runs off the handlers on the simulation clock."""
        cam = self.models.camera
        try:
            if (msg.width, msg.height) != (cam.width_px, cam.height_px):
                raise ValueError(f"a {msg.width}x{msg.height} image, the camera model is "
                                 f"{cam.width_px}x{cam.height_px}")
            gray = as_gray(decode_image(msg))
            if gray.shape != (cam.height_px, cam.width_px):      # the calibration is of one image size
                raise ValueError(f"a {gray.shape[1]}x{gray.shape[0]} image, the camera model is "
                                 f"{cam.width_px}x{cam.height_px}")
        except ValueError as exc:
            return str(exc)
        marker = full = None
        if window is not None:               # first where the last frame had it: about a tenth of the pixels
            marker = find_marker_near(gray, self.models, window)
        if marker is None:
            full = undistort(gray, cam)
            marker = find_marker(full, self.models)
        return msg, gray, full, marker, window

    def _found_marker(self, found) -> None:
        if isinstance(found, str):
            self.count("bad_images")
            log.warning("skipping an image: %s", found)
            return
        msg, gray, full, marker, window = found
        if window is not None:
            self.count("window_hits" if full is None else "window_misses")
        self._window = None if marker is None else search_window(marker, gray.shape)
        self.marker.put(marker_msg(msg.stamp_ns, marker))     # first: the humanoid's pose does not wait for lines
        self.work(lambda: self._lines_of(gray, full, marker), lambda lines: self._found_lines(msg, lines),
                  self.cfg.sim_lines_ms * 1e-3)

    def _lines_of(self, gray, full, marker) -> list:
        full = undistort(gray, self.models.camera) if full is None else full
        lines, _ = find_lines(full, self.models, marker, max_range_m=self.cfg.max_range_m)
        return lines

    def _found_lines(self, msg: Image, lines: list) -> None:
        if len(lines) > MAX_LINES:
            self.count("lines_cut", len(lines) - MAX_LINES)
            lines = lines[:MAX_LINES]
        self.lines.put(lines_msg(msg.stamp_ns, lines))
        self.count("frames")


def marker_msg(stamp_ns: int, det) -> Marker:
    if det is None:
        return Marker(stamp_ns=stamp_ns, found=False, points=np.zeros((0, 2)), features=np.zeros(0))
    f = det.features
    return Marker(stamp_ns=stamp_ns, found=True, points=det.points(), features=np.array([f.h_I, f.u_I, f.l1, f.l2]))


def lines_msg(stamp_ns: int, lines) -> Lines:
    return Lines(stamp_ns=stamp_ns, lines=np.array([ln.rho_alpha for ln in lines]).reshape(-1, 2),
                 segments=np.array([ln.segment_px for ln in lines]).reshape(-1, 4),
                 covs=np.array([ln.cov for ln in lines]).reshape(-1, 2, 2))
