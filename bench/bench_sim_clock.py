"""How much faster than real time the simulation clock runs the whole multi-process deployment.

Launches ``deploy/sim.toml`` with a scenario (default: scenario 1) on a profile (default: realistic) at
``--speed max`` on the simulation clock (docs/clock.md), every service its own process on Zenoh, the
recorder off unless ``--recorder``, until the mission ends (or ``--duration`` simulated seconds), and
prints the speed factor (simulated seconds per real second, from the rounds' start: the services' start-up
is not in it), the rounds per simulated second, who kept the clock waiting (``sim_pacing_s``), how
many rounds each service was in (``sim_rounds_of``) and the CPU seconds each spent per simulated second
(``sim_cpu_s_of``; with the machine's cores, the speed at which the work would keep all of them busy).

    .venv/bin/python bench/bench_sim_clock.py [--duration 900] [--scenario deploy/scenarios/scenario1.toml]
        [--profile realistic] [--recorder] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tandem.launcher import free_port  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--duration", type=float, default=900.0,
                   help="simulated seconds at most (scenario 1's mission ends after about 225 s: the whole of it)")
    p.add_argument("--scenario", default="deploy/scenarios/scenario1.toml")
    p.add_argument("--profile", default="realistic")
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--recorder", action="store_true", help="keep the recorder on (it is a member of every round)")
    p.add_argument("--json", default="", help="write the figures here too")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-sim-clock-") as tmp:
        deploy = Path(tmp) / "deploy.toml"
        deploy.write_text(f'base = "{ROOT / "deploy/sim.toml"}"\n[run]\nseed = {args.seed}\nrecordings_dir = "{tmp}"\n'
                          + ("" if args.recorder else "[services.recorder.launch]\nenabled = false\n"))
        t0 = time.monotonic()
        done = subprocess.run([sys.executable, "-m", "tandem", "launch", str(deploy), "--scenario",
                               str(ROOT / args.scenario), "--profile", args.profile, "--speed", "max",
                               "--duration", str(args.duration), "--run-id", "bench", "--port", str(free_port()),
                               "--quiet"], cwd=ROOT, capture_output=True, text=True)
        wall = time.monotonic() - t0
        if done.returncode != 0:
            print(done.stdout[-2000:] + done.stderr[-2000:], file=sys.stderr)
            return 1
        clock = json.loads((Path(tmp) / "bench" / "launcher.json").read_text())
    out = {"scenario": args.scenario, "profile": args.profile, "recorder": args.recorder, "seed": args.seed,
           "sim_s": clock["sim_s"], "rounds_wall_s": clock["sim_wall_s"], "launch_wall_s": round(wall, 1),
           "speed_factor": clock["speed_factor"], "rounds_per_sim_s": round(clock["sim_rounds"] / clock["sim_s"], 1),
           "pacing_s": clock["sim_pacing_s"],
           "rounds_of_per_sim_s": {n: round(k / clock["sim_s"], 1) for n, k in clock["sim_rounds_of"].items()}}
    cpu = clock.get("sim_cpu_s_of") or {}
    total = sum(cpu.values())
    out |= {"cpu_s_per_sim_s": {n: round(v / clock["sim_s"], 3) for n, v in cpu.items()},
            "cpu_s_per_sim_s_total": round(total / clock["sim_s"], 3),
            "cores": os.cpu_count() or 1,
            "cores_busy": round(total / clock["sim_wall_s"], 2) if clock["sim_wall_s"] > 0 else None,
            # every core busy all the time: the fastest this work could run here
            "cpu_bound_speed_factor": round(clock["sim_s"] * (os.cpu_count() or 1) / total, 2) if total else None}
    print(f"{args.scenario} on the {args.profile} world, recorder {'on' if args.recorder else 'off'}: "
          f"{out['sim_s']:.1f} s simulated in {out['rounds_wall_s']:.1f} s of rounds "
          f"({out['launch_wall_s']:.0f} s with start and stop): {out['speed_factor']:.2f}x real time, "
          f"{out['rounds_per_sim_s']:.0f} rounds per simulated second")
    print("  kept the clock waiting (s): " + ", ".join(f"{n} {v:.1f}" for n, v in out["pacing_s"].items()))
    print("  rounds per simulated second each was in: "
          + ", ".join(f"{n} {v:.0f}" for n, v in out["rounds_of_per_sim_s"].items()))
    if cpu:
        print(f"  CPU seconds per simulated second: {out['cpu_s_per_sim_s_total']:.2f} "
              f"({out['cores_busy']:.1f} of {out['cores']} cores busy; all of them busy would give at most "
              f"{out['cpu_bound_speed_factor']:.2f}x): "
              + ", ".join(f"{n} {v:.3f}" for n, v in out["cpu_s_per_sim_s"].items()))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
