"""Executor state machine without a simulator: estimates are fed by hand."""

import json
import math

import pytest

from services.executor.config import ExecutorConfig
from services.executor.core import Executor
from shared.models import Models

H0, K0 = (2.0, 1.5, 0.0), (1.6, 1.5, 0.0)
STATUS_KEYS = {"state", "reason", "detail", "segment", "segments", "robot", "move", "phase", "progress",
               "segment_progress", "steps", "replans", "ir", "drift_m", "drift_deg", "time_s", "walk_left_m",
               "time_left_s", "eta_s", "karel_following", "bridge"}


def walk_plan(n=5, status="found"):
    steps = [{"action": "humanoid_forward", "humanoid": [2.0 + 0.02 * (i + 1), 1.5, 0.0], "karel": list(K0)}
             for i in range(n)]
    return {"status": status, "cost": 0.1, "expansions": 3, "seconds": 0.0, "steps": steps}


def feed(ex, t0, t1, h=H0, k=K0, marker=True, rate=20.0):
    """Update from t0 to t1 with constant estimates; returns [(t, Commands)]."""
    out = []
    n = round((t1 - t0) * rate)
    for i in range(n + 1):
        t = t0 + i / rate
        out.append((t, ex.update(t, h, k, marker)))
    return out


def test_idle_outputs_nothing_and_status_has_all_keys():
    ex = Executor(ExecutorConfig(), Models())
    cmd = ex.update(0.0, H0, K0, True)
    assert cmd.ir is None and cmd.wheels == (0.0, 0.0) and cmd.replan is None
    assert set(cmd.status) == STATUS_KEYS and cmd.status["state"] == "idle"
    assert json.dumps(cmd.status)


def test_walk_ends_by_time_limit_when_the_estimate_does_not_move():
    """A humanoid that never moves: forward is held for margin·L/v + extra, then stop; the goal is missed."""
    cfg = ExecutorConfig()
    ex = Executor(cfg, Models())
    ex.load(walk_plan(5))
    log = feed(ex, 0.0, 5.0)
    forward = [t for t, c in log if c.ir == "forward"]
    limit = cfg.time_margin * 0.10 / Models().humanoid.walk_speed_mps + cfg.time_extra_s
    assert forward[0] == 0.0 and limit - 0.05 <= forward[-1] <= limit + 0.06
    req = [c.replan for _, c in log if c.replan is not None]
    assert len(req) == 1 and req[0].reason == "goal_missed"        # only once per episode
    assert ex.state == "replanning" and ex.pending_replan is req[0]
    assert all(c.ir == "stop" for t, c in log if t > limit + 0.1)


def test_walk_ends_on_estimated_progress():
    ex = Executor(ExecutorConfig(), Models())
    ex.load(walk_plan(5))
    log = feed(ex, 0.0, 0.5)
    log += feed(ex, 0.55, 1.5, h=(2.0995, 1.5, 0.0))          # the estimate arrives at the end
    first_stop = next(t for t, c in log if c.ir == "stop")
    assert first_stop == pytest.approx(0.55)
    assert ex.state == "done" and ex.reason == "goal_reached"


def test_turn_segment_reads_cumulative_heading():
    steps = [{"action": "humanoid_turn_left", "humanoid": [2.0, 1.5, d], "karel": list(K0)} for d in (30, 60, 90)]
    ex = Executor(ExecutorConfig(), Models())
    ex.load({"status": "found", "steps": steps})
    cmds = []
    for i in range(80):
        t = i * 0.05
        heading = min(math.radians(2.0) * i, math.radians(90.0))      # turning 40°/s, then still
        cmds.append(ex.update(t, (2.0, 1.5, heading), K0, True))
        if ex.state != "running":
            break
    assert cmds[0].ir == "turn_left"
    stop_at = next(i for i, c in enumerate(cmds) if c.ir == "stop")
    assert 43 <= stop_at <= 45            # 90° reached at i = 45 (minus the stop lead)
    assert ex.state == "done"


def test_too_many_replans_fail():
    ex = Executor(ExecutorConfig(max_replans=1, marker_timeout_s=1.0), Models())
    ex.load(walk_plan(5))
    log = feed(ex, 0.0, 3.0, marker=False)
    assert [c.replan.reason for _, c in log if c.replan] == ["marker_lost"] and ex.replans == 1
    ex.load(walk_plan(5))
    feed(ex, 3.05, 6.0, marker=False)
    assert ex.state == "failed" and ex.reason == "too_many_replans" and ex.replans == 1
    ex.reset()
    assert ex.state == "idle" and ex.replans == 0


def test_failed_plan_status_and_malformed_plans():
    ex = Executor(ExecutorConfig(), Models())
    ex.load(walk_plan(5, status="no_path"))
    assert ex.state == "failed" and ex.reason == "plan_failed"
    assert ex.update(0.0, H0, K0, True).ir == "stop"
    with pytest.raises(ValueError):
        ex.load({"status": "found", "steps": [{"action": "humanoid_fly", "humanoid": [0, 0, 0], "karel": [0, 0, 0]}]})
    assert ex.state == "failed" and ex.reason == "bad_plan"
    with pytest.raises(ValueError):
        ex.load("not json")
    ex.load(json.dumps(walk_plan(2)))                       # JSON text is accepted
    assert ex.state == "running"


def test_empty_plan_is_done_at_once():
    ex = Executor(ExecutorConfig(), Models())
    ex.load({"status": "found", "steps": []})
    cmd = ex.update(0.0, H0, K0, True)
    assert ex.state == "done" and cmd.ir == "stop" and cmd.status["progress"] == 1.0


def test_load_resets_the_marker_timer_and_keeps_the_ir_gap():
    ex = Executor(ExecutorConfig(marker_timeout_s=1.0), Models())
    ex.load(walk_plan(5))
    t = 0.0
    while ex.state == "running":
        cmd = ex.update(t, H0, K0, False)
        t += 0.05
    t_stop = t - 0.05
    assert cmd.ir == "stop" and cmd.status["reason"] == "marker_lost" and 1.0 < t_stop <= 1.1
    ex.load(walk_plan(5))                      # at once, before the gap after that stop has passed
    assert ex.update(t_stop + 0.1, H0, K0, False).ir == "stop"      # forward waits for the gap
    assert ex.update(t_stop + 0.25, H0, K0, False).ir == "forward"
    assert ex.state == "running"               # the marker timer restarted at the load


def test_a_refused_start_turns_karel_to_see_the_humanoid_then_replans():
    """ψ = θ_H − θ_R = 80°: the planner refuses the start; Karel turns to the mean of the direction to the
    humanoid (0°) and its heading (80°), i.e. 40°, and asks for a plan again."""
    cfg = ExecutorConfig(max_recoveries=1)
    ex = Executor(cfg, Models())
    h, k = (2.0, 1.5, math.radians(80.0)), (1.6, 1.5, 0.0)
    ex.load({"status": "invalid request", "reason": "start invalid: marker angle"}, humanoid_start=h, karel_start=k)
    assert ex.state == "running" and ex.recoveries == 1
    cmd = ex.update(0.0, h, k, True)
    assert cmd.wheels[0] > 0 > cmd.wheels[1]                      # turning left in place (right wheel forward)
    log = feed(ex, 0.05, 1.0, h=h, k=(1.6, 1.5, math.radians(40.0)))
    req = [c.replan for _, c in log if c.replan is not None]
    assert len(req) == 1 and req[0].reason == "recovered"
    ex.load({"status": "invalid request"}, humanoid_start=h, karel_start=k)    # the one recovery is spent
    assert ex.state == "failed" and ex.reason == "plan_failed"


def test_an_old_humanoid_estimate_stops_the_walk_earlier_by_what_the_toy_walked_meanwhile():
    """Remaining ≤ v·(stop lead + age): 4.2 cm before the end with a 0.5 s old estimate, 2 mm without."""
    at = (2.06, 1.5, 0.0)                                  # 4 cm before the end of a 0.10 m walk
    irs = {}
    for age in (0.0, 0.5):
        ex = Executor(ExecutorConfig(), Models())
        ex.load(walk_plan(5))
        ex.update(0.0, H0, K0, True, humanoid_age_s=age)
        irs[age] = ex.update(0.3, at, K0, True, humanoid_age_s=age).ir
    assert irs == {0.0: "forward", 0.5: "stop"}


def test_a_segment_ends_on_an_estimate_taken_after_the_stop_settled():
    """With a 1 s old estimate the end-of-segment check waits settle_s + 1 s after the stop, for the
    estimate of the humanoid standing still (a check on the walking toy's last pose misjudges the goal)."""
    cfg = ExecutorConfig()
    ends = {}
    for age in (0.0, 1.0):
        ex = Executor(cfg, Models())
        ex.load(walk_plan(5))
        ex.update(0.0, H0, K0, True, humanoid_age_s=age)
        t = 0.3
        ex.update(t, (2.0995, 1.5, 0.0), K0, True, humanoid_age_s=age)     # at the end: stop goes out
        while ex.state == "running" and t < 5.0:
            t = round(t + 0.05, 2)
            ex.update(t, (2.0995, 1.5, 0.0), K0, True, humanoid_age_s=age)
        ends[age] = t
    assert ex.reason == "goal_reached"
    assert ends[0.0] == pytest.approx(0.3 + cfg.humanoid_settle_s, abs=0.051)
    assert ends[1.0] == pytest.approx(0.3 + cfg.humanoid_settle_s + 1.0, abs=0.051)


def test_a_search_out_of_budget_is_asked_again_a_proved_no_path_fails():
    ex = Executor(ExecutorConfig(max_replans=2), Models())
    ex.load({"status": "no path", "reason": "budget exhausted after 9 expansions (time limit)", "exhausted": True})
    assert ex.state == "replanning" and ex.reason == "plan_timeout"
    reqs = [c.replan for _, c in feed(ex, 0.0, 1.0) if c.replan is not None]
    assert len(reqs) == 1 and reqs[0].reason == "plan_timeout" and ex.stalled == 1
    ex.load({"status": "no path", "reason": "budget exhausted", "exhausted": True})
    feed(ex, 1.05, 2.0)
    ex.load({"status": "no path", "reason": "budget exhausted", "exhausted": True})   # stalled twice: the limit
    assert ex.state == "failed" and ex.reason == "plan_failed"
    ex = Executor(ExecutorConfig(), Models())
    ex.load({"status": "no path", "reason": "goal unreachable: open list empty", "exhausted": False})
    assert ex.state == "failed" and ex.reason == "plan_failed"


def test_a_refused_start_far_from_karel_drives_karel_closer_facing_the_humanoid():
    """The humanoid 1 m ahead and 30° to the left: Karel turns to face it, drives to 0.40 m camera-marker
    distance, then turns to the mean of that direction and the humanoid's heading (90°)."""
    ex = Executor(ExecutorConfig(), Models())
    h = (1.0 + math.cos(math.radians(30.0)), 1.0 + math.sin(math.radians(30.0)), math.radians(90.0))
    ex.load({"status": "invalid request"}, humanoid_start=h, karel_start=(1.0, 1.0, 0.0))
    assert [(s.robot, s.move) for s in ex.segments] == [("karel", "turn_left"), ("karel", "forward"),
                                                        ("karel", "turn_left")]
    assert ex.segments[1].amount == pytest.approx(1.0 - Models().camera.offset_m - 0.40)
    assert math.degrees(ex.segments[2].end_karel[2]) == pytest.approx(60.0)


def test_replans_count_against_the_limit_only_while_the_plan_makes_no_progress():
    ex = Executor(ExecutorConfig(max_replans=2, marker_timeout_s=1.0), Models())
    t = 0.0
    for cost in (1.0, 0.9, 0.8, 0.7, 0.6):                 # every re-plan's plan is 10 % cheaper: progress
        plan = walk_plan(5)
        plan["cost"] = cost
        ex.load(plan)
        feed(ex, t, t + 2.0, marker=False)
        t += 2.05
    assert ex.state == "replanning" and ex.replans == 5 and ex.stalled == 1
    for _ in range(2):                                    # the same cost twice more: stalled
        plan = walk_plan(5)
        plan["cost"] = 0.6
        ex.load(plan)
        feed(ex, t, t + 2.0, marker=False)
        t += 2.05
    assert ex.state == "failed" and ex.reason == "too_many_replans" and ex.replans == 6


def test_a_plan_ending_short_of_its_goal_is_a_bridge_and_re_planned_at_its_end():
    plan = walk_plan(5) | {"goal": {"humanoid": [3.0, 1.5, 0.0]}}      # the steps end at x = 2.10
    ex = Executor(ExecutorConfig(), Models())
    ex.load(plan)
    log = feed(ex, 0.0, 0.5)
    log += feed(ex, 0.55, 1.5, h=(2.0995, 1.5, 0.0))
    req = [c.replan for _, c in log if c.replan is not None]
    assert ex.state == "replanning" and len(req) == 1 and req[0].reason == "bridge_end"
    ex.load(walk_plan(5) | {"goal": {"humanoid": [2.1, 1.5, 0.0]}})   # a plan to its goal: done there
    feed(ex, 2.0, 2.5, h=(2.0995, 1.5, 0.0))
    assert ex.state == "done" and ex.reason == "goal_reached"


def test_status_reports_the_whole_missions_walk_and_time_left_and_a_replan_does_not_reset_them():
    models = Models()
    v = models.humanoid.walk_speed_mps
    ex = Executor(ExecutorConfig(), models)
    assert ex.update(0.0, H0, K0, True).status["walk_left_m"] is None          # no plan yet
    plan = walk_plan(10)
    plan["goal"] = {"humanoid": [2.4, 1.5, 0.0]}                                # the plan ends 0.2 m short: a bridge
    ex.load(plan)
    st = ex.update(0.0, H0, K0, True).status
    assert st["walk_left_m"] == pytest.approx(0.4, abs=1e-6)                    # 0.2 m of plan + 0.2 m beyond
    assert st["time_left_s"] == pytest.approx(0.4 / v, abs=0.1) and st["eta_s"] == pytest.approx(st["time_left_s"])
    lefts = []
    for i in range(1, 40):                                                      # the toy walks at v along the plan
        t = i * 0.05
        x = min(2.0 + v * t, 2.2)
        lefts.append(ex.update(t, (x, 1.5, 0.0), K0, True).status["walk_left_m"])
    assert all(b <= a + 1e-9 for a, b in zip(lefts, lefts[1:])) and lefts[-1] < 0.4 - 0.5 * v * 1.9
    before = lefts[-1]
    replan = {**walk_plan(5), "goal": plan["goal"]}                             # a fresh plan from about there
    for st_ in replan["steps"]:
        st_["humanoid"][0] += 0.1
    ex.load(replan)
    after = ex.update(2.0, (2.1, 1.5, 0.0), K0, True).status["walk_left_m"]
    assert after == pytest.approx(0.3, abs=1e-6) and abs(after - before) < 0.15  # no reset to a new plan's length
