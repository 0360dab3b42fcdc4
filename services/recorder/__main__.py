"""The recorder process: the whole bus → :class:`~services.recorder.node.RecorderNode` → ``bus.mcap`` and ``run.rrd``."""

from __future__ import annotations

import datetime
from pathlib import Path

from services.recorder.config import RecorderConfig
from services.recorder.node import RecorderNode
from shared.buslog import next_segment_index, segment
from shared.keys import Keys
from shared.node import Node
from shared.runtime import Service
from shared.serving import run_service


def build(svc: Service) -> Node:
    """The service's node, from its settings (the process and in-process runs build it alike)."""
    cfg: RecorderConfig = svc.config
    run_cfg = svc.deployment.run
    out = svc.run_dir or Path(run_cfg.recordings_dir) / "adhoc"
    out.mkdir(parents=True, exist_ok=True)
    index = next_segment_index(out, cfg.bus_log_name, cfg.rrd_name)   # a restarted recorder never overwrites
    arena = svc.arena(cfg.map_file)

    def open_rerun():
        """Rerun loads in the node's start, once the subscription is live (it takes the longest to import)."""
        import rerun as rr

        from services.recorder.blueprint import default_blueprint
        from services.recorder.core import RerunLogger

        # big chunks: a live stream batched every 200 ms (the default) makes a file several times larger; the
        # node flushes the batch every flush_s itself
        batching = rr.ChunkBatcherConfig(flush_tick=datetime.timedelta(seconds=5 * cfg.flush_s),
                                         flush_num_bytes=16 * 1024 * 1024, flush_num_rows=1_000_000)
        rec = rr.RecordingStream("tandem", recording_id=run_cfg.run_id or None, batcher_config=batching)
        rec.save(segment(out, cfg.rrd_name, index), default_blueprint=default_blueprint())
        return rec, RerunLogger(rec, Keys(svc.deployment.bus.namespace), svc.models, arena,
                                cfg.jpeg_quality, cfg.image_hz, cfg.pose_hz)
    return RecorderNode(cfg, out, open_rerun, index)


if __name__ == "__main__":
    run_service("recorder", RecorderConfig, build)
