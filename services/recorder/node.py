"""The recorder node: every message of the namespace into the bus log (MCAP) and the Rerun recording.

In:   everything under the namespace, undecoded (``**``): each payload goes
      into the bus log as it came (with its receive time and source stamp); a
      payload that does not decode is logged as "undecodable" (counted,
      ``undecodable``), so no recorded data is lost; the decodable ones are
      drawn in Rerun (a message stamped beyond the services' future window is kept, not drawn:
      ``future_not_drawn``; ``core.py``: every message unless ``pose_hz`` or
      ``image_hz`` decimates; a drawing error is counted, ``rerun_errors``,
      and the recording goes on). The payloads are handled in batches
      (``batch_s``, 0.1 s: one wake-up for many; each receive time is taken
      as the payload comes). Every ``flush_s`` (1 s) the gathered rows go to
      Rerun, and both files are written out up to then (everything received
      before), so a killed recorder loses at most that; a restarted one writes the next segment (bus-001.mcap,
      run-001.rrd: shared.buslog) and never overwrites. A raw camera
      frame goes into the bus log as sent, or PNG or JPEG (``bus_log_frames``).
Start: the subscription is live before Rerun is loaded and its recording opened
      (``open_rerun``, ~1 s): what arrives meanwhile waits in the queue, so a
      restarted recorder loses only what came while its process started.
Stop: the gathered rows are sent, the bus log is closed and the Rerun recording flushed.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

from services.recorder.config import RecorderConfig
from shared import buslog, codec
from shared.buslog import BusLogWriter
from shared.errors import DecodeError
from shared.images import decode_image, image_body
from shared.json_schema import UNDECODABLE
from shared.node import Node
from shared.runner import MAX_FUTURE_NS

log = logging.getLogger("recorder")


class RecorderNode(Node):
    def __init__(self, cfg: RecorderConfig, out: Path, open_rerun: Callable[[], tuple], segment: int = 0):
        """``open_rerun()``: the open Rerun recording and its :class:`~services.recorder.core.RerunLogger`,
        called at start; ``segment``: the bus log segment to write (a restarted recorder's next one,
        shared.buslog)."""
        super().__init__("recorder")
        self.out, self.frames, self._open_rerun = out, cfg.bus_log_frames, open_rerun
        self.rec = self.logger = None
        self.jpeg_quality = cfg.jpeg_quality
        self.buslog = BusLogWriter(buslog.segment(out, cfg.bus_log_name, segment))
        self.subscribe_raw("**", self.on_payload, depth=cfg.depth, batch_s=cfg.batch_s)
        self.every(cfg.flush_s, self.flush)

    def start(self) -> None:
        self.rec, self.logger = self._open_rerun()

    def flush(self, _now_ns: int = 0) -> None:
        """The gathered rows to Rerun and Rerun's batch to its file, the bus log's open chunk to its file."""
        self.buslog.flush()
        try:
            self.logger.flush()
            self.rec.flush(timeout_sec=0)      # started, not waited for
        except Exception:  # a drawing bug must not stop the recording
            self.count("rerun_errors")
            log.exception("could not send the gathered rows to Rerun")

    def on_payload(self, key: str, payload: bytes, recv_ns: int) -> None:
        try:
            msg = codec.decode(payload)                   # once: it is validated, kept and (mostly) drawn
        except DecodeError:
            self.count("undecodable")
            self.buslog.write(key, UNDECODABLE, payload, recv_ns, recv_ns)
            return
        if msg.schema == "karel.image" and self.frames != "as_sent" and msg["encoding"] in ("mono8", "bgr8"):
            payload = self._packed(msg, payload)
        self.buslog.write(key, msg.schema, payload, recv_ns, msg.stamp_ns)
        if msg.stamp_ns > recv_ns + MAX_FUTURE_NS:        # kept, not drawn (the services drop it too)
            self.count("future_not_drawn")
            return
        if not self.logger.wants(key, msg.stamp_ns):
            return
        try:
            self.logger.handle(key, msg)
        except Exception:  # a drawing bug must not stop the recording
            self.count("rerun_errors")
            log.exception("could not log %s to Rerun", key)

    def _packed(self, msg: codec.Message, payload: bytes) -> bytes:
        """A raw frame's payload with its pixels as PNG or JPEG (header kept); as sent if they do not decode."""
        try:
            body = image_body(decode_image(msg.body), self.frames, self.jpeg_quality)
        except ValueError:
            self.count("frames_kept_raw")
            return payload
        return codec.encode(msg.schema, body, msg.stamp_ns, msg.frame, msg.seq)

    def health(self) -> dict:
        return {"bus_log_messages": self.buslog.count, "rerun_logged": self.logger.logged if self.logger else 0,
                "images_not_drawn": self.logger.skipped_images if self.logger else 0}

    def stop(self) -> None:
        self.flush()
        self.buslog.close()
        self.rec.flush()
        self.rec.disconnect()
        log.info("closed %s (%d bus messages)", self.out, self.buslog.count)
