"""Benchmark of the planner on the thesis scenarios at the thesis resolution (0.02 m, 30°).

For each scenario: A* with the team heuristic (cold: a fresh process builds the
lattice, the heuristics and searches), then plain A* with the Euclidean
heuristic on the same problem, capped at 10× the team A*'s expansions.
Each run is a separate process, so its peak resident memory is its own.
Prints expansions, wall and CPU seconds, peak memory, cost and the ratio of
expansions. Then, as a check of optimality on the thesis map itself, both
heuristics at 0.1 m, where the Euclidean A* runs to the end: the costs must
agree (there with a goal tolerance of 0.06 m: a point may lie L/√3 = 0.058 m
from the nearest point of the 0.1 m triangular lattice). Usage: ``python bench/bench_planner.py [--repeat N] [--no-coarse]``.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("scenario1", "scenario2")
COARSE_GOAL_TOLERANCE_M = 0.06     # at 0.1 m; the thesis's 0.05 m at the thesis resolution


def run_one(name: str, heuristic: str, max_expansions: int | None, step_m: float | None = None) -> dict:
    """Plan one scenario in this process (on a step_m lattice if given); the figures as a dict."""
    sys.path.insert(0, str(ROOT))
    from services.planner import PlannerParams, Problem, check_plan, load_scenario, plan_scenario

    base = PlannerParams(step_m=step_m, goal_tolerance_m=COARSE_GOAL_TOLERANCE_M) if step_m else None
    scenario = load_scenario(ROOT / "deploy" / "scenarios" / f"{name}.toml", base=base)
    cpu0 = time.process_time()
    result = plan_scenario(scenario, Problem.of(scenario), heuristic=heuristic, max_expansions=max_expansions,
                           max_seconds=600.0)
    cpu = time.process_time() - cpu0
    violations = check_plan(scenario.world, scenario.params, result, scenario.humanoid_start, scenario.karel_start,
                            scenario.humanoid_goal)
    return {"scenario": name, "heuristic": heuristic, "status": result.status, "reason": result.reason,
            "cost": result.cost, "expansions": result.expansions, "seconds": result.seconds, "cpu_seconds": cpu,
            "timing_s": result.timing_s, "steps": result.steps_per_robot(), "violations": len(violations),
            "reopened": result.reopened, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def in_child(name: str, heuristic: str, max_expansions: int | None = None, step_m: float | None = None) -> dict:
    argv = [sys.executable, __file__, "--child", name, heuristic, str(max_expansions or 0), str(step_m or 0)]
    out = subprocess.run(argv, check=True, capture_output=True, text=True, cwd=ROOT).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="cold runs of the team A* per scenario")
    parser.add_argument("--no-coarse", action="store_true", help="skip the 0.1 m optimality cross-check")
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        name, heuristic, cap, step_m = args.child
        print(json.dumps(run_one(name, heuristic, int(cap) or None, float(step_m) or None)))
        return 0
    print(f"planner benchmark, thesis resolution, {args.repeat} cold runs per scenario; "
          f"wall/CPU seconds min and median, peak RSS of the process\n")
    failed = False
    for name in SCENARIOS:
        runs = [in_child(name, "team") for _ in range(args.repeat)]
        team = runs[0]
        walls, cpus = [r["seconds"] for r in runs], [r["cpu_seconds"] for r in runs]
        cap = 10 * team["expansions"]
        euclid = in_child(name, "euclidean", cap)
        finished = euclid["status"] == "ok"
        print(f"{name}")
        print(f"  team A*       {team['status']}, cost {team['cost']:.6f}, {team['expansions']} expansions, "
              f"wall {min(walls):.2f}/{statistics.median(walls):.2f} s, cpu {min(cpus):.2f}/{statistics.median(cpus):.2f} s, "
              f"peak {max(r['peak_rss_mb'] for r in runs):.0f} MB, steps {team['steps']}, "
              f"checker violations {team['violations']}, reopened {team['reopened']}")
        print("                time split (first run): "
              + ", ".join(f"{k} {v:.2f} s" for k, v in team["timing_s"].items()))
        if finished:
            ratio = euclid["expansions"] / team["expansions"]
            print(f"  Euclidean A*  ok, cost {euclid['cost']:.6f}, {euclid['expansions']} expansions, "
                  f"wall {euclid['seconds']:.2f} s, peak {euclid['peak_rss_mb']:.0f} MB")
            print(f"  ratio         {ratio:.1f}× fewer expansions with the team heuristic")
            failed |= ratio < 10 or abs(euclid["cost"] - team["cost"]) > 1e-6
        else:
            print(f"  Euclidean A*  not finished after {euclid['expansions']} expansions "
                  f"({euclid['reason']}), wall {euclid['seconds']:.2f} s, peak {euclid['peak_rss_mb']:.0f} MB")
            print("  ratio         ≥ 10× fewer expansions with the team heuristic")
        failed |= team["status"] != "ok" or team["violations"] > 0
        print()
    if not args.no_coarse:
        print("optimality cross-check at 0.1 m, 30° (Euclidean A* to the end)")
        for name in SCENARIOS:
            team, euclid = in_child(name, "team", step_m=0.1), in_child(name, "euclidean", step_m=0.1)
            agree = team["status"] == euclid["status"] == "ok" and abs(team["cost"] - euclid["cost"]) < 1e-6
            print(f"  {name}: team cost {team['cost']:.6f} in {team['expansions']} expansions, Euclidean "
                  f"{euclid['cost']:.6f} in {euclid['expansions']} ({euclid['seconds']:.1f} s, "
                  f"{euclid['peak_rss_mb']:.0f} MB): {'same cost' if agree else 'DIFFERENT'}")
            failed |= not agree
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
