"""A whole mission as real processes: plan, walk, follow, localize, record; then its replay."""

import json

from shared.compare import compare
from tandem.replay import replay
from tandem.summary import summarize
from tests.integration.harness import ROOT, launched


def test_short_scenario_end_to_end_then_replay_gives_the_same_estimates(tmp_path):
    """On the ideal world: the pipeline's regression and the replay's identity (the realistic
    profile's end-to-end figures come from bench/run_scenarios.py over seeds)."""
    scenario = str(ROOT / "tests/data/short.toml")
    # deploy/sim-ideal.toml: the ideal world without frame latency, with the filters tuned for it
    with launched(tmp_path, extra_args=["--scenario", scenario, "--duration", "240"],
                  source="deploy/sim-ideal.toml") as run:
        rc = run.proc.wait(300)          # the launcher stops by itself when the mission ends
        assert rc == 0, run.output()
        out = run.output()
    run_dir = run.run_dir()
    assert "[progress]" in out and "the mission ended" in out, out[-3000:]
    printed = run.stdout().splitlines()           # stdout: progress lines and the report, the logs apart
    assert printed and all(line.startswith(("[progress]", "run folder:", "view it:", "no display:")) for line in printed), printed
    rrd = run_dir.resolve() / "run.rrd"
    assert printed[-3].startswith(f"run folder: {run_dir.resolve()}") and f" {rrd}" in printed[-2], printed[-3:]
    assert f"{rrd} --web-viewer" in printed[-1], printed[-1]
    assert json.loads((run_dir / "summary.json").read_text())["scenario"]["state"] == "done"   # without --summary
    services = json.loads((run_dir / "launcher.json").read_text())["services"]
    assert {"planner", "executor", "camera", "vision", "humanoid_kf", "ir"} <= set(services)
    assert "mission" not in services                      # launch.when = "no-scenario"
    assert all(s["restarts"] == 0 for s in services.values()), services

    s = summarize(run_dir)
    sc = s["scenario"]
    assert sc["state"] == "done", sc
    assert sc["final_position_error_m"] <= 0.10 and sc["final_heading_error_deg"] <= 15.0, sc
    assert sc["visibility_held_fraction"] >= 0.95, sc
    assert 1.0 <= sc["time_over_nominal"] <= 2.0 and sc["time_to_goal_s"] > 0.5 * sc["nominal_s"], sc
    assert sc["marker_detected_fraction"] >= 0.95 and sc["marker_frames"] > 100, sc   # vision really saw it
    assert s["humanoid_pose_error_m"]["rmse"] < 0.03 and s["karel_pose_error_m"]["rmse"] < 0.03, s

    replayed = replay(run_dir, recordings=str(tmp_path / "replays"))
    for name in ("karel_pose", "humanoid_pose"):
        c = compare(run_dir, replayed, name)
        assert c["common"] > 0.9 * (c["common"] + c["only_a"]), c
        # the same arithmetic on the same streams in the same order: equal up to rounding (most bit for bit)
        assert c["max_abs_diff"] <= 1e-9 and c["identical"] >= 0.95 * c["common"], (name, c)
