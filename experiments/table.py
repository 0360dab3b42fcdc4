"""``tandem experiment table``: both profiles' headline figures side by side, with the thesis's and the targets.

Reads ``docs/results/<profile>/{localization,humanoid,consistency}/*-metrics.json``
(written by ``make experiments``) and prints a Markdown table; ``--out FILE`` also
writes it (the README's results table is that file's content).
"""

from __future__ import annotations

import json
from pathlib import Path

# (figure name, what, unit scale, unit, the thesis's figure, the target on the realistic profile)
ROWS = [
    ("ekf.position_rmse_m", "Karel EKF position RMSE", 100, "cm", "≈ 10–35 cm (geometric up to 0.35 m, fig. 4.7)", "≤ 5 cm"),
    ("ekf.over_odometry", "Karel EKF / odometry RMSE", 1, "", "–", "≤ 0.2"),
    ("ekf.nees_mean", "Karel EKF average NEES", 1, "", "–", "inside the bounds"),
    ("geometric.position_rmse_m", "Karel geometric correction RMSE", 100, "cm", "up to 35 cm", "–"),
    ("odometry.position_rmse_m", "Karel odometry RMSE", 100, "cm", "diverges", "–"),
    ("humanoid.still.kf.relative_rmse_m", "humanoid KF relative RMSE, still", 100, "cm", "error axes 0.4–0.5 m", "≤ 3 cm"),
    ("humanoid.still.kf.over_geometric", "humanoid KF / geometric, still", 1, "", "–", "≤ 0.7"),
    ("humanoid.still.kf.relative_heading_rmse_deg", "humanoid KF heading RMSE, still", 1, "°", "–", "≤ 5°"),
    ("humanoid.still.kf.relative_nees_mean", "humanoid KF relative NEES, still", 1, "", "–", "inside the bounds"),
    ("humanoid.still.kf.nees_mean", "humanoid KF world NEES, still", 1, "", "–", "inside the bounds"),
    ("humanoid.follow.kf.relative_rmse_m", "humanoid KF relative RMSE, follow", 100, "cm", "–", "≤ 3 cm"),
    ("humanoid.follow.kf.over_geometric", "humanoid KF / geometric, follow", 1, "", "–", "≤ 0.7"),
    ("humanoid.follow.kf.relative_heading_rmse_deg", "humanoid KF heading RMSE, follow", 1, "°", "–", "≤ 5°"),
    ("humanoid.follow.kf.relative_nees_mean", "humanoid KF relative NEES, follow", 1, "", "–", "inside the bounds"),
    ("humanoid.follow.kf.nees_mean", "humanoid KF world NEES, follow", 1, "", "–", "inside the bounds"),
    ("humanoid.follow.marker_detected_when_visible", "marker detected (face within 60°, in the image), follow",
     100, "%", "–", "≥ 95 %"),
]
BOUNDS = {"ekf.nees_mean": "ekf.nees_bound", "humanoid.still.kf.nees_mean": "humanoid.still.kf.nees_bound",
          "humanoid.still.kf.relative_nees_mean": "humanoid.still.kf.nees_bound",
          "humanoid.follow.kf.nees_mean": "humanoid.follow.kf.nees_bound",
          "humanoid.follow.kf.relative_nees_mean": "humanoid.follow.kf.nees_bound"}


def figures(results: Path, profile: str) -> tuple[dict, str]:
    """The profile's figures; the NEES from the Monte Carlo over seeds (consistency) where it was run."""
    out, seeds = {}, {}
    for exp in ("localization", "humanoid", "consistency"):
        path = results / profile / exp / f"{exp}-metrics.json"
        if path.exists():
            data = json.loads(path.read_text())
            out.update(data.get("figures", {}))
            seeds[exp] = data["seed"] if "seed" in data else " ".join(map(str, data.get("seeds", [])))
    return out, ", ".join(f"{k} {v}" for k, v in seeds.items())


def cell(figs: dict, name: str, scale: float, unit: str) -> str:
    v = figs.get(name)
    if v is None:
        return "–"
    text = f"{v * scale:.3g}" + (f" {unit}" if unit and unit != "°" else unit)
    if name in BOUNDS and f"{BOUNDS[name]}_low" in figs:
        text += f" ({figs[BOUNDS[name] + '_low']:.2f}–{figs[BOUNDS[name] + '_high']:.2f})"
    return text


def table(results: Path) -> str:
    ideal, s_i = figures(results, "ideal")
    real, s_r = figures(results, "realistic")
    lines = ["| figure | ideal | realistic | target (realistic) | thesis (real robots) |", "|---|---|---|---|---|"]
    for name, what, scale, unit, thesis, target in ROWS:
        lines.append(f"| {what} | {cell(ideal, name, scale, unit)} | {cell(real, name, scale, unit)} | {target} | {thesis} |")
    lines.append("")
    lines.append(f"Seeds: ideal {s_i or '–'}; realistic {s_r or '–'} (filters tuned on seeds 1–5 only). "
                 "NEES: with consistency seeds, each run's average NEES averaged over those seeds, in brackets "
                 "the 95 % bounds for that many independent runs (`tandem experiment consistency`); otherwise "
                 "one run's, with bounds for one independent sample per second (too narrow: a run's errors "
                 "are correlated over tens of seconds).")
    return "\n".join(lines)
