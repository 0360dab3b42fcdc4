"""``tandem experiment NAME --out DIR``: the thesis's experiments in simulation."""

from __future__ import annotations

import argparse
import json


def main(argv: list[str]) -> int:
    if argv[:1] == ["table"]:                 # both profiles' figures side by side
        from experiments.table import main as table_main

        return table_main(argv[1:])
    p = argparse.ArgumentParser(prog="tandem experiment", description=__doc__,
                                epilog="tandem experiment table [--out FILE]: both profiles' figures side by side")
    p.add_argument("name", choices=["localization", "humanoid", "consistency"],
                   help="consistency: the filters' NEES over --seeds (Monte Carlo)")
    p.add_argument("--out", required=True, help="folder for figures, tables and recordings")
    p.add_argument("--deploy", default="deploy/sim.toml", help="models, noise and filter tuning")
    p.add_argument("--seed", type=int, default=None, help="default: the deploy file's [run] seed")
    p.add_argument("--seeds", type=int, nargs="+", default=[11, 12, 13, 14, 15], help="consistency's seeds")
    p.add_argument("--jobs", type=int, default=1, help="consistency: seeds run in parallel")
    p.add_argument("--profile", default=None,
                   help="the simulated world: ideal, realistic or a profile file (default: the deploy file's [world])")
    args = p.parse_args(argv)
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
