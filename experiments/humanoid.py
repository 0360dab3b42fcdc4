"""Thesis section 4.2 in simulation: the humanoid's localization from the marker.

(a) ``still``: Karel stands still while the humanoid walks away, turns and
    comes back; (b) ``follow``: Karel follows the walking humanoid, keeping it
    about 0.35 m ahead (driven from ground truth, so both estimators see the
    same images). The deployed nodes run it, in process on the LocalBus
    (experiments/deployed.py): the simulated world, wheels, camera and IR link
    of the deploy file's [world] profile, vision, karel_ekf and humanoid_kf;
    a scripted node plays the executor's part (the IR commands at 20 Hz).
    The geometric inversion baseline inverts the same features frame by frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from experiments import metrics
from experiments.deployed import deployed, deployment
from experiments.localization import stamp_s
from experiments.recording import recording
from services.humanoid_kf.model import relative_pose
from services.vision.features import viewing_angle
from services.world.truth import profile_name
from shared import topics
from shared.geometry import wrap_scalar
from shared.maps import floor_area
from shared.messages import IrCmd, WheelCmd
from shared.models import Models
from shared.node import Node
from shared.runtime import Deployment
from shared.tracks import PoseTrack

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
    deploy: Deployment                           # the deployment whose nodes run (seed and profile set)
    seed: int = 7
    follow_distance_m: float = 0.35
    profile: str = "ideal"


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


class ProgrammeNode(Node):
    """The executor's part, scripted: the run's IR commands at 20 Hz (the IR node sends the changes and
    refreshes), and in ``follow`` Karel's wheel speeds from the true poses."""

    def __init__(self, programme: Programme, follow: bool, distance_m: float, models: Models):
        super().__init__("programme")
        self.programme, self.follow, self.distance_m, self.models = programme, follow, distance_m, models
        self.ir = self.publisher(topics.IR_CMD_EXECUTOR)          # commands as the executor would
        self.wheels = self.publisher(topics.WHEEL_CMD_EXECUTOR)
        self.karel: np.ndarray | None = None
        self.t0 = 0
        self.every(0.05, self.tick)
        if follow:
            self.subscribe(topics.TRUTH_KAREL, lambda m: setattr(self, "karel", m.pose))
            self.subscribe(topics.TRUTH_HUMANOID, self.on_humanoid)

    def start(self) -> None:
        self.t0 = self.now_ns()

    def tick(self, now_ns: int) -> None:
        self.ir.put(IrCmd(stamp_ns=now_ns, command=self.programme.at((now_ns - self.t0) * 1e-9)))

    def on_humanoid(self, msg) -> None:
        if self.karel is not None:
            v, w = follow_command(self.karel, msg.pose, self.distance_m, self.models.camera.offset_m)
            right, left = self.models.karel.wheel_speeds(v, w)
            self.wheels.put(WheelCmd(stamp_ns=msg.stamp_ns, right_radps=right, left_radps=left))


def simulate(setup: Setup, models: Models, run_name: str, log_to=None) -> Trace:
    """One run of the deployed nodes (the sim world, wheels, camera and IR, vision, karel_ekf, humanoid_kf)
    on the LocalBus; scored against the truth at each estimate's stamp."""
    programme = Programme(PROGRAMMES[run_name])
    bus, nodes = deployed(setup.deploy, ["world", "wheels", "camera", "ir", "vision", "karel_ekf", "humanoid_kf"])
    bus.add(ProgrammeNode(programme, run_name == "follow", setup.follow_distance_m, models))
    true_cam = nodes["world"].world.realized.camera
    truth_k, truth_h, karel = PoseTrack(10 ** 6), PoseTrack(10 ** 6), PoseTrack(10 ** 6)
    bus.tap(topics.TRUTH_KAREL, lambda m: truth_k.add(m.stamp_ns, m.pose))
    bus.tap(topics.TRUTH_HUMANOID, lambda m: truth_h.add(m.stamp_ns, m.pose))
    bus.tap(topics.KAREL_POSE, lambda m: karel.add(m.stamp_ns, m.pose))
    got: dict[str, list] = {t.name: [] for t in (topics.HUMANOID_POSE, topics.HUMANOID_POSE_REL,
                                                 topics.HUMANOID_POSE_GEOMETRIC, topics.MARKER)}
    for name, store in got.items():
        bus.tap(topics.BY_NAME[name], store.append)
    if log_to:
        for t in (topics.TRUTH_KAREL, topics.TRUTH_HUMANOID, topics.KAREL_POSE, topics.IMAGE, topics.MARKER,
                  topics.IR_SENT, topics.HUMANOID_POSE, topics.HUMANOID_POSE_GEOMETRIC):
            bus.tap(t, lambda m, name=t.name: log_to(name, m.stamp_ns, m.body()))
    bus.run_for(programme.t_end)

    trace = Trace()
    for m in got["marker"]:
        k, h = truth_k.at(m.stamp_ns), truth_h.at(m.stamp_ns)
        visible = k is not None and h is not None and marker_visible(k, h, models, true_cam)
        trace.frames += 1
        trace.visible += visible
        trace.detected += m.found
        trace.visible_detected += visible and m.found
    rel = {m.stamp_ns: m for m in got["humanoid_pose_rel"]}
    geo = got["humanoid_pose_geometric"]
    g = -1
    for m in got["humanoid_pose"]:
        while g + 1 < len(geo) and geo[g + 1].stamp_ns <= m.stamp_ns:     # the baseline's newest estimate
            g += 1
        k, h, kar = truth_k.at(m.stamp_ns), truth_h.at(m.stamp_ns), karel.at(m.stamp_ns)
        if g < 0 or k is None or h is None or kar is None or m.stamp_ns not in rel:
            continue
        trace.t.append(stamp_s(m.stamp_ns))
        trace.truth.append(h)
        trace.truth_rel.append(relative_pose(h, k, models.camera.offset_m))
        trace.kf.append(m.pose)
        trace.kf_cov.append(m.cov)
        trace.kf_rel.append(rel[m.stamp_ns].pose)
        trace.kf_rel_cov.append(rel[m.stamp_ns].cov)
        trace.geo.append(geo[g].pose)
        trace.geo_rel.append(relative_pose(geo[g].pose, kar, models.camera.offset_m))
        trace.karel_err.append(math.hypot(*(kar[:2] - k[:2])))
    trace.kf_status = nodes["humanoid_kf"].kf.status()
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
    """The experiment on a deployment's nodes and settings: Karel at (2, 2, 0°) with the EKF told so, the
    humanoid 0.35 m ahead of it."""
    dep = Deployment.load(path)
    seed = dep.run.seed if seed is None else seed
    dep = deployment(dep, seed, profile, scenario="", services={
        "world": {"karel_start": list(KAREL_START), "humanoid_start": list(HUMANOID_START)},
        "karel_ekf": {"filter": {"initial_x_m": KAREL_START[0], "initial_y_m": KAREL_START[1],
                                 "initial_theta_deg": KAREL_START[2]}}})
    return Setup(deploy=dep, seed=seed, profile=profile_name(dep)), dep.model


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
    setup, models = setup_from_deploy(deploy, seed, profile)        # a wrong setting stops before any output
    out.mkdir(parents=True, exist_ok=True)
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
