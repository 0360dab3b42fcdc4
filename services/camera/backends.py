"""Camera backends. Each offers ``grab(now_ns) -> (stamp_ns, image) | None`` and ``close()``; the image is
an array, or its karel.image body already encoded as the node's ``encoding`` says (the sim camera encodes
on its render thread).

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
from concurrent.futures import Future, ThreadPoolExecutor

import cv2
import numpy as np

from services.camera.config import CameraConfig
from services.camera.exposure import Exposure, TruthHistory
from services.world.lens import TrueCamera
from services.world.truth import CameraTruth, Realized
from shared import topics
from shared.arena import Arena
from shared.errors import TandemError
from shared.images import image_body
from shared.messages import Truth
from shared.models import Models
from shared.node import Node

log = logging.getLogger("camera")


class CameraError(TandemError):
    """A camera source that cannot be opened."""


class SimCamera:
    """The simulated webcam: the world's truth through the run's true camera, stamped like hardware.

    Every truth message is kept (:class:`~services.camera.exposure.TruthHistory`),
    so a frame shows the scene as it was when it was exposed. A frame is read
    at each grab t; its first row started exposing at t0 = a − L, a its
    arrival, L = the run's latency (``realized.camera_latency_ms``) +
    N(0, ``latency_jitter_ms``), ≥ 0, and its last row ended at t0 + S (S the
    exposure and readout span). It arrives at a = t, or, when the truth the
    camera has been sent does not reach t − L + S yet (the world's newest
    instant N trails t by up to a truth period), as late as it does:
    a = min(t, N + L − S). A fraction ``drop_fraction`` of frames is lost.
    The frame is stamped as :class:`CvCamera` stamps: a −
    ``cfg.latency_offset_ms`` (the driver's assumed latency). The ideal
    profile (no latency, no exposure, no drops, offset 0) stamps each frame
    with the truth instant it shows.

    **Rendered ahead.** The next frame's drop and latency are drawn when a
    frame is read. As soon as the truth covers the next frame's exposure
    (usually ~45 ms before it is due, the latency being longer than the
    exposure), its scene is taken from the history and rendered on the
    camera's render thread (OpenCV's calls let go of the GIL); the grab that
    reads it waits for it. The frame is the same as one rendered at the grab (a pure
    function of the scene and the pixel noise's generator, which the frames
    use one after another), but on the simulation clock the rendering
    overlaps the rounds of the other processes (docs/clock.md §2).
    """

    def __init__(self, node: Node | None, models: Models, arena: Arena, cfg: CameraConfig, seed: int,
                 realized: Realized | None = None):
        self.models, self.cfg = models, cfg
        self.realized = realized
        self.obstacles = [(o.x0, o.x1, o.y0, o.y1, arena.obstacle_height_m) for o in arena.obstacles]
        draws, noise = np.random.SeedSequence(seed).spawn(2)
        self.rng = np.random.default_rng(draws)        # which frames are lost, their latency
        camera = realized.camera if realized is not None else TrueCamera.like(models.camera)
        self.truth: CameraTruth = realized.truth.camera if realized is not None else CameraTruth()
        self.latency_ms = realized.camera_latency_ms if realized is not None else 0.0
        self.exposure = Exposure(models, camera, self.truth, realized.seed if realized is not None else seed,
                                 self.obstacles, samples=cfg.exposure_samples,
                                 supersample=cfg.supersample if self._instant() else cfg.exposure_supersample)
        # one Exposure: this thread reads its timing (scene, span), the render thread renders with it
        self._renderer = FrameRenderer(self.exposure, noise, (cfg.encoding, cfg.jpeg_quality))
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="camera-render")
        t = self.truth
        keep_s = 1.0 + (self.latency_ms + 5 * t.latency_jitter_ms + t.exposure_ms + t.readout_ms) * 1e-3
        self.history = TruthHistory(keep_s)
        self.dropped = 0
        self.period_ns = int(1e9 / cfg.rate_hz)        # the grab timer's period (shared.node.Node.every)
        self._next = self._draw()        # the next frame's (lost, latency ms)
        self._due: int | None = None     # when the next frame is read (None before the first grab)
        self._job: tuple[int, Future] | None = None   # the next frame (arrival, its render), rendering ahead
        self._hits = 0                   # the standing view's hits, as of the last frame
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
        self._ahead()

    def _draw(self) -> tuple[bool, float]:
        """A frame's draws: whether it is lost, and its latency (ms, ≥ 0)."""
        t = self.truth
        if t.drop_fraction > 0 and self.rng.random() < t.drop_fraction:
            return True, 0.0
        jitter = self.rng.normal(0.0, t.latency_jitter_ms) if t.latency_jitter_ms > 0 else 0.0
        return False, max(0.0, self.latency_ms + jitter)

    def _arrival(self, read_ns: int) -> tuple[int, int] | None:
        """(arrival, t0) of the next frame if it were read at ``read_ns`` with the truth had so far."""
        newest = self.history.newest_ns()
        if newest is None:
            return None
        latency_ns = int(round(self._next[1] * 1e6))
        arrival = min(read_ns, newest + latency_ns - self.exposure.span_ns)
        return arrival, arrival - latency_ns

    def _ahead(self) -> None:
        """Start rendering the next frame once the truth reaches its last row's exposure (its arrival is
        then the grab's instant, whatever truth comes later)."""
        if self._job is not None or self._due is None or self._next[0]:
            return
        times = self._arrival(self._due)
        if times is None or times[0] < self._due:
            return
        self._job = times[0], self._render(times[1])

    def _render(self, t0_ns: int) -> Future:
        return self._worker.submit(self._renderer.render, self.exposure.scene(self.history.at, t0_ns), t0_ns)

    def grab(self, now_ns: int) -> tuple[int, dict] | None:
        """(stamp, the frame's karel.image body), or None: no frame (lost, or no truth yet)."""
        job, self._job = self._job, None
        self._due = now_ns + self.period_ns
        lost, _ = self._next
        if job is not None and abs(job[0] - now_ns) > self.period_ns // 2:   # not this grab's: rendered anew
            job[1].result()
            job = None
        if job is None and not lost:
            times = self._arrival(now_ns)
            if times is None:
                return None                      # no truth yet: the draws wait for the first frame
            job = times[0], self._render(times[1])
        frame = None
        if job is not None:           # on the wall clock the timer's jitter moves the arrival, not the scene
            img, self._hits = job[1].result()
            frame = min(job[0], now_ns) - int(round(self.cfg.latency_offset_ms * 1e6)), img
        self.dropped += lost
        self._next = self._draw()
        self._ahead()
        return frame

    def status(self) -> dict:
        """Health fields: frames lost, renders served from Karel's standing view."""
        return {"dropped": self.dropped, "standing_view_hits": self._hits}

    def close(self) -> None:
        self._worker.shutdown(wait=True)


class FrameRenderer:
    """The camera's frames, on its render thread: an
    :class:`~services.camera.exposure.Exposure`, the pixel noise's generator, and the encoding of the
    frames on the bus (JPEG as a webcam's MJPEG mode sends them, by default)."""

    def __init__(self, exposure: Exposure, noise: np.random.SeedSequence, encoding: tuple[str, int]):
        self.exposure = exposure
        self.rng = np.random.default_rng(noise)
        self.encoding = encoding

    def render(self, scene: list, t0_ns: int) -> tuple[dict, int]:
        """The frame's karel.image body and the standing view's hits so far."""
        return image_body(self.exposure.render(scene, t0_ns, self.rng), *self.encoding), self.exposure.standing.hits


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
