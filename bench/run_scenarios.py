"""Both thesis scenarios end to end in simulation, every service its own process.

For each scenario: ``tandem launch deploy/sim.toml --scenario ...`` until the
executor reports the mission done or failed, then the run summary: time to
goal, re-plans, the humanoid's final error against the goal, how often the
visibility constraints held on the true poses, restarts.

    .venv/bin/python bench/run_scenarios.py [--out recordings] [scenario ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shared.summary import format_summary, summarize  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenarios", nargs="*", default=["deploy/scenarios/scenario1.toml", "deploy/scenarios/scenario2.toml"])
    ap.add_argument("--out", default="recordings")
    ap.add_argument("--max-seconds", type=float, default=900.0)
    args = ap.parse_args()
    rows = []
    for scenario in args.scenarios:
        run_id = f"{Path(scenario).stem}-{time.strftime('%Y%m%d-%H%M%S')}"
        t0 = time.monotonic()
        subprocess.run([sys.executable, "-m", "shared.cli", "launch", "deploy/sim.toml", "--scenario", scenario,
                        "--duration", str(args.max_seconds), "--run-id", run_id], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        run_dir = ROOT / args.out / run_id
        s = summarize(run_dir)
        print(format_summary(s, run_dir), f"\n  wall time {time.monotonic() - t0:.0f} s\n", flush=True)
        rows.append(s)
    print(json.dumps([{"run": s["run"], **s.get("scenario", {}), "restarts": s.get("restarts")} for s in rows],
                     indent=2))


if __name__ == "__main__":
    main()
