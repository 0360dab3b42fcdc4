"""Thesis section 4.2 in simulation: the humanoid's localization from the marker.

(a) ``still``: Karel stands still while the humanoid walks away, turns and
    comes back; (b) ``follow``: Karel follows the walking humanoid, keeping it
    about 0.35 m ahead (driven from ground truth, so both estimators see the
    same images). The humanoid obeys IR commands with the world's gait noise;
    the filter predicts from the commands actually sent and is updated with
    the features the real vision code finds in the rendered frames, through
    Karel's EKF pose (floor lines + odometry) and its covariance. The
    geometric inversion baseline inverts the same features frame by frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from experiments import metrics
from experiments.recording import recording
from experiments.rig import Rig, Tick, stamp_s
from services.camera.config import CameraConfig
from services.humanoid_kf.config import HumanoidKFConfig, HumanoidServiceConfig
from services.humanoid_kf.geometric import GeometricHumanoid
from services.humanoid_kf.kf import HumanoidKF
from services.humanoid_kf.model import relative_pose
from services.karel_ekf.baselines import OdometryOnly
from services.karel_ekf.config import EstimatorConfig, KarelEKFConfig
from services.karel_ekf.ekf import KarelEKF
from services.vision.features import viewing_angle
from services.vision.pipeline import process_frame
from services.world.config import WorldConfig
from services.world.truth import Realized, profile_name, realize_deployment
from shared.geometry import wrap_scalar
from shared.ir_codes import command_velocity
from shared.maps import floor_area
from shared.models import Models

KAREL_START = (2.0, 2.0, 0.0)
HUMANOID_START = (2.35, 2.0, 0.0)
# (command, seconds): the humanoid's programme in each run
PROGRAMMES = {
    "still": [("forward", 3.5), ("turn_left", 1.0), ("turn_right", 2.0), ("turn_left", 1.0), ("backward", 3.0),
              ("forward", 3.0), ("turn_right", 0.8), ("turn_left", 1.6), ("turn_right", 0.8), ("backward", 3.0),
              ("forward", 3.0), ("backward", 3.0), ("forward", 2.5), ("stop", 1.0)],
    "follow": [("forward", 6.0), ("turn_left", 1.2), ("forward", 5.0), ("turn_right", 2.4), ("forward", 5.0),
               ("turn_left", 1.2), ("forward", 6.0), ("stop", 1.0)],
}


@dataclass(frozen=True)
class Setup:
    seed: int = 7
    follow_distance_m: float = 0.35
    camera: CameraConfig = field(default_factory=CameraConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    ekf: KarelEKFConfig = field(default_factory=KarelEKFConfig)
    kf: HumanoidKFConfig = field(default_factory=HumanoidKFConfig)
    profile: str = "ideal"
    realized: Realized | None = None             # the world's truth for this seed (None: ideal)
    ir_refresh_s: float = 1.0                    # the IR driver re-sends the current code this often


class Programme:
    """A timed list of IR commands; the command changes are what the IR driver would send."""

    def __init__(self, steps):
        self.steps, self.t_end = [], 0.0
        for cmd, dur in steps:
            self.steps.append((self.t_end, cmd))
            self.t_end += dur

    def at(self, t: float) -> str:
        cmd = "stop"
        for t0, c in self.steps:
            if t >= t0:
                cmd = c
        return cmd


def follow_command(karel, humanoid, distance_m: float, camera_offset_m: float) -> tuple[float, float]:
    """Body velocities that keep the humanoid ``distance_m`` ahead of the camera, on the axis."""
    dx, dy = humanoid[0] - karel[0], humanoid[1] - karel[1]
    c, s = math.cos(karel[2]), math.sin(karel[2])
    ahead, left = c * dx + s * dy - camera_offset_m, -s * dx + c * dy
    bearing = math.atan2(left, ahead)
    w = max(-0.8, min(0.8, 2.5 * bearing + 0.8 * wrap_scalar(humanoid[2] - karel[2]) * (abs(bearing) < 0.3)))
    v = max(-0.15, min(0.15, 1.5 * (ahead - distance_m))) if abs(bearing) < 0.6 else 0.0
    return v, w


@dataclass
class Trace:
    t: list[float] = field(default_factory=list)
    truth: list[np.ndarray] = field(default_factory=list)        # humanoid world pose
    truth_rel: list[np.ndarray] = field(default_factory=list)    # (d, e, psi)
    kf: list[np.ndarray] = field(default_factory=list)
    kf_rel: list[np.ndarray] = field(default_factory=list)
    geo: list[np.ndarray] = field(default_factory=list)
    geo_rel: list[np.ndarray] = field(default_factory=list)
    karel_err: list[float] = field(default_factory=list)
    kf_cov: list[np.ndarray] = field(default_factory=list)       # world covariance
    kf_rel_cov: list[np.ndarray] = field(default_factory=list)
    frames: int = 0
    detected: int = 0
    visible: int = 0              # frames whose marker face is within 60° of the camera and inside the image
    visible_detected: int = 0
    kf_status: dict = field(default_factory=dict)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.array(v) for k, v in self.__dict__.items() if isinstance(v, list)}


def simulate(setup: Setup, models: Models, run_name: str, log_to=None) -> Trace:
    programme = Programme(PROGRAMMES[run_name])
    world_cfg = replace(setup.world, karel_start=KAREL_START, humanoid_start=HUMANOID_START)
    rig = Rig(models, world_cfg, floor_area(models), setup.seed, setup.camera, realized=setup.realized)
    ekf_cfg = replace(setup.ekf, initial_x_m=KAREL_START[0], initial_y_m=KAREL_START[1],
                      initial_theta_deg=KAREL_START[2])
    ekf = KarelEKF(ekf_cfg, models.floor, models.karel, camera=models.camera)
    odo = OdometryOnly(ekf_cfg, models.floor, models.karel)      # Karel's motion between frames
    true_cam = rig.world.realized.camera
    kf = HumanoidKF(setup.kf, models.camera, models.marker)
    geo = GeometricHumanoid(setup.kf, models.camera, models.marker)
    h = models.humanoid
    sent = {"cmd": None, "at": 0.0}
    pending: list[tuple[int, str]] = []

    def control(t: float, world) -> None:
        cmd = programme.at(t)
        refresh = setup.ir_refresh_s > 0 and t - sent["at"] >= setup.ir_refresh_s - 1e-9
        if cmd != sent["cmd"] or refresh:        # as the IR driver: on change, and refreshed
            world.set_command(cmd)
            sent["cmd"], sent["at"] = cmd, t
            pending.append((rig_stamp(t), cmd))
        if run_name == "follow":
            v, w = follow_command(world.karel, world.humanoid, setup.follow_distance_m, models.camera.offset_m)
            world.set_wheel_speeds(*models.karel.wheel_speeds(v, w))

    trace, last = Trace(), None
    per_tick = models.karel.rad_per_tick
    for ev in rig.run(programme.t_end, control):
        for stamp, cmd in pending:                 # the IR codes actually emitted
            v, w = command_velocity(cmd, h.walk_speed_mps, h.turn_rate_radps)
            kf.predict(stamp, v, w, odo.mu)
            if log_to:
                log_to("ir_sent", stamp, {"command": cmd})
        pending.clear()
        if isinstance(ev, Tick):
            if last is not None:
                for f in (ekf, odo):
                    f.predict(ev.stamp_ns, (ev.right - last.right) * per_tick, (ev.left - last.left) * per_tick)
                if log_to:
                    log_to("karel_pose", ev.stamp_ns, {"pose": ekf.mu, "cov": ekf.Sigma})
                    log_to("truth_karel", ev.stamp_ns, {"pose": rig.world.karel.copy()})
                    log_to("truth_humanoid", ev.stamp_ns, {"pose": rig.world.humanoid.copy()})
            last = ev
            continue
        found = process_frame(ev.image, models)
        if found.lines:
            covs = np.array([ln.cov for ln in found.lines]).reshape(-1, 2, 2)
            ekf.update_lines(ev.stamp_ns, [ln.rho_alpha for ln in found.lines], covs)
        karel, karel_cov = ekf.mu, ekf.Sigma
        moved = odo.mu                      # the odometry pose: the relative filter's frame follows it
        trace.frames += 1
        visible = marker_visible(ev.karel, ev.humanoid, models, true_cam)
        trace.visible += visible
        if found.marker is not None:
            trace.detected += 1
            trace.visible_detected += visible
            kf.update(ev.stamp_ns, found.marker.features, moved)
            geo.update(ev.stamp_ns, found.marker.features, karel, karel_cov)
        else:
            kf.predict(ev.stamp_ns, *kf.command, moved)   # the frame follows Karel's motion
        hum, hum_cov = kf.world(karel, karel_cov) if kf.initialized else (None, None)
        if log_to:
            log_to("image", ev.stamp_ns, {"encoding": "mono8", "width": ev.image.shape[1],
                                          "height": ev.image.shape[0], "data": ev.image.tobytes()})
            m = found.marker
            log_to("marker", ev.stamp_ns, {"found": m is not None, "points": m.points() if m else np.zeros((0, 2)),
                                           "features": np.array([m.features.h_I, m.features.u_I, m.features.l1,
                                                                 m.features.l2]) if m else np.zeros(0)})
            if kf.initialized:
                log_to("humanoid_pose", ev.stamp_ns, {"pose": hum, "cov": hum_cov})
            if geo.initialized:
                log_to("humanoid_pose_geometric", ev.stamp_ns, {"pose": geo.mu, "cov": geo.Sigma})
        if not (kf.initialized and geo.initialized):
            continue
        trace.t.append(stamp_s(ev.stamp_ns))
        trace.truth.append(ev.humanoid)
        trace.truth_rel.append(relative_pose(ev.humanoid, ev.karel, models.camera.offset_m))
        trace.kf.append(hum)
        trace.kf_cov.append(hum_cov)
        rel, rel_cov = kf.relative()
        trace.kf_rel.append(rel)
        trace.kf_rel_cov.append(rel_cov)
        trace.geo.append(geo.mu)
        trace.geo_rel.append(relative_pose(geo.mu, karel, models.camera.offset_m))
        trace.karel_err.append(math.hypot(*(karel[:2] - ev.karel[:2])))
    trace.kf_status = kf.status()
    return trace


def marker_visible(karel, humanoid, models: Models, camera, max_angle_deg: float = 60.0) -> bool:
    """Truth: is the marker's face within ``max_angle_deg`` of the camera and all of it inside the image?"""
    from services.camera.scene import marker_points_world

    d, e, psi = relative_pose(humanoid, karel, camera.forward_m)
    if d <= 0.05 or math.degrees(viewing_angle(d, e, psi)) > max_angle_deg:
        return False
    uv = camera.project_world(karel, marker_points_world(humanoid, models.marker)[:4])
    return bool(np.all((uv[:, 0] >= 2) & (uv[:, 0] <= camera.width_px - 3) & (uv[:, 1] >= 2)
                       & (uv[:, 1] <= camera.height_px - 3)))


def rig_stamp(t_s: float) -> int:
    from experiments.rig import T0_NS
    return T0_NS + int(round(t_s * 1e9))


def evaluate(trace: Trace) -> dict:
    a = trace.arrays()
    rel_err = {m: np.hypot(*(a[f"{m}_rel"][:, :2] - a["truth_rel"][:, :2]).T) for m in ("kf", "geo")}
    head_err = {m: np.degrees(np.abs(np.array([wrap_scalar(x) for x in a[f"{m}_rel"][:, 2] - a["truth_rel"][:, 2]])))
                for m in ("kf", "geo")}
    in_band = (a["truth_rel"][:, 0] + 0.08 >= 0.2) & (a["truth_rel"][:, 0] <= 0.6)
    out = {"frames": trace.frames, "detected": trace.detected, "scored_frames": int(in_band.sum()),
           "marker_visible_frames": trace.visible,
           "marker_detected_when_visible": trace.visible_detected / trace.visible if trace.visible else None,
           "distance_walked_m": float(np.sum(np.hypot(*np.diff(a["truth"][:, :2], axis=0).T))),
           "karel_position_rmse_m": float(np.sqrt(np.mean(a["karel_err"] ** 2)))}
    for m, name in (("kf", "kf"), ("geo", "geometric")):
        abs_err = np.hypot(*(a[m][:, :2] - a["truth"][:, :2]).T)
        out[name] = {"relative_position_rmse_m": float(np.sqrt(np.mean(rel_err[m][in_band] ** 2))),
                     "relative_heading_rmse_deg": float(np.sqrt(np.mean(head_err[m][in_band] ** 2))),
                     "absolute_position_rmse_m": float(np.sqrt(np.mean(abs_err ** 2))),
                     "absolute_position_max_m": float(abs_err.max())}
    out["kf_over_geometric"] = out["kf"]["relative_position_rmse_m"] / out["geometric"]["relative_position_rmse_m"]
    # consistency: NEES of the world pose (3 dof) and of the relative pose, against bounds for one
    # independent sample per second (consecutive frames are strongly correlated)
    n_ind = max(1, int(a["t"][-1] - a["t"][0]))
    lo, hi = metrics.nees_bounds(n_ind)
    out["kf"]["nees_mean"] = float(metrics.nees(a["kf"], a["kf_cov"], a["truth"]).mean())
    rel_nees = metrics.nees(a["kf_rel"], a["kf_rel_cov"], a["truth_rel"])
    out["kf"]["relative_nees_mean"] = float(rel_nees[in_band].mean())
    out["kf"]["nees_bounds_95"] = [lo, hi]
    out["kf_counters"] = {k: v for k, v in trace.kf_status.items() if isinstance(v, (int, bool))}
    out["kf_gains"] = {k: trace.kf_status[k] for k in ("gain_v", "gain_w") if k in trace.kf_status}
    return out


def setup_from_deploy(path: str | Path, seed: int | None = None, profile: str | None = None) -> tuple[Setup, Models]:
    from shared.runtime import Deployment

    dep = Deployment.load(path)
    seed = dep.run.seed if seed is None else seed
    from services.ir.config import IrConfig

    return Setup(seed=seed, world=dep.service_config("world", WorldConfig),
                 ir_refresh_s=dep.service_config("ir", IrConfig).refresh_ms / 1000.0,
                 profile=profile_name(dep, profile), realized=realize_deployment(dep, seed, profile),
                 camera=dep.service_config("camera", CameraConfig),
                 ekf=dep.service_config("karel_ekf", EstimatorConfig).filter,
                 kf=dep.service_config("humanoid_kf", HumanoidServiceConfig).filter), dep.model


def figures(results: dict) -> dict[str, float]:
    """The headline figures under stable names (``humanoid.kf.relative_rmse_m``, ...)."""
    out = {}
    for run_name, r in results.items():
        p = f"humanoid.{run_name}"
        out[f"{p}.kf.relative_rmse_m"] = r["kf"]["relative_position_rmse_m"]
        out[f"{p}.geometric.relative_rmse_m"] = r["geometric"]["relative_position_rmse_m"]
        out[f"{p}.kf.over_geometric"] = r["kf_over_geometric"]
        out[f"{p}.kf.relative_heading_rmse_deg"] = r["kf"]["relative_heading_rmse_deg"]
        out[f"{p}.kf.absolute_rmse_m"] = r["kf"]["absolute_position_rmse_m"]
        out[f"{p}.kf.nees_mean"] = r["kf"]["nees_mean"]
        out[f"{p}.kf.relative_nees_mean"] = r["kf"]["relative_nees_mean"]
        out[f"{p}.kf.nees_bound_low"], out[f"{p}.kf.nees_bound_high"] = r["kf"]["nees_bounds_95"]
        out[f"{p}.marker_detected_when_visible"] = r["marker_detected_when_visible"]
        out[f"{p}.karel_rmse_m"] = r["karel_position_rmse_m"]
    return out


def run(out: str | Path, deploy: str | Path = "deploy/sim.toml", seed: int | None = None,
        profile: str | None = None) -> dict:
    """Both runs, figures, tables and recordings into ``out``; returns the metrics."""
    from experiments import report

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    setup, models = setup_from_deploy(deploy, seed, profile)
    results = {}
    for run_name in PROGRAMMES:
        with recording(out / f"humanoid-{run_name}.rrd", f"humanoid-{run_name}-{setup.profile}-{setup.seed}", models,
                       floor_area(models)) as log_to:
            trace = simulate(setup, models, run_name, log_to)
        results[run_name] = evaluate(trace)
        a = trace.arrays()
        lo = np.minimum(a["truth"][:, :2].min(axis=0), a["kf"][:, :2].min(axis=0)) - 0.3
        hi = np.maximum(a["truth"][:, :2].max(axis=0), a["kf"][:, :2].max(axis=0)) + 0.3
        report.paths_figure(out / f"humanoid-{run_name}-paths.png",
                            f"The humanoid's path, run {run_name} ({setup.profile}, seed {setup.seed})",
                            {"truth": a["truth"][:, :2], "kf": a["kf"][:, :2], "geometric": a["geo"][:, :2]},
                            floor=models.floor, styles={"truth": "-", "kf": "--", "geometric": ":"},
                            limits=(lo, hi))
        walked = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(a["truth"][:, :2], axis=0).T))])
        rel_err = {name: np.hypot(*(a[f"{m}_rel"][:, :2] - a["truth_rel"][:, :2]).T)
                   for m, name in (("kf", "kf"), ("geo", "geometric"))}
        report.error_figure(out / f"humanoid-{run_name}-error.png",
                            f"Relative position error against distance walked, run {run_name}", walked, rel_err,
                            xlabel="distance walked (m)")
    header = ["run", "method", "relative position RMSE (m)", "relative heading RMSE (°)",
              "absolute position RMSE (m)", "absolute max (m)"]
    rows = [[r, name, res[name]["relative_position_rmse_m"], res[name]["relative_heading_rmse_deg"],
             res[name]["absolute_position_rmse_m"], res[name]["absolute_position_max_m"]]
            for r, res in results.items() for name in ("kf", "geometric")]
    notes = [f"Profile {setup.profile}, seed {setup.seed}. Run {r}: {res['distance_walked_m']:.2f} m walked, marker "
             f"detected in {res['detected']} of {res['frames']} frames ({100 * (res['marker_detected_when_visible'] or 0):.1f} % "
             f"of the {res['marker_visible_frames']} with its face within 60° and in the image), KF/geometric relative RMSE {res['kf_over_geometric']:.2f}, "
             f"Karel's own EKF position RMSE {res['karel_position_rmse_m'] * 1000:.1f} mm." for r, res in results.items()]
    results = {"profile": setup.profile, "seed": setup.seed, "figures": figures(results), **results}
    report.write_tables(out, "humanoid-metrics", header, rows, results, notes)
    return results
