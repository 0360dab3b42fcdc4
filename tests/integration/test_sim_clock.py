"""The simulation clock: the same deploy file and seed give the same run, at any speed and under CPU load.

Two launches of the short scenario on the realistic world, every service its own process on a real Zenoh
session: one as fast as it goes, one held to 0.5 x real time (below what this deployment reaches on
2 cores, about 0.7 x, so the hold really acts) with a busy process beside it. Every message of
every key the recorder wrote must be the same in both (the launcher's and recorder's statuses and a plan's
compute time excepted: shared.compare.WALL_CLOCK_KEYS).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

from shared.compare import run_differences
from tests.integration.harness import ROOT, free_port

SHORT = str(ROOT / "tests/data/short.toml")


def launch(tmp_path, run_id: str, speed: str) -> dict:
    deploy = tmp_path / "sim.toml"
    deploy.write_text(f'base = "{ROOT / "deploy/sim.toml"}"\n[run]\nseed = 5\nrecordings_dir = "{tmp_path}"\n')
    done = subprocess.run([sys.executable, "-m", "tandem", "launch", str(deploy), "--scenario", SHORT,
                           "--profile", "realistic", "--speed", speed, "--duration", "120", "--run-id", run_id,
                           "--port", str(free_port()), "--quiet"], cwd=ROOT, capture_output=True, text=True,
                          timeout=400)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return json.loads((tmp_path / run_id / "launcher.json").read_text())


def test_two_runs_of_one_seed_at_different_speeds_one_beside_a_cpu_hog_are_the_same(tmp_path):
    fast = launch(tmp_path, "fast", "max")
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        slow = launch(tmp_path, "slow", "0.5")
    finally:
        hog.kill()
        hog.wait()
    assert fast["clock"] == slow["clock"] == "sim"
    assert slow["speed_factor"] <= 0.5 * 1.02, slow                    # held to its speed
    assert fast["sim_s"] == slow["sim_s"] and fast["sim_rounds"] == slow["sim_rounds"], (fast, slow)
    cpu = fast["sim_cpu_s_of"]                                          # what each process spent in the rounds
    assert {"launcher", "world", "camera", "vision", "karel_ekf", "executor"} <= set(cpu), cpu
    assert all(v > 0 for v in cpu.values()), cpu
    assert sum(cpu.values()) <= fast["sim_wall_s"] * (os.cpu_count() or 1) + 1.0, (cpu, fast["sim_wall_s"])
    summary = [json.loads((tmp_path / r / "summary.json").read_text())["scenario"] for r in ("fast", "slow")]
    assert summary[0]["state"] == "done", summary[0]                   # the mission ended, the same way twice
    assert summary[0] == summary[1]
    assert run_differences(tmp_path / "fast", tmp_path / "slow") == {}
