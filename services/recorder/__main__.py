"""Wiring of the recorder; see the package docstring for the contract."""

from __future__ import annotations

import datetime
import logging
from pathlib import Path

import rerun as rr

from services.recorder.blueprint import default_blueprint
from services.recorder.config import RecorderConfig
from services.recorder.core import RerunLogger
from shared import codec
from shared.buslog import BusLogWriter
from shared.errors import DecodeError
from shared.runtime import Service, StatusPublisher, run

log = logging.getLogger("recorder")


def main() -> None:
    svc = Service("recorder", RecorderConfig)
    cfg: RecorderConfig = svc.config
    run_cfg = svc.deployment.run
    out = svc.run_dir or Path(run_cfg.recordings_dir) / "adhoc"
    out.mkdir(parents=True, exist_ok=True)
    # big chunks: a live stream batched every 200 ms (the default) makes a file several times larger
    batching = rr.ChunkBatcherConfig(flush_tick=datetime.timedelta(seconds=cfg.flush_s),
                                     flush_num_bytes=16 * 1024 * 1024, flush_num_rows=1_000_000)
    rec = rr.RecordingStream("tandem", recording_id=run_cfg.run_id or None, batcher_config=batching)
    rec.save(out / cfg.rrd_name, default_blueprint=default_blueprint())
    buslog = BusLogWriter(out / cfg.bus_log_name)
    try:
        with svc.bus() as bus:
            logger = RerunLogger(rec, bus.keys, svc.models, svc.arena(cfg.map_file), cfg.jpeg_quality,
                                 cfg.image_every, cfg.pose_hz)
            inbox = bus.subscribe(bus.keys.everything, raw=True, depth=cfg.depth)
            status = StatusPublisher(svc, bus, lambda: {"bus_log_messages": buslog.count, "rerun_logged": logger.logged})
            while True:
                for key, payload, recv_ns in inbox.drain():
                    try:
                        msg = codec.decode(payload)
                    except DecodeError:
                        svc.count("undecodable")
                        buslog.write(key, "undecodable", payload, recv_ns, recv_ns)
                        continue
                    buslog.write(key, msg.schema, payload, recv_ns, msg.stamp_ns)
                    try:
                        logger.handle(key, msg)
                    except Exception:  # a drawing bug must not stop the recording
                        svc.count("rerun_errors")
                        log.exception("could not log %s to Rerun", key)
                status.maybe_publish()
                if svc.stop.is_set():
                    break
                inbox.wait(1.0 / cfg.rate_hz)
    finally:
        buslog.close()
        rec.flush()
        rec.disconnect()
        log.info("closed %s (%d bus messages)", out, buslog.count)


if __name__ == "__main__":
    run(main)
