"""Camera backends. Each offers ``grab(now_ns) -> (stamp_ns, image) | None`` and ``close()``.

* :class:`SimCamera` renders the world's truth through the camera model; the
  frame is stamped with the truth instant it shows.
* :class:`CvCamera` reads any source OpenCV opens (a V4L2 index, a file, a
  stream URL) at the configured size, reopens a lost source after
  ``reconnect_s`` and raises :class:`CameraError` naming the source when it
  cannot open at all.
"""

from __future__ import annotations

import logging
import time

import cv2
import numpy as np

from services.camera.config import CameraConfig
from services.camera.render import render
from shared.arena import Arena
from shared.bus import Bus
from shared.errors import TandemError
from shared.models import Models

log = logging.getLogger("camera")


class CameraError(TandemError):
    """A camera source that cannot be opened."""


class SimCamera:
    def __init__(self, bus: Bus, models: Models, arena: Arena, cfg: CameraConfig, seed: int):
        self.models, self.cfg = models, cfg
        self.obstacles = [(o.x0, o.x1, o.y0, o.y1, arena.obstacle_height_m) for o in arena.obstacles]
        self.rng = np.random.default_rng(seed)
        self._karel = bus.subscribe(bus.keys.truth_karel, "sim.truth", latest=True)
        self._humanoid = bus.subscribe(bus.keys.truth_humanoid, "sim.truth", latest=True)
        self._last_humanoid = None

    def grab(self, now_ns: int) -> tuple[int, np.ndarray] | None:
        karel = self._karel.latest()
        humanoid = self._humanoid.latest()
        if humanoid is not None:
            self._last_humanoid = humanoid
        if karel is None:
            return None
        hpose = self._last_humanoid["pose"] if self._last_humanoid is not None else None
        img = render(karel["pose"], hpose, self.obstacles, self.models, rng=self.rng,
                     noise_std=self.cfg.noise_std, blur_px=self.cfg.blur_px, supersample=self.cfg.supersample)
        return karel.stamp_ns, img

    def close(self) -> None:
        pass


def _source(text: str) -> int | str:
    return int(text) if text.isdigit() else text


class CvCamera:
    def __init__(self, cfg: CameraConfig, models: Models):
        self.cfg, self.size = cfg, (models.camera.width_px, models.camera.height_px)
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
        stamp = time.time_ns()
        if not ok or frame is None:
            log.warning("camera source %r lost; reopening in %.1f s", self.cfg.source, self.cfg.reconnect_s)
            self.cap.release()
            self.cap, self._lost_at = None, time.monotonic()
            return None
        if (frame.shape[1], frame.shape[0]) != self.size:
            frame = cv2.resize(frame, self.size, interpolation=cv2.INTER_AREA)
        if self.cfg.encoding == "mono8" and frame.ndim == 3:
            frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        return stamp, frame

    def close(self) -> None:
        if self.cap is not None:
            self.cap.release()


def image_body(img: np.ndarray, encoding: str) -> dict:
    """The karel.image body of a frame: raw pixels, or JPEG bytes."""
    if encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        data = buf.tobytes()
    else:
        encoding = "mono8" if img.ndim == 2 else "bgr8"
        data = np.ascontiguousarray(img).tobytes()
    return {"encoding": encoding, "width": int(img.shape[1]), "height": int(img.shape[0]), "data": data}


def decode_image(body: dict) -> np.ndarray:
    """Pixels of a karel.image body (grey or BGR)."""
    enc = body["encoding"]
    if enc in ("jpeg", "png"):
        img = cv2.imdecode(np.frombuffer(body["data"], np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError("image bytes do not decode")
        return img
    channels = 3 if enc == "bgr8" else 1
    arr = np.frombuffer(body["data"], np.uint8)
    if arr.size != body["width"] * body["height"] * channels:
        raise ValueError("image size does not match its header")
    shape = (body["height"], body["width"]) if channels == 1 else (body["height"], body["width"], 3)
    return arr.reshape(shape)
