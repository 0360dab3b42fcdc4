"""The run summary: distance driven and estimate errors, from a run's bus log."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from shared import codec
from shared.buslog import read_run_log
from shared.config import read_toml
from shared.errors import DecodeError
from shared.keys import Keys
from shared.tracks import PoseTrack

SCORED = {"karel_pose": "truth_karel", "karel_pose_odom": "truth_karel", "karel_pose_geometric": "truth_karel",
          "humanoid_pose": "truth_humanoid", "humanoid_pose_geometric": "truth_humanoid"}


def summarize(run_dir: str | Path, namespace: str = "tandem") -> dict:
    run_dir = Path(run_dir)
    keys = Keys(namespace)
    truth = {"truth_karel": PoseTrack(horizon=10**7), "truth_humanoid": PoseTrack(horizon=10**7)}
    estimates: dict[str, list[tuple[int, np.ndarray]]] = {}
    statuses = []
    markers: list[tuple[int, bool]] = []          # (stamp, found) of every frame's marker detection
    counts: dict[str, int] = {}
    bad = 0
    for key, payload, _, _ in read_run_log(run_dir):
        name = keys.name_of(key) or key
        counts[name] = counts.get(name, 0) + 1
        if name not in truth and name not in SCORED and name not in ("executor_status", "marker"):
            continue
        try:
            msg = codec.decode(payload)
        except DecodeError:
            bad += 1
            continue
        if name == "executor_status":
            statuses.append(msg)
        elif name == "marker":
            markers.append((msg.stamp_ns, bool(msg["found"])))
        elif name in truth:
            truth[name].add(msg.stamp_ns, msg["pose"])
        else:
            estimates.setdefault(name, []).append((msg.stamp_ns, msg["pose"]))
    out: dict = {"run": run_dir.name, "messages": counts, "undecodable": bad}
    for name, track in truth.items():
        poses = np.array(track.poses)
        if len(poses) > 1:
            out[f"{name}_distance_m"] = float(np.sum(np.hypot(*np.diff(poses[:, :2], axis=0).T)))
            out[f"{name}_duration_s"] = (track.stamps[-1] - track.stamps[0]) * 1e-9
    for name, series in estimates.items():
        errs = []
        for stamp, pose in series:
            t = truth[SCORED[name]].at(stamp)
            if t is not None:
                errs.append(math.hypot(pose[0] - t[0], pose[1] - t[1]))
        if errs:
            e = np.array(errs)
            out[f"{name}_error_m"] = {"rmse": float(np.sqrt(np.mean(e ** 2))), "max": float(e.max()),
                                      "final": float(e[-1]), "samples": len(e)}
    config = read_toml(run_dir / "config.toml") if (run_dir / "config.toml").exists() else {}
    scenario = config.get("run", {}).get("scenario", "")
    if scenario:
        out["scenario"] = score_scenario(scenario, truth, statuses, markers)
    launcher = run_dir / "launcher.json"
    if launcher.exists():
        out["restarts"] = {n: v["restarts"] for n, v in json.loads(launcher.read_text())["services"].items()}
    (run_dir / "summary.json").write_text(json.dumps(out, indent=2))
    return out


def score_scenario(path: str, truth: dict[str, PoseTrack], statuses: list,
                   markers: list[tuple[int, bool]] = ()) -> dict:
    """Time to goal, re-plans, final errors, how often the visibility constraints held on the true poses, and
    in how many of the mission's frames vision really found the marker."""
    from services.planner.check import VISIBILITY, configuration_problems  # the planner's independent checker
    from services.planner.scenario import Pose, load_scenario

    sc = load_scenario(path)
    out: dict = {"name": sc.name}
    running = [s for s in statuses if s.body["state"] == "running"]
    ended = [s for s in statuses if s.body["state"] in ("done", "failed")]
    last = statuses[-1] if statuses else None
    if last is not None:
        f = last.body["fields"] if isinstance(last.body["fields"], dict) else {}
        out.update(state=last.body["state"], reason=f.get("reason", ""), replans=f.get("replans", 0))
    t0 = running[0].stamp_ns if running else None
    t1 = ended[0].stamp_ns if ended else None
    if t0 is not None and t1 is not None:
        out["time_to_goal_s"] = (t1 - t0) * 1e-9
    # the nominal duration: the first plan that reaches the goal (not a bridge), under the command model, and
    # the time spent before it (the bridge's nominal only guesses the walk beyond it)
    full = next((s for s in running if isinstance(s.body["fields"], dict) and not s.body["fields"].get("bridge")
                 and s.body["fields"].get("time_left_s")), None)
    if full is not None:
        out["nominal_s"] = (full.stamp_ns - t0) * 1e-9 + float(full.body["fields"]["time_left_s"])
        if "time_to_goal_s" in out:
            out["time_over_nominal"] = out["time_to_goal_s"] / out["nominal_s"]
    hum, kar = truth["truth_humanoid"], truth["truth_karel"]
    if hum.poses:
        g = sc.humanoid_goal
        final = hum.poses[-1]
        out["final_position_error_m"] = math.hypot(final[0] - g.x_m, final[1] - g.y_m)
        out["final_heading_error_deg"] = abs(math.degrees(math.atan2(math.sin(final[2] - math.radians(g.theta_deg)),
                                                                     math.cos(final[2] - math.radians(g.theta_deg)))))
    checked = held = 0
    broken: dict[str, int] = {}
    path = []                            # the humanoid's true path during the mission (x, y), for maps of trials
    for i in range(0, len(hum.stamps), 10):
        stamp = hum.stamps[i]
        if t0 is not None and stamp < t0 or t1 is not None and stamp > t1:
            continue
        path.append([round(float(hum.poses[i][0]), 3), round(float(hum.poses[i][1]), 3)])
        k = kar.at(stamp)
        if k is None:
            continue
        h = hum.poses[i]
        problems = [p for p in configuration_problems(sc.world, sc.params, Pose.from_rad(*h), Pose.from_rad(*k))
                    if p.kind in VISIBILITY]
        checked += 1
        held += not problems
        for p in problems:
            broken[p.kind] = broken.get(p.kind, 0) + 1
    during = [found for stamp, found in markers if (t0 is None or stamp >= t0) and (t1 is None or stamp <= t1)]
    if during:
        out["marker_detected_fraction"] = sum(during) / len(during)
        out["marker_frames"] = len(during)
    out["humanoid_path"] = path
    if checked:
        out["visibility_held_fraction"] = held / checked
        out["visibility_broken"] = broken
        out["visibility_samples"] = checked
    return out


def format_summary(s: dict, run_dir: Path) -> str:
    lines = [f"run {s['run']}"]
    if "truth_karel_distance_m" in s:
        lines.append(f"  Karel drove {s['truth_karel_distance_m']:.2f} m in {s['truth_karel_duration_s']:.1f} s")
    if "truth_humanoid_distance_m" in s:
        lines.append(f"  humanoid walked {s['truth_humanoid_distance_m']:.2f} m")
    for name in SCORED:
        if f"{name}_error_m" in s:
            e = s[f"{name}_error_m"]
            lines.append(f"  {name:24s} position error: rmse {e['rmse']:.3f} m, max {e['max']:.3f} m, final {e['final']:.3f} m")
    sc = s.get("scenario")
    if sc:
        lines.append(f"  {sc['name']}: {sc.get('state', '?')}" + (f" ({sc['reason']})" if sc.get("reason") else "")
                     + (f" in {sc['time_to_goal_s']:.0f} s" if "time_to_goal_s" in sc else "")
                     + (f" ({sc['time_over_nominal']:.2f}× the plan's nominal {sc['nominal_s']:.0f} s)"
                        if "time_over_nominal" in sc else "")
                     + f", {sc.get('replans', 0)} re-plans")
        if "final_position_error_m" in sc:
            lines.append(f"  humanoid final error: {sc['final_position_error_m']:.3f} m, {sc['final_heading_error_deg']:.1f}°")
        if "visibility_held_fraction" in sc:
            lines.append(f"  visibility constraints held on the true poses {100 * sc['visibility_held_fraction']:.1f}% "
                         f"of the run {sc['visibility_broken'] or ''}")
        if "marker_detected_fraction" in sc:
            lines.append(f"  marker detected in {100 * sc['marker_detected_fraction']:.1f}% of the mission's "
                         f"{sc['marker_frames']} frames")
    if s.get("restarts"):
        lines.append(f"  restarts: {sum(s['restarts'].values())}")
    return "\n".join(lines)


# the page the web viewer serves, pointed at the recording it streams (rerun 0.41: http 9090, gRPC 9876)
WEB_VIEWER_URL = "http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A9876%2Fproxy"


def rerun_cli() -> str:
    """The rerun command beside this Python (the venv's), else the one on the PATH."""
    local = Path(sys.executable).parent / "rerun"
    return str(local) if local.exists() else "rerun"


def where_lines(run_dir: Path) -> list[str]:
    """Where a run went and how to look at it, with absolute paths (any directory, any machine)."""
    run_dir = Path(run_dir).resolve()
    viewer = rerun_cli()
    rrd = run_dir / "run.rrd"
    lines = [f"run folder: {run_dir}" + (" (summary.json, bus.mcap, run.rrd)" if rrd.exists() else "")]
    if rrd.exists():
        lines += [f"view it:    {viewer} {rrd}",
                  f"no display: {viewer} {rrd} --web-viewer   then open {WEB_VIEWER_URL} "
                  "(from another machine: ssh -L 9090:localhost:9090 -L 9876:localhost:9876 this-host)"]
    return lines
