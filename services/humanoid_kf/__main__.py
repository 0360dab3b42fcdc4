"""Wiring of the humanoid's localization; see docs/estimators.md for the equations.

Keys in:  ``humanoid/vision/marker`` (features of every frame, found or not),
          ``humanoid/ir/sent`` (the IR codes actually emitted: the prediction's
          input), ``karel/pose/odometry`` (Karel's wheel odometry: its increments
          between inputs move the filter's frame; ``karel_motion = "ekf"`` takes
          them from the EKF pose instead), ``karel/pose`` (Karel's EKF pose and
          covariance: the output composes with it).
The filter's state is the humanoid's pose in Karel's frame (plus its gait gains);
every input carries Karel's odometry pose at its stamp (interpolated), so the
estimate follows Karel's motion between frames, and Karel's EKF corrections,
which are no motion, do not move the humanoid; the world pose is
K ⊕ q with Σ = J_K Σ_K J_Kᵀ + J_q Σ_q J_qᵀ at the frame's stamp, K the EKF pose.
Keys out: ``humanoid/pose`` (world, with covariance), ``humanoid/pose/relative``
          ((d, e, ψ) in Karel's camera frame, with covariance), both per frame
          and stamped with the image time (a frame without the marker publishes
          the prediction to its stamp: every estimate is a function of the
          streams, never of the wall clock); ``humanoid/pose/geometric`` (the
          inversion baseline); ``humanoid/kf/status`` ("tracking" or "marker
          lost", with ``lost_for_s``) at 1 Hz and on every change.
Failure:  a frame without Karel's pose near its stamp is skipped and counted;
          a detection outside the gate is rejected and counted by the filter.
"""

from __future__ import annotations

import logging
import time

from services.humanoid_kf.config import HumanoidServiceConfig
from services.humanoid_kf.geometric import GeometricHumanoid
from services.humanoid_kf.kf import HumanoidKF
from shared.ir_codes import command_velocity
from shared.runtime import Service, StatusPublisher, run
from shared.sequencer import Sequencer
from shared.tracks import PoseTrack

log = logging.getLogger("humanoid_kf")


def main() -> None:
    svc = Service("humanoid_kf", HumanoidServiceConfig)
    cfg: HumanoidServiceConfig = svc.config
    m = svc.models
    kf = HumanoidKF(cfg.filter, m.camera, m.marker)
    geo = GeometricHumanoid(cfg.filter, m.camera, m.marker) if cfg.geometric_baseline else None
    karel = PoseTrack(horizon=500)                 # EKF: the output composes with it
    motion = karel if cfg.karel_motion == "ekf" else PoseTrack(horizon=500)   # increments between inputs
    max_age = int(cfg.karel_max_age_ms * 1e6)
    with svc.bus() as bus:
        k = bus.keys
        markers = bus.subscribe(k.marker, "humanoid.marker")
        sent = bus.subscribe(k.ir_sent, "humanoid.ir_cmd")
        karel_in = bus.subscribe(k.karel_pose, "pose2d")
        odom_in = bus.subscribe(k.karel_pose_odom, "pose2d") if motion is not karel else None
        pub_world = bus.publisher(k.humanoid_pose, "pose2d", "world")
        pub_rel = bus.publisher(k.humanoid_pose_rel, "pose2d", "camera")
        pub_geo = bus.publisher(k.humanoid_pose_geometric, "pose2d", "world")
        pub_status = bus.publisher(k.humanoid_kf_status, "status", "humanoid")
        health = StatusPublisher(svc, bus)
        status_due = svc.every(1.0)
        last_state = None

        def publish(stamp: int, karel_pose, karel_cov) -> None:
            if kf.initialized:
                mu, cov = kf.world(karel_pose, karel_cov)
                pub_world.put({"pose": mu, "cov": cov}, stamp)
                rel, rel_cov = kf.relative()
                pub_rel.put({"pose": rel, "cov": rel_cov}, stamp)

        # stamp order: a frame waits for Karel's pose at or after its stamp, a command for the
        # next frame (at most max_wait), so that a replay gives the same estimates
        seq = Sequencer(["ir_sent", "marker", "karel"], gating=["marker", "karel"],
                        max_wait_ns=int(cfg.max_wait_ms * 1e6))
        for now in svc.loop(cfg.rate_hz):
            for msg in karel_in.messages():
                karel.add(msg.stamp_ns, msg["pose"], msg["cov"])
            if odom_in is not None:
                for msg in odom_in.messages():
                    motion.add(msg.stamp_ns, msg["pose"], msg["cov"])
            if karel.stamps and motion.stamps:     # a frame waits until both of Karel's streams passed it
                seq.advance("karel", min(karel.stamps[-1], motion.stamps[-1]))
            for msg in sent.messages():
                seq.push("ir_sent", msg.stamp_ns, msg, now)
            for msg in markers.messages():
                seq.push("marker", msg.stamp_ns, msg, now)
            events = seq.pop_ready(now)
            for stamp, kind, msg in events:
                pose = karel.at(stamp, max_age)
                pose_cov = None if pose is None else karel.cov_at(stamp)
                moved = motion.at(stamp, max_age)       # Karel's odometry: the filter's frame follows it
                if kind == "ir_sent":
                    v, w = command_velocity(msg["command"], m.humanoid.walk_speed_mps, m.humanoid.turn_rate_radps)
                    kf.predict(stamp, v, w, moved)      # without Karel's pose: the frame stays
                    if geo is not None:
                        geo.predict(stamp, v, w)
                    continue
                if pose is None or moved is None:
                    svc.count("frames_without_karel_pose")
                    continue
                if msg["found"]:
                    kf.update(stamp, msg["features"], moved)
                    if geo is not None and geo.update(stamp, msg["features"], pose, pose_cov):
                        pub_geo.put({"pose": geo.mu, "cov": geo.Sigma}, stamp)
                elif kf.initialized:
                    kf.predict(stamp, *kf.command, moved)
                publish(stamp, pose, pose_cov)
            st = kf.status(time.time_ns())
            state = "marker lost" if st["marker_lost"] else "tracking"
            if state != last_state or status_due():
                pub_status.put({"state": state, "fields": st}, now)
                last_state = state
            health.maybe_publish()


if __name__ == "__main__":
    run(main)
