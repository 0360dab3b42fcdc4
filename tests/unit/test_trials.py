"""tandem trials' tally (tandem/trials.py): the Wilson interval, the results files, the failure reasons.

The misuses are in tests/unit/test_cli_errors.py; a real trials run in tests/integration/test_trials.py.
"""

from __future__ import annotations

import json
import re
from types import SimpleNamespace

import pytest

from tandem.trials import failure_reason, wilson, write_results
from tests.integration.harness import ROOT

ARGS = SimpleNamespace(max_seconds=900.0, goal_radius_m=0.10, visibility=0.95)


@pytest.mark.parametrize("k, n, lo, hi", [(19, 20, 0.7639, 0.9911), (0, 2, 0.0, 0.6576), (10, 10, 0.7225, 1.0),
                                          (5, 10, 0.2366, 0.7634)])
def test_the_wilson_interval_matches_its_published_values(k, n, lo, hi):
    got = wilson(k, n)
    assert got == pytest.approx((lo, hi), abs=1e-4)


def row(seed, success, **over):
    r = {"seed": seed, "success": success, "goal_reached": success, "time_to_goal_s": 150.0 + seed if success else None,
         "sim_duration_s": 160.0, "wall_s": 170.0, "final_error_m": 0.03 if success else 0.4,
         "final_heading_error_deg": 2.0, "visibility_held": 0.99 if success else 0.9, "marker_detected": 1.0,
         "replans": 3, "restarts": 0, "time_over_nominal": 1.2, "run": None,
         "failure_reason": "" if success else "failed: too_many_replans",
         "humanoid_path": [[0.2, 0.5], [1.0, 1.0], [2.0, 1.2]]}
    r.update(over)
    return r


def test_the_results_have_their_stable_names_a_row_per_trial_and_the_figures(tmp_path):
    rows = [row(1, True), row(2, False), row(3, True)]
    meta = {"scenario": "scenario1", "scenario_file": str(ROOT / "deploy/scenarios/scenario1.toml"),
            "profile": "realistic", "deploy": "deploy/sim.toml", "seeds": 3, "seed_start": 1, "jobs": 1,
            "goal_radius_m": 0.1, "visibility_min": 0.95, "wall_s": 240.0}
    report = write_results(tmp_path, rows, meta)
    data = json.loads((tmp_path / "trials.json").read_text())
    assert data["success_rate"] == pytest.approx(2 / 3) and data["speed_factor"] == pytest.approx(480 / 240)
    assert data["success_rate_ci95"] == pytest.approx(list(wilson(2, 3)))
    names = {"seed", "goal_reached", "time_to_goal_s", "sim_duration_s", "wall_s", "final_error_m",
             "visibility_held", "marker_detected", "replans", "failure_reason"}
    assert [t["seed"] for t in data["trials"]] == [1, 2, 3] and all(names <= set(t) for t in data["trials"])
    assert "2 of 3 trials succeeded (67 %, 95 % CI 21–94 %)" in report["line"]
    table = (tmp_path / "trials.md").read_text().splitlines()
    assert sum(line.startswith("| 2 | failed |") and "too_many_replans" in line for line in table) == 1
    assert len([line for line in table if line.startswith("| ") and line[2].isdigit()]) == 3
    for png in ("final-error.png", "time-to-goal.png", "paths.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("summary, scenario, reached, miss, vis, expected", [
    ({"error": "no bus log"}, {}, False, None, None, "no summary: no bus log"),
    ({}, {"state": "running"}, False, None, None, "not done after 900 s (executor running)"),
    ({}, {"state": "failed", "reason": "too_many_replans"}, False, None, None, "failed: too_many_replans"),
    ({}, {"state": "done"}, False, 0.31, 0.99, "done, but the humanoid truly stands 0.31 m from the goal"),
    ({}, {"state": "done", "visibility_broken": {"marker_angle": 30, "distance": 2}}, True, 0.02, 0.9,
     "visibility held 90.0 % of the mission (< 95 %; mostly marker_angle)"),
])
def test_a_failure_names_its_reason(summary, scenario, reached, miss, vis, expected):
    assert failure_reason(summary, scenario, reached, miss, vis, ARGS) == expected


def test_a_trial_launched_while_ctrl_c_stops_the_others_is_stopped_too(tmp_path, monkeypatch):
    import signal
    import subprocess
    import sys

    import tandem.trials as trials

    launched = []

    def fake_launch(*args, **kwargs):           # Ctrl-C lands after the trial began launching, before it ran
        run.stop_all()
        proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"], start_new_session=True)
        launched.append(proc)
        args[8](proc)                            # started(proc), as launch() calls it
        proc.wait(10)
        return 0.0

    monkeypatch.setattr(trials, "launch", fake_launch)
    monkeypatch.setattr(trials, "STOP_GRACE_S", 1.0)
    args = SimpleNamespace(speed="max", clock="sim", out=str(tmp_path), seed_start=1, seeds=1, jobs=1,
                           base_port=7600, max_seconds=10.0, profile="ideal", record="none")
    run = trials.Trials(args, tmp_path / "scenario1.toml", tmp_path / "sim.toml")
    run.one(0, 1)
    # interrupted at once, or killed after the grace where SIGINT came before it could heed it (or it ignores
    # SIGINT from its start, as under pytest-xdist): never left to run on
    assert launched[0].returncode in (1, -signal.SIGINT, -signal.SIGKILL)
    assert run.rows == [] and run.running == {}


def test_a_kept_failures_run_folder_is_named_relative_to_the_results_folder(tmp_path, monkeypatch):
    """trials.json names a kept run as runs/<trial> inside DIR (no path of the machine that ran it)."""
    import json

    import tandem.trials as trials

    def fake_launch(deploy, scenario, profile, seed, port, runs, run_id, *rest):
        (runs / run_id).mkdir(parents=True)
        (runs / run_id / "summary.json").write_text(json.dumps({"scenario": {"state": "failed", "reason": "x"}}))
        return 1.0

    monkeypatch.setattr(trials, "launch", fake_launch)
    args = SimpleNamespace(speed="max", clock="sim", out=str(tmp_path), seed_start=1, seeds=2, jobs=1,
                           base_port=7600, max_seconds=10.0, profile="ideal", record="failures",
                           goal_radius_m=0.1, visibility=0.95)
    run = trials.Trials(args, tmp_path / "scenario1.toml", tmp_path / "sim.toml")
    run.one(0, 7)
    (row,) = run.rows
    assert not row["success"] and row["run"] == "runs/scenario1-ideal-s7", row["run"]
    assert (tmp_path / row["run"] / "summary.json").is_file()


def resumable(tmp_path, **over):
    """The arguments of ``tandem trials scenario1 --seeds 4 --seed-start 1 --resume --out tmp_path``."""
    args = SimpleNamespace(scenario="scenario1", deploy="deploy/sim.toml", speed="max", clock="sim",
                           out=str(tmp_path), seed_start=1, seeds=4, jobs=1, base_port=7600, max_seconds=10.0,
                           profile="realistic", record="none", goal_radius_m=0.1, visibility=0.95, resume=True)
    for k, v in over.items():
        setattr(args, k, v)
    return args


SCENARIO, DEPLOY = ROOT / "deploy/scenarios/scenario1.toml", ROOT / "deploy/sim.toml"


def test_resume_runs_only_the_seeds_the_folder_lacks_and_tallies_them_all(tmp_path, monkeypatch, capsys):
    import tandem.trials as trials

    first = trials.Trials(resumable(tmp_path, resume=False, seeds=2), SCENARIO, DEPLOY)
    write_results(tmp_path, [row(1, True), row(2, False, humanoid_path=[[3.0, 3.0]])], first.meta(100.0))
    launched = []

    def fake_launch(deploy, scenario, profile, seed, port, runs, run_id, *rest):
        launched.append(seed)
        (runs / run_id).mkdir(parents=True)
        (runs / run_id / "summary.json").write_text(json.dumps({"truth_humanoid_duration_s": 200.0, "scenario": {
            "state": "done", "final_position_error_m": 0.02, "visibility_held_fraction": 0.99,
            "time_to_goal_s": 190.0, "humanoid_path": [[float(seed), 1.0]]}}))
        return 50.0

    monkeypatch.setattr(trials, "launch", fake_launch)
    monkeypatch.setattr(trials.signal, "signal", lambda *a: None)      # pytest keeps its own Ctrl-C
    trials.check(resumable(tmp_path))
    assert trials.Trials(resumable(tmp_path), SCENARIO, DEPLOY).run() == 0
    assert launched == [3, 4]
    told = capsys.readouterr().out
    assert "holds 2 of these 4 trials: running the other 2" in told and "the code differs" in told, told
    data = json.loads((tmp_path / "trials.json").read_text())
    assert [t["seed"] for t in data["trials"]] == [1, 2, 3, 4] and data["successes"] == 3
    assert data["seeds"] == 4 and data["wall_s"] > 100.0 and data["trials"][1]["failure_reason"]
    assert data["trials"][2]["commit"] == trials.code_version()
    paths = json.loads((tmp_path / "paths.json").read_text())
    assert paths == {"1": [[0.2, 0.5], [1.0, 1.0], [2.0, 1.2]], "2": [[3.0, 3.0]], "3": [[3.0, 1.0]],
                     "4": [[4.0, 1.0]]}
    launched.clear()
    assert trials.Trials(resumable(tmp_path), SCENARIO, DEPLOY).run() == 0    # all there: nothing runs
    assert launched == [] and json.loads((tmp_path / "trials.json").read_text())["trials_run"] == 4


@pytest.mark.parametrize("over, expected", [
    ({"profile": "ideal"}, "holds trials with profile 'realistic', not 'ideal'"),
    ({"seed_start": 2}, "holds seeds [1] outside 2–5"),
    ({"visibility": 0.9}, "holds trials with visibility_min 0.95, not 0.9"),
])
def test_resume_refuses_the_results_of_other_trials_in_one_line(tmp_path, over, expected):
    import tandem.trials as trials
    from shared.errors import UsageError

    first = trials.Trials(resumable(tmp_path, resume=False, seeds=2), SCENARIO, DEPLOY)
    write_results(tmp_path, [row(1, True)], first.meta(100.0))
    with pytest.raises(UsageError, match=re.escape(expected)):
        trials.check(resumable(tmp_path, **over))


def test_resumed_trials_are_told_apart_by_their_code():
    import tandem.trials as trials

    head = trials.code_version()
    if head is None or head.endswith("+changes"):          # outside git, or code not committed
        assert not trials.same_code(head, head)
    else:
        assert trials.same_code(head, head)
    assert not trials.same_code(None, head) and not trials.same_code("None", head)
    assert not trials.same_code(f"{head}+changes", head) and not trials.same_code("0000000", head)
