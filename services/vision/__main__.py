"""Wiring of the vision process.

Keys in:  ``karel/camera/image``: every frame, in a short queue (``queue_frames``):
          when vision falls behind, the oldest frames are dropped and counted.
Keys out: ``karel/vision/lines`` (floor lines (ρ, α) in Karel's frame with their
          image segments and covariances) and ``humanoid/vision/marker`` (found
          or not; the five points and the features h_I, u_I, l1, l2), one each
          per processed frame, stamped with the image's stamp.
Failure:  an image that does not decode is counted and skipped; frames that
          arrive while one is processed are dropped (counted by the inbox).
"""

from __future__ import annotations

import logging

import numpy as np

from services.vision.config import VisionConfig
from services.vision.pipeline import process_frame
from services.vision.subpixel import as_gray
from shared.images import decode_image
from shared.runtime import Service, StatusPublisher, run

log = logging.getLogger("vision")


def main() -> None:
    svc = Service("vision", VisionConfig)
    cfg: VisionConfig = svc.config
    with svc.bus() as bus:
        images = bus.subscribe(bus.keys.image, "karel.image", depth=cfg.queue_frames)
        pub_lines = bus.publisher(bus.keys.lines, "karel.lines", "karel")
        pub_marker = bus.publisher(bus.keys.marker, "humanoid.marker", "camera")
        status = StatusPublisher(svc, bus)
        for _ in svc.loop(cfg.rate_hz):
            for msg in images.messages():
                try:
                    gray = as_gray(decode_image(msg.body))
                except ValueError as exc:
                    svc.count("bad_images")
                    log.warning("skipping an image: %s", exc)
                    continue
                found = process_frame(gray, svc.models, max_range_m=cfg.max_range_m)
                pub_marker.put(marker_body(found.marker), msg.stamp_ns)
                pub_lines.put(lines_body(found.lines), msg.stamp_ns)
                svc.count("frames")
            status.maybe_publish()


def marker_body(det) -> dict:
    if det is None:
        return {"found": False, "points": np.zeros((0, 2)), "features": np.zeros(0)}
    f = det.features
    return {"found": True, "points": det.points(), "features": np.array([f.h_I, f.u_I, f.l1, f.l2])}


def lines_body(lines) -> dict:
    return {"lines": np.array([ln.rho_alpha for ln in lines]).reshape(-1, 2),
            "segments": np.array([ln.segment_px for ln in lines]).reshape(-1, 4),
            "covs": np.array([ln.cov for ln in lines]).reshape(-1, 2, 2)}


if __name__ == "__main__":
    run(main)
