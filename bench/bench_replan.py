"""Re-plan latency of the planner service: what the executor waits for when it stops to re-plan.

Run: ``python bench/bench_replan.py [--samples 40] [--seed 1]``. For each thesis scenario it builds the
planner service's problems as the service does at start (every tier, the heuristics towards the scenario's
goal pinned: ``PlannerNode.start``), plans the whole mission once under the scenario's own rules (the service's
first answer from the start may be a bridge of a few steps), then answers re-plan requests from starts along
that path (evenly spread, both robots moved by a drift of 2 cm and 3°, as the executor's drift check sees
them) through the service's own request path for a re-plan (``services.planner.node.answer`` with a plan
in force: tiers, weighted A*, start snap, bridges, Karel's following). Prints the heuristic build once and
the re-plan wall (and CPU) time's median, p95 and maximum (target p95 ≤ 0.3 s, wall), the answers by tier, and
what the independent checker finds in the plans (under the rules of the tier that answered; none expected).
``--weight 1`` re-plans with plain A* (optimal), as before weighted re-plans (docs/planner.md §11).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.planner.check import check_plan  # noqa: E402
from services.planner.config import PlannerServiceConfig  # noqa: E402
from services.planner.node import SCENARIO_TIER, answer, tiers  # noqa: E402
from services.planner.planner import Problem, plan  # noqa: E402
from services.planner.result import PlanResult  # noqa: E402
from services.planner.scenario import Pose, load_scenario  # noqa: E402
from shared.messages import PlanRequest  # noqa: E402

TARGET_P95_S = 0.3
# what a plan of the scenario's or the recovery tier may do that the checker flags (docs/planner.md §11): end
# short of the goal, its cost the whole path's (a bridge), and start off the estimate's nearest lattice pose (a
# moved start)
LOOSER_TIERS_MAY = {"goal", "cost", "start"}


def rad(p) -> np.ndarray:
    return np.array([p[0], p[1], math.radians(p[2])])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=40)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--slow", type=float, default=None, help="also print each re-plan slower than this (s)")
    ap.add_argument("--weight", type=float, default=PlannerServiceConfig.replan_weight,
                    help="the re-plans' weight (the service's replan_weight; 1: optimal re-plans)")
    ap.add_argument("scenarios", nargs="*", default=["deploy/scenarios/scenario1.toml",
                                                     "deploy/scenarios/scenario2.toml"])
    args = ap.parse_args()
    cfg, rng, ok = PlannerServiceConfig(replan_weight=args.weight), np.random.default_rng(args.seed), True
    for path in args.scenarios:
        sc = load_scenario(path)
        problems = [Problem(sc.world, p) for p in tiers(sc.params, cfg)]
        t0 = time.perf_counter()
        for problem in problems:
            problem.pin(sc.humanoid_goal, cfg.heuristic)
        built = time.perf_counter() - t0
        goal = rad(sc.humanoid_goal.as_list())
        first = plan(problems[SCENARIO_TIER], sc.humanoid_start, sc.karel_start, sc.humanoid_goal).to_json()
        steps = first["steps"]
        picks = np.linspace(0, len(steps) - 2, args.samples).round().astype(int)
        times, cpu, statuses, costs, by_tier, flagged = [], [], {}, [], {}, []
        for i in picks:
            drift = [rng.normal(0, 0.02 / math.sqrt(2), 2).tolist() + [rng.normal(0, 3.0)] for _ in range(2)]
            h = rad(np.add(steps[i]["humanoid"], drift[0]))
            k = rad(np.add(steps[i]["karel"], drift[1]))
            t0, c0 = time.perf_counter(), time.process_time()
            reply = answer(PlanRequest(stamp_ns=0, humanoid_start=h, karel_start=k, humanoid_goal=goal), {},
                           problems, cfg, replan=True)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            statuses[reply["status"]] = statuses.get(reply["status"], 0) + 1
            costs.append(reply.get("cost"))
            by_tier[reply.get("tier")] = by_tier.get(reply.get("tier"), 0) + 1
            if reply["status"] == "ok":                  # the independent checker, under the answering tier's rules
                tier = reply["tier"]
                flagged += [v for v in check_plan(sc.world, problems[tier - 1].params, PlanResult.from_json(reply),
                                                  Pose.from_rad(*h), Pose.from_rad(*k), sc.humanoid_goal)
                            if tier <= SCENARIO_TIER or v.kind not in LOOSER_TIERS_MAY]
            if args.slow is not None and times[-1] > args.slow:
                print(f"  step {i}: {times[-1]:.3f} s, {reply['status']}, {reply.get('expansions')} expansions "
                      f"in the last search, {reply.get('reason', '')}")
        p50, p95, worst = np.percentile(times, 50), np.percentile(times, 95), max(times)
        ok &= p95 <= TARGET_P95_S
        print(f"{sc.name}: heuristics of {len(problems)} tiers built once in {built:.2f} s; first plan "
              f"{first['seconds']:.2f} s, {len(steps)} steps; {len(times)} re-plans from drifted starts along it: "
              f"median {p50:.3f} s, p95 {p95:.3f} s, max {worst:.3f} s (target p95 ≤ {TARGET_P95_S} s; CPU time median "
              f"{np.percentile(cpu, 50):.3f} s, p95 {np.percentile(cpu, 95):.3f} s, max {max(cpu):.3f} s); {statuses}, by tier {by_tier}; "
              f"weight {args.weight:g}, the plans' costs summed {sum(c for c in costs if c is not None):.4f}; "
              f"the checker's violations {len(flagged)}{': ' + '; '.join(flagged[:3]) if flagged else ''}")
        ok &= not flagged
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
