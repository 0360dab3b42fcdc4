"""A whole mission in one process: what the planner's re-plans cost the team, deterministically.

Run: ``python bench/bench_mission.py [--scenario 1 2] [--profile ideal [realistic]] [--seeds 1 [2]]
[--max-s 600] [--weight W]`` (by default both scenarios, ideal world, seed 1: a minute or two; the
comparison in docs/planner.md §11 ran ``--profile ideal realistic --seeds 1 2``). Each mission runs the
deployed nodes of ``deploy/sim.toml`` (``deploy/sim-ideal.toml`` for the ideal profile) on the LocalBus's
simulated clock (experiments/deployed.py: world, wheels, camera, vision, both filters, IR, planner,
executor) until the executor says done or failed. It is scored as a trial is
(``tandem.summary.score_scenario``: time to goal, re-plans, visibility held on the true poses), and prints
the planner's answers: how many came from each tier, and the re-plans' wall and CPU time (median, p95,
max, and the CPU time in all: the simulated clock stands still while the planner plans, where the real
robots would wait that long). The same seed gives the same mission on any machine (the planner's budget
counts expansions); ``--weight 1`` re-plans with plain A* (docs/planner.md §11)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments.deployed import deployed  # noqa: E402
from services.planner import node  # noqa: E402
from services.planner.node import answer  # noqa: E402
from shared import topics  # noqa: E402
from shared.tracks import PoseTrack  # noqa: E402
from tandem.summary import score_scenario  # noqa: E402

NAMES = ["world", "wheels", "camera", "vision", "karel_ekf", "humanoid_kf", "ir", "planner", "executor"]
DEPLOY = {"ideal": "deploy/sim-ideal.toml", "realistic": "deploy/sim.toml"}


def mission(scenario: str, profile: str, seed: int, max_s: float, services: dict | None = None) -> dict:
    """One mission's score and the planner's answer times."""
    bus, nodes = deployed(ROOT / DEPLOY[profile], NAMES, seed=seed, profile=profile, scenario=str(ROOT / scenario),
                          services=services)
    truth = {"truth_karel": PoseTrack(horizon=10**7), "truth_humanoid": PoseTrack(horizon=10**7)}
    statuses, markers = [], []
    bus.tap(topics.TRUTH_KAREL, lambda m: truth["truth_karel"].add(m.stamp_ns, m.pose))
    bus.tap(topics.TRUTH_HUMANOID, lambda m: truth["truth_humanoid"].add(m.stamp_ns, m.pose))
    bus.tap(topics.MARKER, lambda m: markers.append((m.stamp_ns, bool(m.found))))
    bus.tap(topics.EXECUTOR_STATUS, lambda m: statuses.append(
        SimpleNamespace(stamp_ns=m.stamp_ns, body={"state": m.state, "fields": m.fields})))
    answers = []                                 # per request: wall s, CPU s, status, tier, weight, expansions

    def timed(*args, **kwargs):
        t0, c0 = time.perf_counter(), time.process_time()
        out = answer(*args, **kwargs)
        answers.append((time.perf_counter() - t0, time.process_time() - c0, out["status"], out.get("tier"),
                        out.get("weight"), out.get("expansions")))
        return out

    node.answer = timed                        # the planner node's on_request calls the module's answer()
    t0, sim = time.perf_counter(), 0.0
    while sim < max_s and not (statuses and statuses[-1].body["state"] in ("done", "failed")):
        bus.run_for(5.0)
        sim += 5.0
    wall = time.perf_counter() - t0
    node.answer = answer
    score = score_scenario(str(ROOT / scenario), truth, statuses, markers)
    replans = answers[1:] or [(0.0, 0.0, "", None, None, 0)]      # the first answer is the mission's plan
    wall_s, cpu_s = np.array([a[0] for a in replans]), np.array([a[1] for a in replans])
    tiers = {}
    for a in answers:
        tiers[a[3]] = tiers.get(a[3], 0) + 1
    return {"score": score, "wall_s": wall, "answers": answers, "tiers": tiers,
            "planner": dict(nodes["planner"].counters),
            "replan_wall": [float(np.percentile(wall_s, q)) for q in (50, 95, 100)],
            "replan_cpu": [float(np.percentile(cpu_s, q)) for q in (50, 95, 100)],
            "replan_cpu_total": float(cpu_s.sum())}

def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", nargs="*", default=["1", "2"])
    ap.add_argument("--profile", nargs="*", default=["ideal"], choices=sorted(DEPLOY))
    ap.add_argument("--seeds", nargs="*", type=int, default=[1])
    ap.add_argument("--max-s", type=float, default=600.0, help="simulated seconds before a mission is given up")
    ap.add_argument("--weight", type=float, default=None,
                    help="the planner's replan_weight (default: the deploy file's; 1: optimal re-plans)")
    args = ap.parse_args()
    services = None if args.weight is None else {"planner": {"replan_weight": args.weight}}
    for name in args.scenario:
        scenario = f"deploy/scenarios/scenario{name}.toml"
        for profile in args.profile:
            for seed in args.seeds:
                r = mission(scenario, profile, seed, args.max_s, services)
                s = r["score"]
                vis = s.get("visibility_held_fraction")
                print(f"scenario{name} {profile} seed {seed}: {s.get('state')} {s.get('reason', '')}, "
                      f"time to goal {s.get('time_to_goal_s', float('nan')):.1f} s, re-plans {s.get('replans')}, "
                      f"visibility held {100 * (vis or 0):.1f} % {s.get('visibility_broken', {})}, final error "
                      f"{s.get('final_position_error_m', float('nan')):.3f} m; the planner's {len(r['answers'])} "
                      f"answers by tier {r['tiers']}, re-plans' wall median / p95 / max "
                      f"{' / '.join(f'{t:.3f}' for t in r['replan_wall'])} s, CPU "
                      f"{' / '.join(f'{t:.3f}' for t in r['replan_cpu'])} s, {r['replan_cpu_total']:.2f} s in all; "
                      f"the run took {r['wall_s']:.0f} s",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
