"""tandem plan SCENARIO.toml: plan a scenario and print the result (this module prints)."""

from __future__ import annotations

import argparse
import json
import sys

from services.planner.planner import InvalidRequest, Problem, plan_scenario
from services.planner.scenario import load_scenario
from shared.cliparse import Parser
from shared.errors import ConfigError


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="tandem plan", description="Plan the humanoid–Karel team for a scenario "
                                                               "(docs/thesis.md §7).")
    p.add_argument("scenario", help="scenario file, e.g. deploy/scenarios/scenario1.toml")
    p.add_argument("--json", action="store_true", help="print the plan as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="draw the map, both paths, headings and Karel's field of view")
    p.add_argument("--heuristic", choices=("team", "euclidean"), default="team",
                   help="team: exact solo costs-to-go (default); euclidean: the plain baseline")
    p.add_argument("--max-expansions", type=int, default=None, metavar="N",
                   help="give up after N search nodes (default: the planner's budget)")
    p.add_argument("--max-seconds", type=float, default=None, metavar="S",
                   help="give up after S seconds (default: the planner's budget)")
    return p


def main(argv: list[str]) -> int:
    """Exit status: 0 a plan was found, 1 no path, 2 a bad file or request."""
    args = build_parser().parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        result = plan_scenario(scenario, Problem.of(scenario), heuristic=args.heuristic,
                               max_expansions=args.max_expansions, max_seconds=args.max_seconds)
    except (ConfigError, InvalidRequest) as exc:
        print(f"tandem plan: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        counts = result.steps_per_robot()
        print(f"scenario   {scenario.name}")
        print(f"status     {result.status}" + (f": {result.reason}" if result.reason else ""))
        if result.ok:
            print(f"cost       {result.cost:.4f}")
        print(f"expansions {result.expansions}")
        print(f"seconds    {result.seconds:.3f}  (" +
              ", ".join(f"{k} {v:.3f}" for k, v in result.timing_s.items()) + ")")
        print(f"steps      humanoid {counts['humanoid']}, karel {counts['karel']}")
    if args.plot:
        from services.planner.plot import plot_plan

        plot_plan(scenario.world, result, args.plot, scenario.name, scenario.params)
    return 0 if result.ok else 1
