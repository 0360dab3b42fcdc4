"""How long ``tandem list`` takes as a user runs it: process start, imports, session, answers, exit.

Launches ``deploy/sim.toml`` on a free loopback port, waits until every service
has sent its first status, then runs ``tandem list --port P`` ``--runs`` times
and prints each wall time and the median, with the machine's load (the
deployment itself loads a small machine, so the figure is the loaded one).

    .venv/bin/python bench/bench_list.py [--runs 10]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.integration.harness import launched, wait_for  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=10, help="how many times to run tandem list")
    args = p.parse_args()
    cmd = [sys.executable, "-m", "tandem", "list"]
    with tempfile.TemporaryDirectory() as tmp, launched(Path(tmp)) as run:
        def listed() -> bool:
            out = subprocess.run([*cmd, "--port", str(run.port)], capture_output=True, text=True, cwd=ROOT)
            rows = [line.split() for line in out.stdout.splitlines()[1:-1]]
            return len(rows) >= 10 and all(r[1] == "running" for r in rows)
        if not wait_for(listed, 60, step=1.0):
            sys.exit("the deployment did not come up:\n" + run.output()[-2000:])
        walls = []
        for _ in range(args.runs):
            t0 = time.monotonic()
            subprocess.run([*cmd, "--port", str(run.port)], capture_output=True, cwd=ROOT, check=True)
            walls.append(time.monotonic() - t0)
        load = os.getloadavg()[0]
        run.stop()
    print(f"tandem list, {args.runs} runs against a live deploy/sim.toml on {os.cpu_count()} cores "
          f"(load average {load:.1f}):")
    print("  wall s: " + " ".join(f"{w:.2f}" for w in walls))
    print(f"  median {statistics.median(walls):.2f} s, min {min(walls):.2f} s, max {max(walls):.2f} s")


if __name__ == "__main__":
    main()
