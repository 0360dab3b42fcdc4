"""The thesis scenarios end to end in simulation, every service its own process, over seeds.

For each scenario and seed: ``tandem launch deploy/sim.toml --scenario ...
--profile P`` with ``[run] seed`` set, until the executor reports the mission
done or failed, then the run summary: goal reached, time to goal, re-plans,
the humanoid's final error against the goal, how often the visibility
constraints held on the true poses, in how many of the mission's frames vision
found the marker, restarts. A goal counts as reached when
the executor reports the mission done *and* the humanoid's true final position
is within ``--goal-radius-m`` of the goal (an estimate that drifted can make
the executor stop elsewhere). Prints a Markdown table and writes it with the
rows as JSON.

    .venv/bin/python bench/run_scenarios.py [--seeds 11 12 13 14 15] [--profile realistic]
        [--jobs 2] [--out recordings] [--table FILE.md] [--goal-radius-m 0.10] [scenario ...]

Runs in parallel (``--jobs``) use their own loopback hub ports.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shared.config import dump_toml, read_toml  # noqa: E402
from tandem.summary import summarize  # noqa: E402


def one_run(scenario: str, seed: int, profile: str, port: int, out: str, max_s: float, deploy: str,
            goal_radius_m: float) -> dict:
    run_id = f"{Path(scenario).stem}-{profile}-s{seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    data = read_toml(ROOT / deploy)
    data.setdefault("run", {})["seed"] = seed
    data["run"]["recordings_dir"] = str(ROOT / out)
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:     # no relative paths in it
        fh.write(dump_toml(data))
        path = fh.name
    t0 = time.monotonic()
    log_path = ROOT / out / f"{run_id}.log"         # the launcher's and the services' output, beside the run
    log_path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with log_path.open("w") as log:
            subprocess.run([sys.executable, "-m", "tandem", "launch", path, "--scenario", scenario,
                            "--profile", profile, "--duration", str(max_s), "--run-id", run_id, "--port", str(port)],
                           cwd=ROOT, check=True, stdout=log, stderr=subprocess.STDOUT)
    finally:
        Path(path).unlink(missing_ok=True)
    s = summarize(ROOT / out / run_id)
    sc = s.get("scenario", {})
    done, miss = sc.get("state") == "done", sc.get("final_position_error_m")
    truly = done and miss is not None and miss <= goal_radius_m
    return {"scenario": Path(scenario).stem, "seed": seed, "profile": profile, "run": run_id,
            "goal_reached": truly, "executor_done": done, "state": sc.get("state"),
            "reason": sc.get("reason", "") if not done or truly else f"true pose {miss:.2f} m from the goal",
            "time_to_goal_s": sc.get("time_to_goal_s"), "time_over_nominal": sc.get("time_over_nominal"),
            "final_position_error_m": sc.get("final_position_error_m"),
            "final_heading_error_deg": sc.get("final_heading_error_deg"),
            "visibility_held_fraction": sc.get("visibility_held_fraction"),
            "marker_detected_fraction": sc.get("marker_detected_fraction"), "replans": sc.get("replans"),
            "restarts": sum((s.get("restarts") or {}).values()), "wall_s": time.monotonic() - t0}


def table(rows: list[dict]) -> str:
    def f(v, fmt):
        return "–" if v is None else format(v, fmt)

    def pct(v):
        return "–" if v is None else f"{100 * v:.1f} %"

    out = ["| scenario | seed | goal reached | time to goal (s) | × nominal | final error (m / °) | visibility held |"
           " marker detected | re-plans | restarts |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        vis, seen = pct(r["visibility_held_fraction"]), pct(r.get("marker_detected_fraction"))
        out.append(f"| {r['scenario']} | {r['seed']} | {'yes' if r['goal_reached'] else 'no: ' + (r['reason'] or str(r['state']))}"
                   f" | {f(r['time_to_goal_s'], '.0f')} | {f(r.get('time_over_nominal'), '.2f')}"
                   f" | {f(r['final_position_error_m'], '.3f')} / "
                   f"{f(r['final_heading_error_deg'], '.1f')} | "
                   f"{vis} | {seen} | {r['replans']} | {r['restarts']} |")
    for name in sorted({r["scenario"] for r in rows}):
        mine = [r for r in rows if r["scenario"] == name]
        ok = [r for r in mine if r["goal_reached"] and (r["visibility_held_fraction"] or 0) >= 0.95]
        out.append(f"\n{name}: goal reached with visibility held ≥ 95 % in {len(ok)} of {len(mine)} seeds.")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenarios", nargs="*", default=["deploy/scenarios/scenario1.toml", "deploy/scenarios/scenario2.toml"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[7])
    ap.add_argument("--profile", default="realistic")
    ap.add_argument("--deploy", default="deploy/sim.toml")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--base-port", type=int, default=7600)
    ap.add_argument("--out", default="recordings")
    ap.add_argument("--max-seconds", type=float, default=900.0)
    ap.add_argument("--goal-radius-m", type=float, default=0.10,
                    help="the true final position must be this close to the goal to count as reached")
    ap.add_argument("--table", default=None, help="write the Markdown table here (and the rows beside it as JSON)")
    args = ap.parse_args()
    jobs = [(sc, seed) for sc in args.scenarios for seed in args.seeds]
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(one_run, sc, seed, args.profile, args.base_port + i, args.out, args.max_seconds,
                               args.deploy, args.goal_radius_m) for i, (sc, seed) in enumerate(jobs)]
        rows = []
        for fut in futures:
            rows.append(fut.result())
            print(json.dumps(rows[-1]), flush=True)
    text = table(rows)
    print(text)
    if args.table:
        Path(args.table).write_text(text + "\n")
        Path(args.table).with_suffix(".json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
