"""The Karel localization node; see docs/estimators.md for the equations.

In:   ``ticks`` (cumulative encoder counts), ``lines`` (floor lines and their
      covariances ``covs``, passed as R; the filter adds its calibration floor).
Out:  ``karel_pose`` (EKF), ``karel_pose_odom`` and ``karel_pose_geometric``
      (the baselines of docs/thesis.md §5), one per wheel sample, stamped with
      the sample's time; ``karel_ekf_status`` (the filter's counters), 1 Hz, in the state
      "running", or "odometry only" when no lines came for ``stale_after_s`` (the pose
      follows the wheels alone: the camera or vision is silent), or "no wheels" when no
      wheel sample came for that long (no pose goes out); ``ticks_age_s`` and
      ``lines_age_s`` say since when (a driver swap shows as such a gap).
Order: ``ordering = "latency"`` (the default): a wheel sample is applied and
      published at once (the pose lags the wheels by nothing but the handling);
      a frame's lines, which arrive the camera's latency after their stamp,
      wait for the wheel sample at or after that stamp (at most ``max_wait_ms``)
      and are applied at their stamp by the filter's rollback (ekf.py): the
      filter's state after the same inputs is an in-order run's, but the poses
      published before a late frame arrived do not include it.
      ``ordering = "stamp"``: a wheel sample also waits for the frame at or
      after its stamp, so every published pose is a function of the streams
      alone (a replay reproduces the run's poses bit for bit), at the price of a
      pose that lags the wheels by the camera's latency plus the vision time.
Restart: every 0.2 s the node keeps each filter's pose and covariance and
      the last counts (``Node.keep``: the run folder's state/karel_ekf.json); a
      restarted process resumes from them, not from the start pose, and takes
      the first wheel step after the gap whole (bounded by the wheels' top
      speed over the gap).
Stall: a :class:`~services.karel_ekf.stall.StallMonitor` compares each frame's lines with what the
      wheels say Karel saw; when they stand still while the wheels drive on (Karel pushing against a box),
      the EKF's pose goes back to where they stopped moving, its covariance grows, and until they move
      again the wheel samples turn it but do not move it (state "stalled"; docs/estimators.md §3).
Bad:  a counter jump larger than ``max_step_rad`` (device reset, wrap misread)
      is dropped and counted (``dropped_jumps``), and so is a wheel sample stamped before the previous
      one (``dropped_old_ticks``: one driver's samples come in order, so it is a replay or a forgery, and
      its counts say nothing about the motion since); lines older than the history buffer are dropped
      and counted by the filter.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math

import numpy as np

from services.karel_ekf.baselines import GeometricCorrection, OdometryOnly
from services.karel_ekf.config import EstimatorConfig
from services.karel_ekf.ekf import KarelEKF
from services.karel_ekf.stall import StallMonitor
from shared import topics
from shared.messages import Lines, Pose2D, Status, Ticks
from shared.models import Models
from shared.node import Node
from shared.scenario import Pose
from shared.sequencer import NodeSequencer

log = logging.getLogger("karel_ekf")
RECENT_POSES = 400     # the EKF's poses of the last ~8 s of wheel samples (50 Hz): where a stall began


class WheelIncrements:
    """Cumulative encoder counts → each wheel's rotation since the previous sample (rad)."""

    def __init__(self, max_step_rad: float):
        self.max_step_rad = max_step_rad
        self.last: tuple[int, int] | None = None
        self.last_stamp_ns: int | None = None
        self._gap_rate: float | None = None       # after a resume: the wheels' top speed over the gap

    def __call__(self, msg: Ticks) -> tuple[float, float] | None:
        """The increments; None for the first sample; :class:`EncoderJump` beyond ``max_step_rad``."""
        counts = (msg.right, msg.left)
        last, last_stamp, self.last, self.last_stamp_ns = self.last, self.last_stamp_ns, counts, msg.stamp_ns
        if last is None:
            return None
        bound = self.max_step_rad
        if self._gap_rate is not None:            # the first sample after a resume spans the restart
            bound += self._gap_rate * max(0.0, (msg.stamp_ns - (last_stamp or msg.stamp_ns)) * 1e-9)
            self._gap_rate = None
        per_tick = 2 * math.pi / msg.ticks_per_rev
        d_r, d_l = (counts[0] - last[0]) * per_tick, (counts[1] - last[1]) * per_tick
        if max(abs(d_r), abs(d_l)) > bound:
            raise EncoderJump(d_r, d_l)
        return d_r, d_l

    def resume(self, counts: tuple[int, int], stamp_ns: int, max_rate_radps: float) -> None:
        """Go on from the counts a previous process saw at ``stamp_ns``: the next step may span the gap at up
        to ``max_rate_radps``."""
        self.last, self.last_stamp_ns, self._gap_rate = (int(counts[0]), int(counts[1])), int(stamp_ns), max_rate_radps


def turn_only(inc: tuple[float, float], odo) -> tuple[float, float]:
    """The wheel increments with the motion they would drive taken out and their turn kept (a stalled Karel:
    its footprint is round, so a box stops its motion, not its turn)."""
    _, dth = odo.body(*inc)
    half = 0.5 * dth * odo.b            # each wheel's arc of the turn in place
    return half / odo.r_r, -half / odo.r_l


class EncoderJump(ValueError):
    def __init__(self, d_r: float, d_l: float):
        super().__init__(f"an encoder jump of ({d_r:.1f}, {d_l:.1f}) rad")


class KarelEkfNode(Node):
    def __init__(self, cfg: EstimatorConfig, models: Models, start: Pose | None = None):
        super().__init__("karel_ekf")
        if start is not None:        # a scenario says where Karel starts
            cfg = dataclasses.replace(cfg, filter=dataclasses.replace(
                cfg.filter, initial_x_m=start.x_m, initial_y_m=start.y_m, initial_theta_deg=start.theta_deg))
        self.cfg, self.max_wheel_radps = cfg, models.karel.max_wheel_speed_radps
        f, floor, karel = cfg.filter, models.floor, models.karel
        self.ekf = KarelEKF(f, floor, karel, camera=models.camera)
        self.filters = {topics.KAREL_POSE: self.ekf}
        if cfg.baselines:
            self.filters[topics.KAREL_POSE_ODOM] = OdometryOnly(f, floor, karel)
            self.filters[topics.KAREL_POSE_GEOMETRIC] = GeometricCorrection(f, floor, karel)
        self.poses = {t: self.publisher(t) for t in self.filters}
        self.status_out = self.publisher(topics.KAREL_EKF_STATUS)
        self.increments = WheelIncrements(cfg.max_step_rad)
        self.stall = StallMonitor(cfg.stall, self.ekf.odo)
        self.recent: collections.deque[tuple[int, np.ndarray]] = collections.deque(maxlen=RECENT_POSES)
        self.heard: dict[str, int | None] = {"ticks": None, "lines": None}   # the newest stamp of each input
        # lines wait for the tick at or after their stamp; with "stamp" ordering ticks wait for lines too
        self.seq = NodeSequencer(self, ["ticks", "lines"],
                                 ["ticks", "lines"] if cfg.ordering == "stamp" else ["ticks"], cfg.max_wait_ms,
                                 self._apply)
        self.subscribe(topics.TICKS, self.on_ticks)
        self.subscribe(topics.LINES, self.on_lines)
        self.every(1.0, self.publish_status)
        self.keep(self.state, every_s=0.2)      # a restart loses at most 0.2 s of lines

    def state(self) -> dict:
        """What a restarted process resumes from: each filter's pose (and covariance) and the last counts."""
        return {"counts": self.increments.last, "counts_stamp_ns": self.increments.last_stamp_ns,
                "filters": {t.name: {"stamp_ns": f.stamp_ns, "mu": f.mu.tolist(),
                                     "Sigma": None if f.Sigma is None else f.Sigma.tolist()}
                            for t, f in self.filters.items()}}

    def start(self) -> None:
        """Resume from the previous process's state, if this is a restart (not from the start pose)."""
        r = self.restored
        if not r:
            return
        for topic, f in self.filters.items():
            s = r["filters"].get(topic.name)
            if s and s["stamp_ns"] is not None:
                f.reset(s["stamp_ns"], s["mu"], s["Sigma"])
        if r.get("counts") is not None and r.get("counts_stamp_ns") is not None:
            self.increments.resume(r["counts"], r["counts_stamp_ns"], self.max_wheel_radps)
        self.count("resumed")

    def on_ticks(self, msg: Ticks) -> None:
        self._heard("ticks", msg.stamp_ns)
        self.seq.push("ticks", msg.stamp_ns, msg)

    def on_lines(self, msg: Lines) -> None:
        self._heard("lines", msg.stamp_ns)
        self.seq.push("lines", msg.stamp_ns, msg)

    def _heard(self, stream: str, stamp_ns: int) -> None:
        last = self.heard[stream]
        self.heard[stream] = stamp_ns if last is None else max(last, stamp_ns)

    def _apply(self, stamp: int, stream: str, msg) -> None:
        """In stamp order (the sequencer's)."""
        if stream == "lines":
            self._apply_lines(stamp, msg)
        else:
            self._apply_ticks(stamp, msg)

    def _apply_lines(self, stamp: int, msg: Lines) -> None:
        covs = msg.covs
        if covs is not None and len(covs) != len(msg.lines):
            covs = None        # R = the configured default when the covariances do not match
        for f in self.filters.values():
            f.update_lines(stamp, msg.lines, R=covs)
        if self.stall.frame(stamp, msg.lines):
            self._stalled(stamp)

    def _stalled(self, stamp: int) -> None:
        """Karel stands, its wheels slipping: its pose goes back to where the view stopped moving (the
        EKF's at the stall's first still frame, its heading kept), its covariance grown by the stall
        config's ``reset_std_*``, and from now until the view moves again the wheels turn it but do not
        move it (:meth:`_apply_ticks`)."""
        since = self.stall.since_ns          # set by the votes that found the stall
        back = next((mu for t, mu in reversed(self.recent) if t <= since), None)
        mu = self.ekf.mu
        self.count("stalls")
        log.warning("karel_ekf: Karel is stalled: its wheels turn, its view of the floor stands still since "
                    "%.2f s; its pose goes back %.3f m", (stamp - since) * 1e-9,
                    0.0 if back is None else math.hypot(mu[0] - back[0], mu[1] - back[1]))
        c = self.cfg.stall
        grown = self.ekf.Sigma + np.diag([c.reset_std_m ** 2, c.reset_std_m ** 2, math.radians(c.reset_std_deg) ** 2])
        if back is not None:
            mu[:2] = back[:2]
        self.ekf.reset(max(stamp, self.ekf.stamp_ns or stamp), mu, grown)

    def _apply_ticks(self, stamp: int, msg: Ticks) -> None:
        last = self.increments.last_stamp_ns
        if last is not None and stamp < last:         # older than the sample before: no increment to take
            self.count("dropped_old_ticks")
            return
        try:
            inc = self.increments(msg)
        except EncoderJump as exc:
            self.count("dropped_jumps")
            log.warning("dropping %s", exc)
            return
        if inc is None:
            return
        self.stall.wheels(*inc)
        for topic, f in self.filters.items():
            f.predict(stamp, *(turn_only(inc, f.odo) if f is self.ekf and self.stall.stalled else inc))
            cov = f.Sigma if f.Sigma is not None else np.zeros((3, 3))
            self.poses[topic].put(Pose2D(stamp_ns=stamp, pose=f.mu, cov=cov))
        self.recent.append((stamp, self.ekf.mu))

    def publish_status(self, now_ns: int) -> None:
        ages = {f"{s}_age_s": math.inf if t is None else max(0.0, (now_ns - t) * 1e-9) for s, t in self.heard.items()}
        stale = self.cfg.stale_after_s
        state = ("no wheels" if ages["ticks_age_s"] > stale else "odometry only" if ages["lines_age_s"] > stale
                 else "stalled" if self.stall.stalled else "running")
        stall = {"stalled": self.stall.stalled, "stalls": self.stall.stalls, "stall_checks": self.stall.checks}
        self.status_out.put(Status(stamp_ns=self.ekf.stamp_ns or 0, state=state,
                                   fields={**self.ekf.status(), **ages, **stall}))

    def health(self) -> dict:
        return {"released_by_timeout": self.seq.seq.released_by_timeout}
