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
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tandem.trials import launch, score  # noqa: E402


def one_run(scenario: str, seed: int, profile: str, port: int, out: str, max_s: float, deploy: str,
            goal_radius_m: float) -> dict:
    """One mission (tandem trials' ``launch``), scored as a trial is (``score``)."""
    run_id = f"{Path(scenario).stem}-{profile}-s{seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    wall_s = launch(ROOT / deploy, (ROOT / scenario).resolve(), profile, seed, port, ROOT / out, run_id, max_s)
    r = score(ROOT / out / run_id, seed, wall_s, SimpleNamespace(goal_radius_m=goal_radius_m, visibility=0.95,
                                                                 max_seconds=max_s))
    return {"scenario": Path(scenario).stem, "seed": seed, "profile": profile, "run": run_id,
            "goal_reached": r["goal_reached"], "reason": r["failure_reason"] if not r["goal_reached"] else "",
            "time_to_goal_s": r["time_to_goal_s"], "time_over_nominal": r["time_over_nominal"],
            "final_position_error_m": r["final_error_m"], "final_heading_error_deg": r["final_heading_error_deg"],
            "visibility_held_fraction": r["visibility_held"], "marker_detected_fraction": r["marker_detected"],
            "replans": r["replans"], "restarts": r["restarts"], "wall_s": wall_s}


def table(rows: list[dict]) -> str:
    def f(v, fmt):
        return "–" if v is None else format(v, fmt)

    def pct(v):
        return "–" if v is None else f"{100 * v:.1f} %"

    out = ["| scenario | seed | goal reached | time to goal (s) | × nominal | final error (m / °) | visibility held |"
           " marker detected | re-plans | restarts |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        vis, seen = pct(r["visibility_held_fraction"]), pct(r.get("marker_detected_fraction"))
        out.append(f"| {r['scenario']} | {r['seed']} | {'yes' if r['goal_reached'] else 'no: ' + r['reason']}"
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
