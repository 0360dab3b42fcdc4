"""tandem trials as a user runs it: seeded missions, each the whole multi-process deployment."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

from tests.integration.harness import ROOT, children_of, free_port, wait_for

SHORT = str(ROOT / "tests/data/short.toml")


def trials(out, *extra, port=None):
    return [sys.executable, "-m", "tandem", "trials", SHORT, "--profile", "ideal", "--deploy", "deploy/sim-ideal.toml",
            "--out", str(out), "--max-seconds", "240", "--base-port", str(port or free_port()), *extra]


def test_two_seeded_trials_of_the_short_scenario_give_their_table_rate_and_figures(tmp_path):
    out = tmp_path / "trials"
    # both at once: on the simulation clock a trial needs about one core
    done = subprocess.run(trials(out, "--seeds", "2", "--seed-start", "11", "--record", "failures", "--jobs", "2"),
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    lines = done.stdout.strip().splitlines()
    heads = [line.split(":")[0] for line in lines[1:3]]
    assert sorted(heads, key=lambda h: h[-2:]) in (["trial 1/2 seed 11", "trial 2/2 seed 12"],
                                                   ["trial 2/2 seed 11", "trial 1/2 seed 12"]), lines
    assert "2 of 2 trials succeeded (100 %, 95 % CI 34–100 %)" in lines[-1], lines
    data = json.loads((out / "trials.json").read_text())
    assert data["success_rate"] == 1.0 and data["speed_factor"] > 0 and data["clock"] == "sim", data
    assert [t["seed"] for t in data["trials"]] == [11, 12]
    for t in data["trials"]:
        assert t["goal_reached"] and t["final_error_m"] <= 0.10 and t["visibility_held"] >= 0.95, t
        assert t["marker_detected"] >= 0.95 and t["failure_reason"] == "" and t["run"] is None, t
        assert 0 < t["time_to_goal_s"] < t["sim_duration_s"] and t["wall_s"] > 0, t
    assert (out / "trials.md").read_text().count("| ok |") == 2
    assert all((out / png).stat().st_size > 1000 for png in ("final-error.png", "time-to-goal.png", "paths.png"))
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["short-ideal-s11.log", "short-ideal-s12.log"]


def test_ctrl_c_stops_every_process_of_the_running_trial_and_keeps_what_finished(tmp_path):
    out = tmp_path / "trials"
    proc = subprocess.Popen(trials(out, "--seeds", "3", "--record", "all"), cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        # the trial's launcher and its services are up
        assert wait_for(lambda: len(family_of(proc.pid)) >= 9, 60), family_of(proc.pid)
        family = family_of(proc.pid)
        time.sleep(2.0)
        os.kill(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stdout + stderr
    assert "stopped: 0 of 3 trials finished" in stdout and "0 of 0 trials succeeded" in stdout, stdout
    assert wait_for(lambda: not any(_alive(pid) for pid in family), 10)
    data = json.loads((out / "trials.json").read_text())
    assert data["trials"] == [] and data["trials_run"] == 0


def family_of(pid: int) -> set[int]:
    """The trials process's launchers and their services."""
    launchers = set(children_of(pid))
    return launchers | {c for launcher in launchers for c in children_of(launcher)}


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except OSError:
        return False
