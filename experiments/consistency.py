"""Monte Carlo consistency: each filter's NEES averaged over independent seeds.

One run cannot test a filter's consistency against bounds: its errors are
correlated over tens of seconds (a calibration residual, Karel's slowly
varying pose error under the humanoid's), so a run of 300 s holds far fewer
than 300 independent samples, and bounds for "one sample per second" are far
too narrow. Over N independent runs (seeds: a new world, camera draw and
noise each) the time-averaged NEES of each run has the mean d (the state's
3 dof) and a variance at most that of one sample (2d), so the average over
the runs (the ANEES, Bar-Shalom et al., *Estimation with Applications to
Tracking and Navigation*, §5.4.2) lies inside χ²(N·d)/N's two-sided 95 %
interval at least 95 % of the time for a consistent filter: these bounds
are conservative, never too narrow.

Runs the normal localization run (experiments/localization.py) and both
humanoid runs (experiments/humanoid.py) on each seed, without recordings or
figures, in ``--jobs`` processes; writes ``consistency-metrics.{md,json}``
with the figures under the names of the single-run experiments
(``ekf.nees_mean``, ``humanoid.still.kf.relative_nees_mean``, ...).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from experiments import humanoid, localization, metrics, report

# figure name -> (experiment, run, the evaluate() entry)
FIGURES = {
    "ekf.nees_mean": ("localization", "normal", ("ekf", "nees_mean")),
    "humanoid.still.kf.relative_nees_mean": ("humanoid", "still", ("kf", "relative_nees_mean")),
    "humanoid.still.kf.nees_mean": ("humanoid", "still", ("kf", "nees_mean")),
    "humanoid.follow.kf.relative_nees_mean": ("humanoid", "follow", ("kf", "relative_nees_mean")),
    "humanoid.follow.kf.nees_mean": ("humanoid", "follow", ("kf", "nees_mean")),
}


def one_seed(deploy: str, seed: int, profile: str | None) -> dict:
    """The evaluate() results of every run on one seed: {"localization": {"normal": ...}, "humanoid": {...}}."""
    setup, models = localization.setup_from_deploy(deploy, seed, profile)
    out = {"localization": {"normal": localization.evaluate(localization.simulate(setup, models, False))}}
    setup, models = humanoid.setup_from_deploy(deploy, seed, profile)
    out["humanoid"] = {name: humanoid.evaluate(humanoid.simulate(setup, models, name))
                       for name in humanoid.PROGRAMMES}
    return out


def summarize(per_seed: dict[int, dict]) -> dict:
    """Each figure's per-seed values, their average and the 95 % bounds for that many runs."""
    n = len(per_seed)
    lo, hi = metrics.nees_bounds(n)
    figures, rows = {}, []
    for name, (exp, run_name, (group, key)) in FIGURES.items():
        values = [per_seed[s][exp][run_name][group][key] for s in sorted(per_seed)]
        mean = float(np.mean(values))
        figures[name] = mean
        bound = name.rsplit("_mean", 1)[0].rsplit(".", 1)[0]         # ekf.nees_mean -> ekf
        figures[f"{bound}.nees_bound_low"], figures[f"{bound}.nees_bound_high"] = lo, hi
        rows.append([name, *values, mean, "yes" if lo <= mean <= hi else "no"])
    return {"seeds": sorted(per_seed), "runs": n, "bounds_95": [lo, hi], "figures": figures, "rows": rows}


def run(out: str | Path, deploy: str | Path = "deploy/sim.toml", seeds: list[int] | None = None,
        profile: str | None = None, jobs: int = 1) -> dict:
    """Every seed's runs, then the table; returns the metrics."""
    seeds = list(seeds or [11, 12, 13, 14, 15])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {s: pool.submit(one_seed, str(deploy), s, profile) for s in seeds}
        per_seed = {s: f.result() for s, f in futures.items()}
    result = summarize(per_seed)
    setup, _ = localization.setup_from_deploy(deploy, seeds[0], profile)
    result["profile"] = setup.profile
    header = ["figure", *(f"seed {s}" for s in result["seeds"]), "average", "inside the bounds"]
    lo, hi = result["bounds_95"]
    notes = [f"Profile {setup.profile}; average NEES (3 dof) of each run, then over the {result['runs']} seeds. "
             f"95 % bounds for {result['runs']} independent runs: {lo:.2f}–{hi:.2f} (conservative: a run's "
             "time average varies less than one sample)."]
    report.write_tables(out, "consistency-metrics", header, result["rows"],
                        {**result, "per_seed": {str(s): v for s, v in per_seed.items()}}, notes)
    return result
