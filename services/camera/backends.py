"""Camera backends. Each offers ``grab(now_ns) -> (stamp_ns, image) | None`` and ``close()``.

* :class:`SimCamera` renders the world's truth through the run's *true*
  camera (``services.world.truth``: mount, lens, latency, exposure, image
  formation), as it was when the frame was exposed.
* :class:`CvCamera` reads any source OpenCV opens (a V4L2 index, a file, a
  stream URL) at the configured size (a frame of another size is resized;
  ``frame_size`` is the size the source delivered, which ``tandem doctor``
  checks), reopens a lost source after ``reconnect_s`` and raises :class:`CameraError` naming the source when it
  cannot open at all.

Both stamp a frame the same way: host receive time − ``latency_offset_ms``
(the driver's assumed exposure-to-delivery latency; 0 by default).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable

import cv2
import numpy as np

from services.camera.config import CameraConfig
from services.camera.exposure import Exposure, TruthHistory
from services.world.lens import TrueCamera
from services.world.truth import CameraTruth, Realized
from shared import topics
from shared.arena import Arena
from shared.errors import TandemError
from shared.messages import Truth
from shared.models import Models
from shared.node import Node

log = logging.getLogger("camera")


class CameraError(TandemError):
    """A camera source that cannot be opened."""


class SimCamera:
    """The simulated webcam: the world's truth through the run's true camera, stamped like hardware.

    Every truth message is kept (:class:`~services.camera.exposure.TruthHistory`),
    so a frame shows the scene as it was when it was exposed. The frame
    arrives at the newest truth instant t (the simulated world's clock; with
    the world at 100 Hz it trails the host clock by at most a step); its first
    row started exposing at t − L, L = the run's latency
    (``realized.camera_latency_ms``) + N(0, ``latency_jitter_ms``), ≥ 0. A
    fraction ``drop_fraction`` of frames is lost. The frame is stamped as
    :class:`CvCamera` stamps: arrival − ``cfg.latency_offset_ms`` (the
    driver's assumed latency). The ideal profile (no latency, no exposure, no
    drops, offset 0) stamps each frame with the truth instant it shows.
    """

    def __init__(self, node: Node | None, models: Models, arena: Arena, cfg: CameraConfig, seed: int,
                 realized: Realized | None = None):
        self.models, self.cfg = models, cfg
        self.realized = realized
        self.obstacles = [(o.x0, o.x1, o.y0, o.y1, arena.obstacle_height_m) for o in arena.obstacles]
        self.rng = np.random.default_rng(seed)
        camera = realized.camera if realized is not None else TrueCamera.like(models.camera)
        self.truth: CameraTruth = realized.truth.camera if realized is not None else CameraTruth()
        self.latency_ms = realized.camera_latency_ms if realized is not None else 0.0
        self.exposure = Exposure(models, camera, self.truth, realized.seed if realized is not None else seed,
                                 self.obstacles, samples=cfg.exposure_samples,
                                 supersample=cfg.supersample if self._instant() else cfg.exposure_supersample)
        t = self.truth
        keep_s = 1.0 + (self.latency_ms + 5 * t.latency_jitter_ms + t.exposure_ms + t.readout_ms) * 1e-3
        self.history = TruthHistory(keep_s)
        self.dropped = 0
        if node is not None:         # the world's truth, as it is published
            node.subscribe(topics.TRUTH_KAREL, lambda m: self.take(karel=[m]))
            node.subscribe(topics.TRUTH_HUMANOID, lambda m: self.take(humanoid=[m]))

    def _instant(self) -> bool:
        return self.truth.exposure_ms <= 0 and self.truth.readout_ms <= 0

    def take(self, karel: Iterable[Truth] = (), humanoid: Iterable[Truth] = ()) -> None:
        """Add truth messages (the humanoid's may carry ``sway_m`` and ``roll_rad``) to the history."""
        for m in karel:
            self.history.add_karel(m.stamp_ns, m.pose)
        for m in humanoid:
            self.history.add_humanoid(m.stamp_ns, m.pose, m.sway_m or 0.0, m.roll_rad or 0.0)

    def grab(self, now_ns: int) -> tuple[int, np.ndarray] | None:
        arrival = self.history.newest_ns()
        if arrival is None:
            return None
        arrival = min(arrival, now_ns)
        t = self.truth
        if t.drop_fraction > 0 and self.rng.random() < t.drop_fraction:
            self.dropped += 1
            return None
        latency = self.latency_ms + (self.rng.normal(0.0, t.latency_jitter_ms) if t.latency_jitter_ms > 0 else 0.0)
        t0 = arrival - int(round(max(0.0, latency) * 1e6))
        img = self.exposure.frame(self.history.at, t0, self.rng)
        return arrival - int(round(self.cfg.latency_offset_ms * 1e6)), img

    def status(self) -> dict:
        """Health fields: frames lost, renders served from Karel's standing view."""
        return {"dropped": self.dropped, "standing_view_hits": self.exposure.standing.hits}

    def close(self) -> None:
        pass


def _source(text: str) -> int | str:
    return int(text) if text.isdigit() else text


class CvCamera:
    def __init__(self, cfg: CameraConfig, models: Models):
        self.cfg, self.size = cfg, (models.camera.width_px, models.camera.height_px)
        self.frame_size: tuple[int, int] | None = None    # (width, height) of the last frame as the source gave it
        self.reconnects = 0
        self._lost_at: float | None = None
        self.cap = self._open()
        if self.cap is None:
            raise CameraError(f"cannot open camera source {cfg.source!r} (a V4L2 index, a file or a stream URL)")

    def _open(self) -> cv2.VideoCapture | None:
        cap = cv2.VideoCapture(_source(self.cfg.source))
        if not cap.isOpened():
            cap.release()
            return None
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
        cap.set(cv2.CAP_PROP_FPS, self.cfg.rate_hz)
        return cap

    def grab(self, now_ns: int) -> tuple[int, np.ndarray] | None:
        if self.cap is None:
            if self._lost_at is not None and time.monotonic() - self._lost_at < self.cfg.reconnect_s:
                return None
            self.cap = self._open()
            if self.cap is None:
                self._lost_at = time.monotonic()
                return None
            self.reconnects += 1
            log.info("camera source %r reopened (%d reconnects)", self.cfg.source, self.reconnects)
        ok, frame = self.cap.read()
        stamp = time.time_ns() - int(round(self.cfg.latency_offset_ms * 1e6))
        if not ok or frame is None:
            log.warning("camera source %r lost; reopening in %.1f s", self.cfg.source, self.cfg.reconnect_s)
            self.cap.release()
            self.cap, self._lost_at = None, time.monotonic()
            return None
        self.frame_size = (frame.shape[1], frame.shape[0])
        if self.frame_size != self.size:
            frame = cv2.resize(frame, self.size, interpolation=cv2.INTER_AREA)
        if self.cfg.encoding != "bgr8" and frame.ndim == 3:      # grey unless colour is asked for
            frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        return stamp, frame

    def status(self) -> dict:
        return {"reconnects": self.reconnects}

    def close(self) -> None:
        if self.cap is not None:
            self.cap.release()
