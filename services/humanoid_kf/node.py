"""The humanoid localization node; see docs/estimators.md for the equations.

In:   ``marker`` (features of every frame, found or not), ``ir_sent`` (the IR
      codes actually emitted: the prediction's input), ``karel_pose_odom``
      (Karel's wheel odometry: its increments between inputs move the filter's
      frame; ``karel_motion = "ekf"`` takes them from the EKF pose instead),
      ``karel_pose`` (Karel's EKF pose and covariance: the output composes with it).
The filter's state is the humanoid's pose in Karel's frame (plus its gait gains);
every input carries Karel's odometry pose at its stamp (interpolated), so the
estimate follows Karel's motion between frames, and Karel's EKF corrections,
which are no motion, do not move the humanoid; the world pose is
K ⊕ q with Σ = J_K Σ_K J_Kᵀ + J_q Σ_q J_qᵀ at the frame's stamp, K the EKF pose.
Out:  ``humanoid_pose`` (world, with covariance), ``humanoid_pose_rel`` ((d, e, ψ)
      in Karel's camera frame, with covariance), both per frame and stamped
      with the image time (a frame without the marker publishes the prediction
      to its stamp: every estimate is a function of the streams, never of the
      wall clock); ``humanoid_pose_geometric`` (the inversion baseline);
      ``humanoid_kf_status`` ("tracking" or "marker lost", with ``lost_for_s``;
      ``frame_age_s`` tells a silent camera from a hidden marker) at 1 Hz and on
      every change.
Order: a frame waits for both of Karel's streams at or after its stamp, a command
      for the next frame (at most ``max_wait_ms``), so that a replay gives the
      same estimates.
Restart: every 0.2 s the node keeps the filter's state, covariance, frame and the
      command in force (``Node.keep``); a restarted process resumes from them
      (the gait gains it learnt included) and predicts across the gap.
Bad:  a frame without Karel's pose near its stamp is skipped and counted
      (``frames_without_karel_pose``); a detection outside the gate is rejected
      and counted by the filter.
"""

from __future__ import annotations

import logging
import math

from services.humanoid_kf.config import HumanoidServiceConfig
from services.humanoid_kf.geometric import GeometricHumanoid
from services.humanoid_kf.kf import HumanoidKF
from shared import topics
from shared.ir_codes import command_velocity
from shared.messages import IrCmd, Marker, Pose2D, Status
from shared.models import Models
from shared.node import Node
from shared.sequencer import NodeSequencer
from shared.tracks import PoseTrack

log = logging.getLogger("humanoid_kf")


class HumanoidKfNode(Node):
    def __init__(self, cfg: HumanoidServiceConfig, models: Models):
        super().__init__("humanoid_kf")
        self.cfg, self.models = cfg, models
        self.kf = HumanoidKF(cfg.filter, models.camera, models.marker)
        self.geo = GeometricHumanoid(cfg.filter, models.camera, models.marker) if cfg.geometric_baseline else None
        self.karel = PoseTrack(horizon=500)                 # EKF: the output composes with it
        self.motion = self.karel if cfg.karel_motion == "ekf" else PoseTrack(horizon=500)   # increments
        self.max_age_ns = int(cfg.karel_max_age_ms * 1e6)
        self.world_out = self.publisher(topics.HUMANOID_POSE)
        self.rel_out = self.publisher(topics.HUMANOID_POSE_REL)
        self.geo_out = self.publisher(topics.HUMANOID_POSE_GEOMETRIC)
        self.status_out = self.publisher(topics.HUMANOID_KF_STATUS)
        self.seq = NodeSequencer(self, ["ir_sent", "marker", "karel"], ["marker", "karel"], cfg.max_wait_ms,
                                 self._apply)
        self._state: str | None = None
        self._newest_frame: int | None = None
        self.subscribe(topics.KAREL_POSE, self.on_karel_pose)
        if self.motion is not self.karel:
            self.subscribe(topics.KAREL_POSE_ODOM, self.on_karel_odometry)
        self.subscribe(topics.IR_SENT, self.on_ir_sent)
        self.subscribe(topics.MARKER, self.on_marker)
        self.every(1.0, lambda _now: self.publish_status(force=True))
        self.keep(lambda: {"kf": self.kf.saved()}, every_s=0.2)

    def start(self) -> None:
        """Resume from the previous process's filter, if this is a restart."""
        saved = (self.restored or {}).get("kf")
        if saved is not None:
            self.kf.resume(saved)
            self.count("resumed")

    # -- inputs ----------------------------------------------------------------------

    def on_karel_pose(self, msg: Pose2D) -> None:
        self.karel.add(msg.stamp_ns, msg.pose, msg.cov)
        self._karel_advanced()

    def on_karel_odometry(self, msg: Pose2D) -> None:
        self.motion.add(msg.stamp_ns, msg.pose, msg.cov)
        self._karel_advanced()

    def on_ir_sent(self, msg: IrCmd) -> None:
        self.seq.push("ir_sent", msg.stamp_ns, msg)

    def on_marker(self, msg: Marker) -> None:
        self._newest_frame = msg.stamp_ns if self._newest_frame is None else max(self._newest_frame, msg.stamp_ns)
        self.seq.push("marker", msg.stamp_ns, msg)

    def _karel_advanced(self) -> None:
        if self.karel.stamps and self.motion.stamps:     # a frame waits until both of Karel's streams passed it
            self.seq.advance("karel", min(self.karel.stamps[-1], self.motion.stamps[-1]))

    # -- in stamp order -------------------------------------------------------------

    def _apply(self, stamp: int, stream: str, msg) -> None:
        if stream == "ir_sent":
            self._apply_command(stamp, msg)
        else:
            self._apply_frame(stamp, msg)
        self.publish_status()                       # on a change of state (and every second, by the timer)

    def _apply_command(self, stamp: int, msg: IrCmd) -> None:
        h = self.models.humanoid
        v, w = command_velocity(msg.command, h.walk_speed_mps, h.turn_rate_radps)
        self.kf.predict(stamp, v, w, self.motion.at(stamp, self.max_age_ns))   # without Karel's pose: the frame stays
        if self.geo is not None:
            self.geo.predict(stamp, v, w)

    def _apply_frame(self, stamp: int, msg: Marker) -> None:
        pose = self.karel.at(stamp, self.max_age_ns)
        moved = self.motion.at(stamp, self.max_age_ns)       # Karel's odometry: the filter's frame follows it
        if pose is None or moved is None:
            self.count("frames_without_karel_pose")
            return
        pose_cov = self.karel.cov_at(stamp)
        kf = self.kf
        if msg.found:
            kf.update(stamp, msg.features, moved)
        elif kf.initialized:
            kf.predict(stamp, *kf.command, moved)
        if kf.initialized:                  # the estimate first: the baseline below does not delay it
            mu, cov = kf.world(pose, pose_cov)
            self.world_out.put(Pose2D(stamp_ns=stamp, pose=mu, cov=cov))
            rel, rel_cov = kf.relative()
            self.rel_out.put(Pose2D(stamp_ns=stamp, pose=rel, cov=rel_cov))
        if msg.found and self.geo is not None and self.geo.update(stamp, msg.features, pose, pose_cov):
            self.geo_out.put(Pose2D(stamp_ns=stamp, pose=self.geo.mu, cov=self.geo.Sigma))

    def publish_status(self, force: bool = False) -> None:
        now = self.now_ns()
        st = self.kf.status(now)
        st["frame_age_s"] = math.inf if self._newest_frame is None else max(0.0, (now - self._newest_frame) * 1e-9)
        state = "marker lost" if st["marker_lost"] else "tracking"
        if state != self._state or force:
            self.status_out.put(Status(stamp_ns=self.now_ns(), state=state, fields=st))
            self._state = state
