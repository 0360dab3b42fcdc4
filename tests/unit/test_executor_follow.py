"""Karel following the humanoid: a Karel run the plan marks ``concurrent`` starts with the humanoid's run
before it, and Karel's progress along its run never gets ahead of the humanoid's (the executor on the pure
simulator, as in test_executor_sim.py)."""

import dataclasses
import math

import pytest

from services.executor.config import ExecutorConfig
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
