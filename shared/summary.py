"""The run summary: distance driven and estimate errors, from a run's bus log."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from services.recorder.buslog import read_bus_log
from shared import codec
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
    counts: dict[str, int] = {}
    bad = 0
    for key, payload, _, _ in read_bus_log(run_dir / "bus.mcap"):
        name = keys.name_of(key) or key
        counts[name] = counts.get(name, 0) + 1
        if name not in truth and name not in SCORED:
            continue
        try:
            msg = codec.decode(payload)
        except DecodeError:
            bad += 1
            continue
        if name in truth:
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
    (run_dir / "summary.json").write_text(json.dumps(out, indent=2))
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
    lines.append(f"  open the recording:  .venv/bin/rerun {run_dir / 'run.rrd'}")
    return "\n".join(lines)


def print_summary(run_dir: str | Path) -> None:
    run_dir = Path(run_dir)
    s = summarize(run_dir)
    print(format_summary(s, run_dir))  # the CLI's own output
