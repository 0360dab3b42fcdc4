"""Plan actions, segment merging and the executor config (services/executor)."""

import math

import pytest

from services.executor.config import CONFIG, ExecutorConfig, ExecutorServiceConfig
from services.executor.segments import MOVES, build_segments, infer_start, parse_action, pose_from_plan

PLANNER_NAMES = ("humanoid_forward", "humanoid_backward", "humanoid_turn_right", "humanoid_turn_left",
                 "karel_forward", "karel_backward", "karel_turn_right", "karel_turn_left")


def step(action, h, k):
    return {"action": action, "humanoid": list(h), "karel": list(k)}


def test_planner_action_names_parse_to_distinct_pairs():
    pairs = [parse_action(n) for n in PLANNER_NAMES]
    assert len(set(pairs)) == 8
    assert pairs[2] == ("humanoid", "turn_right") and pairs[7] == ("karel", "turn_left")
    assert all(m in MOVES for _, m in pairs)


def test_planner_module_actions_if_present():
    team = pytest.importorskip("services.planner.team")
    pairs = {parse_action(n) for n in team.ACTIONS}
    assert len(pairs) == len(team.ACTIONS) == 8


@pytest.mark.parametrize("name, expected", [
    ("humanoid_forward", ("humanoid", "forward")),
    ("Humanoid-CW", ("humanoid", "turn_right")),
    ("hum ccw", ("humanoid", "turn_left")),
    ("H:fwd", ("humanoid", "forward")),
    ("karel.back", ("karel", "backward")),
    ("robot_turn_left", ("karel", "turn_left")),
    ("KarelClockwise", ("karel", "turn_right")),
    ("k/counterclockwise", ("karel", "turn_left")),
    (("karel", "forward"), ("karel", "forward")),
])
def test_parse_action_spellings(name, expected):
    assert parse_action(name) == expected


@pytest.mark.parametrize("name", ["forward", "humanoid", "humanoid_jump", "karel_left_right",
                                  "humanoid_karel_forward", "", "humanoidforward"])
def test_parse_action_rejects(name):
    with pytest.raises(ValueError):
        parse_action(name)


def test_consecutive_same_actions_merge_into_segments():
    h0, k0 = (2.0, 1.5, 0.0), (1.6, 1.5, 0.0)
    steps = [
        step("humanoid_forward", (2.02, 1.5, 0), k0),
        step("humanoid_forward", (2.04, 1.5, 0), k0),
        step("humanoid_forward", (2.06, 1.5, 0), k0),
        step("karel_forward", (2.06, 1.5, 0), (1.62, 1.5, 0)),
        step("humanoid_turn_left", (2.06, 1.5, 30), (1.62, 1.5, 0)),
        step("humanoid_turn_left", (2.06, 1.5, 60), (1.62, 1.5, 0)),
        step("humanoid_turn_right", (2.06, 1.5, 30), (1.62, 1.5, 0)),
        step("karel_turn_right", (2.06, 1.5, 30), (1.62, 1.5, -30)),
        step("karel_backward", (2.06, 1.5, 30), (1.59, 1.5 + 0.02 * math.sqrt(3) / 2, -30)),   # √3·L at −30°
    ]
    segs = build_segments(steps, pose_from_plan(h0), pose_from_plan(k0))
    assert [(s.robot, s.move, s.first_step, s.last_step) for s in segs] == [
        ("humanoid", "forward", 0, 2), ("karel", "forward", 3, 3), ("humanoid", "turn_left", 4, 5),
        ("humanoid", "turn_right", 6, 6), ("karel", "turn_right", 7, 7), ("karel", "backward", 8, 8)]
    amounts = [s.amount for s in segs]
    assert amounts[0] == pytest.approx(0.06) and amounts[1] == pytest.approx(0.02)
    assert amounts[2] == pytest.approx(math.radians(60)) and amounts[3] == pytest.approx(math.radians(-30))
    assert amounts[4] == pytest.approx(math.radians(-30))
    assert amounts[5] == pytest.approx(-0.02 * math.sqrt(3))
    for a, b in zip(segs, segs[1:]):            # segments chain end to start
        assert a.end_humanoid == b.start_humanoid and a.end_karel == b.start_karel
    assert segs[0].start_humanoid == pytest.approx((2.0, 1.5, 0.0))
    assert segs[-1].end_karel == pytest.approx((1.59, 1.5 + 0.01 * math.sqrt(3), math.radians(-30)))
    assert segs[2].n_steps == 2 and list(segs[0].steps) == [0, 1, 2]


def test_turn_amounts_beyond_half_a_turn_are_kept():
    h, k = [0.0, 0.0, 0.0], (1.0, 1.0, 0.0)
    steps = []
    for _ in range(7):
        h[2] = (h[2] + 30 + 180) % 360 - 180
        steps.append(step("humanoid_ccw", h, k))
    (seg,) = build_segments(steps, (0.0, 0.0, 0.0), pose_from_plan(k))
    assert seg.amount == pytest.approx(math.radians(210))


def test_malformed_steps_raise():
    with pytest.raises(ValueError, match="step 1"):
        build_segments([step("karel_forward", (0, 0, 0), (0.02, 0, 0)), {"action": "karel_forward"}],
                       (0, 0, 0), (0, 0, 0))
    with pytest.raises(ValueError):
        build_segments([step("karel_forward", (0, 0), (0.02, 0, 0))], (0, 0, 0), (0, 0, 0))


def test_infer_start_keeps_what_the_first_step_does_not_move():
    k = (1.6, 1.5, 0.0)
    walk = [step("humanoid_forward", (2.02, 1.5, 0.0), k)]
    h0, k0 = infer_start(walk, (2.003, 1.498, 0.05), (1.61, 1.49, 0.02))
    assert h0 == pytest.approx((2.003, 1.498, 0.0)) and k0 == pytest.approx(k)
    turn = [step("karel_turn_left", (2.0, 1.5, 0.0), (1.6, 1.5, 30.0))]
    h0, k0 = infer_start(turn, (2.01, 1.49, 0.03), (1.61, 1.49, 0.02))
    assert h0 == pytest.approx((2.0, 1.5, 0.0)) and k0 == pytest.approx((1.6, 1.5, 0.02))


def test_config_defaults_validate_and_bad_values_raise():
    assert CONFIG is ExecutorServiceConfig and ExecutorServiceConfig().control == ExecutorConfig()
    ExecutorConfig().validate()
    for change in ({"min_gap_s": 0.6}, {"rate_hz": 2.0}, {"drift_pos_m": 0.0}, {"time_margin": 0.9},
                   {"humanoid_settle_s": 0.1}, {"karel_min_speed_mps": 0.5}, {"max_replans": -1},
                   {"marker_timeout_s": -1.0}, {"goal_heading_deg": 200.0}):
        with pytest.raises(ValueError):
            ExecutorConfig().replace(**change)
    with pytest.raises(ValueError, match="unknown"):
        ExecutorConfig().replace(nonsense=1)
