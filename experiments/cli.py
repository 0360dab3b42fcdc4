"""tandem experiment: the thesis's experiments in simulation, and their table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from shared.cliparse import Parser


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="tandem experiment", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="name", required=True, metavar="EXPERIMENT")
    what = {"localization": "Karel's EKF against odometry and the geometric baseline (figures, metrics, recordings)",
            "humanoid": "the humanoid's Kalman filter against the geometric baseline (figures, metrics, recordings)",
            "consistency": "the filters' NEES over independent seeds (Monte Carlo), against the bounds for that many runs"}
    for name, text in what.items():
        sp = sub.add_parser(name, help=text, description=text)
        sp.add_argument("--out", required=True, help="folder for the figures, tables and recordings")
        sp.add_argument("--deploy", default="deploy/sim.toml", help="deploy file: the models, noise and filter tuning")
        sp.add_argument("--profile", default=None,
                        help="the simulated world: ideal, realistic or a profile file (default: the deploy file's [world])")
        if name == "consistency":
            sp.add_argument("--seeds", type=int, nargs="+", default=[11, 12, 13, 14, 15], help="the seeds to run")
            sp.add_argument("--jobs", type=int, default=1, help="seeds run in parallel")
        else:
            sp.add_argument("--seed", type=int, default=None, help="the world's seed (default: the deploy file's [run] seed)")
    sp = sub.add_parser("table", help="both profiles' headline figures side by side, from the results folder")
    sp.add_argument("--results", default="docs/results", help="folder the experiments wrote to")
    sp.add_argument("--out", default=None, help="also write the table (Markdown) to this file")
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    if args.name == "table":
        from experiments.table import table

        text = table(Path(args.results))
        print(text)
        if args.out:
            Path(args.out).write_text(text + "\n")
        return 0
    if args.name == "consistency":
        from experiments.consistency import run as consistency

        results = consistency(args.out, args.deploy, args.seeds, profile=args.profile, jobs=args.jobs)
        print(json.dumps(results["figures"], indent=2))
        print(f"table in {args.out}")
        return 0
    if args.name == "localization":
        from experiments.localization import run
    else:
        from experiments.humanoid import run
    results = run(args.out, args.deploy, args.seed, profile=args.profile)
    print(json.dumps(results, indent=2))
    print(f"figures, tables and recordings in {args.out}")
    return 0
