"""Karel following the humanoid: a Karel run the plan marks ``concurrent`` starts with the humanoid's run
before it, and Karel's progress along its run never gets ahead of the humanoid's (the executor on the pure
simulator, as in test_executor_sim.py)."""

import dataclasses
import math

import pytest

from services.executor.config import ExecutorConfig
from services.executor.motion import Line, follow_shift
from tests.unit.test_executor_sim import MOVING, Sim, make_plan

H0, K0 = (2.0, 1.5, 0.0), (1.6, 1.5, 0.0)
MOVES = [("humanoid_forward", 10), ("karel_forward", 10), ("humanoid_turn_left", 2), ("karel_turn_left", 2),
         ("humanoid_forward", 5)]


def plan(concurrent):
    p = make_plan(H0, K0, MOVES)
    p["concurrent"] = concurrent
    return p


def run(concurrent, follows=True, seed=3):
    """The plan with Karel's steps ``concurrent`` marked, Karel's gaze off (test_executor_sim has its own)."""
    cfg = dataclasses.replace(ExecutorConfig(), karel_follows=follows, karel_gaze=False)
    sim = Sim(h0=H0, k0=K0, seed=seed, cfg=cfg)
    sim.ex.load(plan(concurrent))
    sim.run()
    assert sim.ex.state == "done" and sim.ex.reason == "goal_reached", sim.ex.status()
    assert sim.ex.replans == 0
    return sim


def both_moving(sim) -> int:
    return sum(1 for _, cmd, _, _ in sim.log if cmd.ir in MOVING and cmd.wheels != (0.0, 0.0))


def test_karel_drives_with_the_humanoid_where_the_plan_lets_it_and_never_ahead_of_it():
    together = run([10, 22])                             # Karel's straight run and its turn
    alone = run([])
    assert both_moving(alone) == 0
    assert both_moving(together) > 40                    # > 2 s of the 20 Hz cycles with both robots moving
    assert together.t < 0.8 * alone.t, (together.t, alone.t)
    for _, _, h, k in together.log:                     # the first pair: Karel's fraction ≤ the humanoid's
        walked, driven = (h[0] - H0[0]) / 0.2, (k[0] - K0[0]) / 0.2
        if walked < 0.99:
            assert driven <= max(0.0, walked) + 0.05, (walked, driven)
    assert any(cmd.status["karel_following"] for _, cmd, _, _ in together.log)
    # the mission's time left counts a pair once (the longer of its runs): Karel's paired runs' nominal time less
    cfg = ExecutorConfig()
    karels = 0.2 / cfg.karel_speed_mps + math.radians(60) / cfg.karel_turn_rate_radps
    saved = alone.log[1][1].status["time_left_s"] - together.log[1][1].status["time_left_s"]
    assert saved == pytest.approx(karels, abs=0.15), (saved, karels)


def test_without_karel_follows_or_a_concurrent_mark_one_robot_moves_at_a_time():
    assert both_moving(run([10, 22], follows=False)) == 0
    assert both_moving(run([12])) == 0                   # not the first step of a Karel run: ignored


@pytest.mark.parametrize("seed", [4, 5])
def test_a_pair_ends_where_both_runs_end(seed):
    sim = run([10], seed=seed)
    kgoal = plan([10])["steps"][-1]["karel"]
    assert math.hypot(sim.world.karel[0] - kgoal[0], sim.world.karel[1] - kgoal[1]) < 0.05


def test_follow_shift_is_the_humanoids_drift_across_karels_leg():
    """follow_shift: the humanoid's lateral offset from its walk's line, projected across Karel's line,
    clamped; none while the humanoid turns."""
    steps = make_plan(H0, K0, [("humanoid_forward", 10), ("karel_forward", 10)])["steps"]
    from services.executor.segments import build_segments
    hseg, kseg = build_segments(steps, H0, K0, ())
    along_x = Line((1.6, 1.5, 0.0), (1.8, 1.5, 0.0), 0.0)
    along_y = Line((1.6, 1.5, 0.0), (1.6, 1.7, 0.0), 0.0)
    backward = Line((1.8, 1.5, 0.0), (1.6, 1.5, 0.0), 0.0)      # a line the other way: its left is -y
    left = (2.1, 1.52, 0.0)                                      # 2 cm left of the humanoid's line
    assert follow_shift(hseg, along_x, left, 0.03) == pytest.approx(0.02)
    assert follow_shift(hseg, backward, left, 0.03) == pytest.approx(-0.02)
    assert follow_shift(hseg, along_y, left, 0.03) == pytest.approx(0.0, abs=1e-12)
    assert follow_shift(hseg, along_x, (2.1, 1.45, 0.0), 0.03) == pytest.approx(-0.03)     # clamped
    assert follow_shift(hseg, along_x, left, 0.0) == 0.0
    turn = build_segments(make_plan(H0, K0, [("humanoid_turn_left", 1)])["steps"], H0, K0, ())[0]
    assert follow_shift(turn, along_x, left, 0.03) == 0.0


def test_following_karel_moves_aside_with_the_humanoids_drift():
    """The humanoid veers left as it walks (pushed 0.5 mm a cycle, ~2 cm over its run): Karel following it
    ends its run that much left of its planned line with karel_follow_shift_m, on it without."""
    def veer(sim):
        if sim.ex.status(sim.t)["karel_following"] and sim.ex.state == "running":
            sim.world.humanoid[1] += 0.0005

    def karel_y(shift_m):
        cfg = dataclasses.replace(ExecutorConfig(), karel_gaze=False, karel_follow_shift_m=shift_m)
        sim = Sim(h0=H0, k0=K0, seed=3, cfg=cfg)
        sim.ex.load(plan([10]))
        sim.run(hook=veer)
        assert sim.ex.state == "done" and sim.ex.replans == 0, sim.ex.status()
        ends = [k[1] for _, cmd, _, k in sim.log if cmd.status["karel_following"]]
        return ends[-1] - K0[1]

    plain, shifted = karel_y(0.0), karel_y(0.03)
    assert abs(plain) < 0.008, plain
    assert 0.012 < shifted < 0.035 and shifted > plain + 0.01, (plain, shifted)


def test_following_karel_standing_turns_to_keep_the_humanoid_in_view():
    """A pair planned with the humanoid 38° off the camera's axis, the humanoid 12° off its heading, so it
    turns before it walks: while Karel, following, stands (held back by the humanoid's progress) it turns
    toward the humanoid with karel_gaze_follow, its heading at most karel_gaze_max_deg off the plan's;
    without, its wheels turn only along its leg."""
    h0 = (2.0, 1.75, 0.0)
    cfg0 = dataclasses.replace(ExecutorConfig(), karel_follow_shift_m=0.0)

    def pair(gaze_follow):
        sim = Sim(h0=(2.0, 1.75, -12.0), k0=K0, seed=3, cfg=dataclasses.replace(cfg0, karel_gaze_follow=gaze_follow))
        p = make_plan(h0, K0, [("humanoid_forward", 10), ("karel_forward", 10)])
        p["concurrent"] = [10]
        sim.ex.load(p)
        sim.run()
        assert sim.ex.state == "done" and sim.ex.replans == 0, sim.ex.status()
        following = [(cmd.wheels, k) for _, cmd, _, k in sim.log if cmd.status["karel_following"]]
        in_place = sum(1 for (l, r), _ in following if l == -r and l != 0.0)
        return in_place, max(abs(math.degrees(k[2])) for _, k in following)

    turns, widest = pair(True)
    assert turns >= 5 and widest <= cfg0.karel_gaze_max_deg + 1.0, (turns, widest)
    turns_off, widest_off = pair(False)
    assert turns_off == 0 and widest_off < 3.0, (turns_off, widest_off)
