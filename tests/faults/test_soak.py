"""The soak (`make faults`): scenario 1 while a service is SIGKILLed every 15 s, in turn; the mission still
reaches its goal, and every service is running at the end."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from tests.integration.harness import launched, pid_of

ROOT = Path(__file__).resolve().parents[2]
VICTIMS = ["karel_ekf", "vision", "humanoid_kf", "planner", "camera", "executor", "wheels", "ir", "recorder",
           "world"]
EVERY_S = 15.0


@pytest.mark.soak
def test_scenario_1_reaches_its_goal_while_its_services_are_killed_in_turn(tmp_path, fault_report):
    scenario = str(ROOT / "deploy/scenarios/scenario1.toml")
    overrides = {"services": {name: {"launch": {"max_restarts": 3}} for name in VICTIMS}}
    killed = []
    with launched(tmp_path, overrides, extra_args=["--scenario", scenario, "--duration", "600"]) as run:
        next_kill, t0 = time.monotonic() + 20.0, time.monotonic()
        while run.proc.poll() is None:
            if time.monotonic() >= next_kill:
                victim = VICTIMS[len(killed) % len(VICTIMS)]
                pid = pid_of(run.proc.pid, victim)
                if pid is not None:
                    os.kill(pid, signal.SIGKILL)
                    killed.append(victim)
                next_kill = time.monotonic() + EVERY_S
            time.sleep(0.2)
        took = time.monotonic() - t0
        rc = run.proc.returncode
        summary = json.loads((run.run_dir() / "summary.json").read_text())
        launcher = json.loads((run.run_dir() / "launcher.json").read_text())
    scenario_end = summary["scenario"]
    print(f"[soak] {len(killed)} kills in {took:.0f} s: {killed}; scenario {scenario_end}")
    assert rc == 0, run.output()[-3000:]
    assert len(killed) >= 8, killed
    assert scenario_end["state"] == "done", scenario_end
    assert not any(s["gave_up"] for s in launcher["services"].values()), launcher
    restarts = sum(s["restarts"] for s in launcher["services"].values())
    assert restarts == len(killed), (restarts, killed)
    fault_report("Soak: scenario 1 with a service SIGKILLed every 15 s, in turn",
                 "the mission still reaches its goal; every kill is one restart",
                 f"{len(killed)} kills ({', '.join(dict.fromkeys(killed))}); goal reached in {took:.0f} s; "
                 f"{restarts} restarts")
