"""Thesis section 4.1 in simulation: Karel's three localization systems compared.

The 10 m × 7 m map with its 1 m floor grid; Karel drives a closed loop that
passes (6.5, 4.5) (driven from ground truth, so that every estimator sees the
same trajectory). The deployed nodes run it, in process on the LocalBus
(experiments/deployed.py): the simulated world, wheels and camera of the
deploy file's [world] profile, vision, and karel_ekf with its EKF, odometry
only and geometric correction.
Run "disturbed" repeats it with the wheel slip variance ten times larger within
``zone_radius_m`` of (6.5, 4.5) (docs/thesis.md §5's robustness test).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from experiments import metrics
from experiments.deployed import deployed, deployment
from experiments.recording import recording
from experiments.routes import RouteNode, WaypointDriver
from services.world.truth import profile_name
from shared import topics
from shared.localbus import T0_NS
from shared.maps import floor_area
from shared.models import Models
from shared.runtime import Deployment

METHODS = ("ekf", "geometric", "odometry")
ESTIMATES = (topics.KAREL_POSE, topics.KAREL_POSE_GEOMETRIC, topics.KAREL_POSE_ODOM)     # in METHODS' order
ROUTE = [(1.5, 1.5), (8.5, 1.5), (8.5, 4.5), (1.5, 4.5), (1.5, 1.5)]   # the top leg passes (6.5, 4.5)


@dataclass(frozen=True)
class Setup:
    deploy: Deployment                           # the deployment whose nodes run (seed and profile set)
    seed: int = 7
    speed_mps: float = 0.3
    zone_centre_m: tuple[float, float] = (6.5, 4.5)
    zone_radius_m: float = 0.75
    zone_variance_factor: float = 10.0
    max_duration_s: float = 200.0
    profile: str = "ideal"


@dataclass
class Trace:
    """Per wheel sample: time, truth, each method's estimate, the EKF covariance, in the zone or not."""
    t: list[float] = field(default_factory=list)
    truth: list[np.ndarray] = field(default_factory=list)
    est: dict[str, list[np.ndarray]] = field(default_factory=lambda: {m: [] for m in METHODS})
    cov: list[np.ndarray] = field(default_factory=list)
    in_zone: list[bool] = field(default_factory=list)
    frames: int = 0
    lines: int = 0
    ekf_status: dict = field(default_factory=dict)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"t": np.array(self.t), "truth": np.array(self.truth), "cov": np.array(self.cov),
                "in_zone": np.array(self.in_zone), **{m: np.array(v) for m, v in self.est.items()}}


def simulate(setup: Setup, models: Models, disturbed: bool, log_to=None) -> Trace:
    """One run of the deployed nodes (the sim world, wheels and camera, vision, karel_ekf) on the LocalBus;
    ``log_to(name, stamp_ns, body)`` receives what the bus carries (for Rerun)."""
    zone = {"centre_m": list(setup.zone_centre_m), "radius_m": setup.zone_radius_m if disturbed else 0.0,
            "slip_variance_factor": setup.zone_variance_factor}
    bus, nodes = deployed(setup.deploy, ["world", "wheels", "camera", "vision", "karel_ekf"],
                          services={"world": {"disturbance": zone}})
    driver = WaypointDriver(ROUTE, setup.speed_mps)
    bus.add(RouteNode(driver, models.karel))
    got: dict[str, dict[int, object]] = {t.name: {} for t in ESTIMATES + (topics.TRUTH_KAREL,)}
    for t in ESTIMATES + (topics.TRUTH_KAREL,):
        bus.tap(t, lambda m, store=got[t.name]: store.__setitem__(m.stamp_ns, m))
    trace = Trace()

    def on_lines(m) -> None:
        trace.frames += 1
        trace.lines += len(m.lines)
    bus.tap(topics.LINES, on_lines)
    if log_to:
        for t in (topics.TRUTH_KAREL, *ESTIMATES, topics.IMAGE, topics.LINES):
            bus.tap(t, lambda m, name=t.name: log_to(name, m.stamp_ns, m.body()))
    end_ns = bus.now_ns + int(setup.max_duration_s * 1e9)
    while not driver.done and bus.now_ns < end_ns:
        bus.run_for(1.0)
    r = zone["radius_m"]
    for stamp in sorted(got["karel_pose"]):
        truth = got["truth_karel"].get(stamp)          # a wheel sample is stamped with the truth it read
        if truth is None:
            continue
        trace.t.append(stamp_s(stamp))
        trace.truth.append(truth.pose)
        for method, topic in zip(METHODS, ESTIMATES):
            trace.est[method].append(got[topic.name][stamp].pose)
        trace.cov.append(got["karel_pose"][stamp].cov)
        trace.in_zone.append(r > 0 and math.hypot(truth.pose[0] - zone["centre_m"][0],
                                                  truth.pose[1] - zone["centre_m"][1]) < r)
    trace.ekf_status = nodes["karel_ekf"].ekf.status()
    return trace


def stamp_s(stamp_ns: int) -> float:
    """Seconds since the simulated clock's origin."""
    return (stamp_ns - T0_NS) * 1e-9


def recovery_s(a: dict[str, np.ndarray], method: str, threshold_m: float) -> float | None:
    """Seconds from leaving the zone (last exit) until the error stays under ``threshold_m``."""
    zone = a["in_zone"]
    if not zone.any():
        return None
    exit_i = int(np.nonzero(zone)[0][-1]) + 1
    err, _ = metrics.errors(a[method], a["truth"])
    above = np.nonzero(err[exit_i:] >= threshold_m)[0]
    if len(above) == 0:
        return 0.0
    last_above = exit_i + int(above[-1])
    return float(a["t"][min(last_above + 1, len(a["t"]) - 1)] - a["t"][exit_i])


def evaluate(trace: Trace) -> dict:
    a = trace.arrays()
    out = {m: metrics.summary(a[m], a["truth"]) for m in METHODS}
    nees = metrics.nees(a["ekf"], a["cov"], a["truth"])
    # consecutive samples are strongly correlated: the bounds use one independent sample per
    # camera frame interval... conservatively per second of driving
    n_ind = max(1, int(a["t"][-1] - a["t"][0]))
    lo, hi = metrics.nees_bounds(n_ind)
    out["ekf"].update(nees_mean=float(nees.mean()), nees_bounds_95=[lo, hi], nees_independent_samples=n_ind)
    out["duration_s"] = float(a["t"][-1] - a["t"][0])
    out["distance_m"] = float(np.sum(np.hypot(*np.diff(a["truth"][:, :2], axis=0).T)))
    out["frames"], out["lines_detected"] = trace.frames, trace.lines
    out["ekf_counters"] = {k: v for k, v in trace.ekf_status.items() if isinstance(v, int)}
    if a["in_zone"].any():
        out["zone_time_s"] = float(a["in_zone"].sum() / 50.0)
        for m in METHODS:
            out[m]["recovery_to_0.10m_s"] = recovery_s(a, m, 0.10)
    return out


def setup_from_deploy(path: str | Path, seed: int | None = None, profile: str | None = None) -> tuple[Setup, Models]:
    """The experiment on a deployment's nodes and settings, in the world of its [world] profile: Karel starts
    at (1.5, 1.5, 0°) with the EKF told so, the humanoid stands aside."""
    dep = Deployment.load(path)
    seed = dep.run.seed if seed is None else seed
    dep = deployment(dep, seed, profile, scenario="", services={
        "world": {"karel_start": [1.5, 1.5, 0.0], "humanoid_start": [9.5, 6.5, 0.0]},
        "karel_ekf": {"filter": {"initial_x_m": 1.5, "initial_y_m": 1.5, "initial_theta_deg": 0.0}}})
    return Setup(deploy=dep, seed=seed, profile=profile_name(dep)), dep.model


def figures(results: dict) -> dict[str, float]:
    """The headline figures under stable names (``ekf.position_rmse_m``, ...), from the normal run."""
    r = results["normal"]
    out = {f"{m}.{k}": r[m][k] for m in METHODS for k in ("position_rmse_m", "position_max_m", "heading_rmse_deg")}
    out["ekf.nees_mean"] = r["ekf"]["nees_mean"]
    out["ekf.nees_bound_low"], out["ekf.nees_bound_high"] = r["ekf"]["nees_bounds_95"]
    out["ekf.over_odometry"] = r["ekf"]["position_rmse_m"] / r["odometry"]["position_rmse_m"]
    out["disturbed.ekf.position_rmse_m"] = results["disturbed"]["ekf"]["position_rmse_m"]
    out["disturbed.ekf.position_max_m"] = results["disturbed"]["ekf"]["position_max_m"]
    return out


def run(out: str | Path, deploy: str | Path = "deploy/sim.toml", seed: int | None = None,
        max_duration_s: float | None = None, profile: str | None = None) -> dict:
    """Both runs, figures, tables and recordings into ``out``; returns the metrics."""
    from experiments import report

    out = Path(out)
    setup, models = setup_from_deploy(deploy, seed, profile)        # a wrong setting stops before any output
    out.mkdir(parents=True, exist_ok=True)
    if max_duration_s is not None:
        setup = replace(setup, max_duration_s=max_duration_s)
    results, arrays = {}, {}
    for run_name, disturbed in (("normal", False), ("disturbed", True)):
        with recording(out / f"localization-{run_name}.rrd", f"localization-{run_name}-{setup.profile}-{setup.seed}", models,
                       floor_area(models)) as log_to:
            trace = simulate(setup, models, disturbed, log_to)
        results[run_name] = evaluate(trace)
        arrays[run_name] = trace.arrays()

    zone = (*setup.zone_centre_m, setup.zone_radius_m)
    for run_name, a in arrays.items():
        series = {"truth": a["truth"][:, :2], "ekf": a["ekf"][:, :2], "geometric": a["geometric"][:, :2],
                  "odometry": a["odometry"][:, :2]}
        report.paths_figure(out / f"localization-{run_name}-map.png",
                            f"Karel's localization, {run_name} run ({setup.profile}, seed {setup.seed})", series, floor=models.floor,
                            zone=zone if run_name == "disturbed" else None,
                            styles={"truth": "-", "ekf": "--", "geometric": ":", "odometry": "-."})
        errs = {m: metrics.errors(a[m], a["truth"])[0] for m in METHODS}
        report.error_figure(out / f"localization-{run_name}-error.png",
                            f"Position error against time, {run_name} run", a["t"] - a["t"][0], errs,
                            shade=a["in_zone"], log=True)
    header = ["run", "method", "position RMSE (m)", "max (m)", "final (m)", "heading RMSE (°)",
              "back under 0.10 m after the zone (s)"]
    rows = [[r, m, res[m]["position_rmse_m"], res[m]["position_max_m"], res[m]["position_final_m"],
             res[m]["heading_rmse_deg"], res[m].get("recovery_to_0.10m_s")]
            for r, res in results.items() for m in METHODS]
    ekf = results["normal"]["ekf"]
    notes = [f"Profile {setup.profile}, seed {setup.seed}; {results['normal']['distance_m']:.1f} m driven in {results['normal']['duration_s']:.0f} s; "
             f"{results['normal']['frames']} camera frames, {results['normal']['lines_detected']} floor lines detected.",
             f"EKF average NEES {ekf['nees_mean']:.2f} (95% bounds {ekf['nees_bounds_95'][0]:.2f}–"
             f"{ekf['nees_bounds_95'][1]:.2f} for {ekf['nees_independent_samples']} independent samples, one per second).",
             f"Disturbed run: wheel slip variance x{setup.zone_variance_factor:g} within {setup.zone_radius_m} m of "
             f"{setup.zone_centre_m}, {results['disturbed'].get('zone_time_s', 0):.1f} s inside the zone."]
    results = {"profile": setup.profile, "seed": setup.seed, "figures": figures(results), **results}
    report.write_tables(out, "localization-metrics", header, rows, results, notes)
    return results
