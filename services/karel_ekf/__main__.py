"""Wiring of Karel's localization; see docs/estimators.md for the equations.

Keys in:  ``karel/wheels/ticks`` (karel.ticks), ``karel/vision/lines`` (karel.lines: the
          lines and their covariances "covs", passed as R; the filter adds its
          calibration floor).
Keys out: ``karel/pose`` (EKF), ``karel/pose/odometry`` and
          ``karel/pose/geometric`` (the baselines of docs/thesis.md §5, same
          streams), one per wheel sample (50 Hz), stamped with the sample's
          time; ``karel/ekf/status`` (counters) at 1 Hz.
Order:    ``ordering = "latency"`` (the default): a wheel sample is applied and
          published at once (the pose lags the wheels by one sample, not by
          the camera's latency); a frame's lines, which arrive the camera's
          latency after their stamp, wait for the wheel sample at or after
          that stamp (at most ``max_wait_ms``) and are applied at their stamp
          by the filter's rollback (ekf.py): the filter's state after the same
          inputs is an in-order run's, but the poses published before a late
          frame arrived do not include it. ``ordering = "stamp"``: a wheel
          sample also waits for the frame at or after its stamp, so every
          published pose is a function of the streams alone (a replay
          reproduces the run's poses bit for bit), at the price of a pose
          that lags the wheels by the camera's latency plus the vision time.
Failure:  a counter jump larger than ``max_step_rad`` (device reset, wrap
          misread) is dropped and counted; lines older than the history buffer
          are dropped and counted by the filter.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from services.karel_ekf.baselines import GeometricCorrection, OdometryOnly
from services.karel_ekf.config import EstimatorConfig
from services.karel_ekf.ekf import KarelEKF
from shared.runtime import Service, StatusPublisher, run
from shared.sequencer import Sequencer

log = logging.getLogger("karel_ekf")


def main() -> None:
    svc = Service("karel_ekf", EstimatorConfig)
    cfg: EstimatorConfig = svc.config
    model = svc.models.karel
    if svc.scenario is not None:       # the scenario says where Karel starts
        k0 = svc.scenario.karel_start
        cfg = dataclasses.replace(cfg, filter=dataclasses.replace(cfg.filter, initial_x_m=k0.x_m, initial_y_m=k0.y_m,
                                                                  initial_theta_deg=k0.theta_deg))
    filters = {"karel_pose": KarelEKF(cfg.filter, svc.models.floor, model, camera=svc.models.camera)}
    if cfg.baselines:
        filters["karel_pose_odom"] = OdometryOnly(cfg.filter, svc.models.floor, model)
        filters["karel_pose_geometric"] = GeometricCorrection(cfg.filter, svc.models.floor, model)
    with svc.bus() as bus:
        ticks = bus.subscribe(bus.keys.ticks, "karel.ticks")
        lines = bus.subscribe(bus.keys.lines, "karel.lines")
        pubs = {name: bus.publisher(getattr(bus.keys, name), "pose2d", "world") for name in filters}
        ekf = filters["karel_pose"]
        pub_status = bus.publisher(bus.keys.karel_ekf_status, "status", "karel")
        status_due = svc.every(1.0)
        health = StatusPublisher(svc, bus, lambda: {"released_by_timeout": seq.released_by_timeout})
        last_counts: tuple[int, int] | None = None
        # lines wait for the tick at or after their stamp; with "stamp" ordering ticks wait for lines too
        seq = Sequencer(["ticks", "lines"], gating=["ticks", "lines"] if cfg.ordering == "stamp" else ["ticks"],
                        max_wait_ns=int(cfg.max_wait_ms * 1e6))
        for now in svc.loop(cfg.rate_hz):
            for m in ticks.messages():
                seq.push("ticks", m.stamp_ns, m, now)
            for m in lines.messages():
                seq.push("lines", m.stamp_ns, m, now)
            for stamp, kind, msg in seq.pop_ready(now):
                if kind == "lines":
                    covs = msg.get("covs")
                    if covs is not None and len(covs) != len(msg["lines"]):
                        covs = None        # R = the configured default when the covariances do not match
                    for f in filters.values():
                        f.update_lines(stamp, msg["lines"], R=covs)
                    continue
                counts = (msg["right"], msg["left"])
                if last_counts is None:
                    last_counts = counts
                    continue
                per_tick = 2 * math.pi / msg["ticks_per_rev"]
                d_r, d_l = (counts[0] - last_counts[0]) * per_tick, (counts[1] - last_counts[1]) * per_tick
                last_counts = counts
                if max(abs(d_r), abs(d_l)) > cfg.max_step_rad:
                    svc.count("dropped_jumps")
                    log.warning("dropping an encoder jump of (%.1f, %.1f) rad", d_r, d_l)
                    continue
                for name, f in filters.items():
                    f.predict(stamp, d_r, d_l)
                    cov = f.Sigma if f.Sigma is not None else np.zeros((3, 3))
                    pubs[name].put({"pose": f.mu, "cov": cov}, stamp)
            if status_due():
                st = ekf.status()
                pub_status.put({"state": "running", "fields": st}, ekf.stamp_ns or 0)
            health.maybe_publish()


if __name__ == "__main__":
    run(main)
