"""The executor driving the pure simulator (services/world/core.py) through hand-written plans.

Physics at 100 Hz, the executor at 20 Hz; estimates are the true poses plus
small Gaussian noise (3 mm, 0.5°); the world's gait and wheel noise are on.
Plans are written as the planner would: one lattice step per step along the
heading (0.02 m on multiples of 60°, 0.0346 m between), 30° turns
(services/planner/lattice.py).
"""

import math

import numpy as np
import pytest

from services.executor.config import ExecutorConfig
from services.executor.core import Executor
from services.executor.motion import gaze_rate
from services.world.config import WorldConfig
from services.world.core import World
from services.world.truth import load_truth, realize
from shared.maps import floor_area
from shared.models import Models

H0, K0 = (2.0, 1.5, 0.0), (1.6, 1.5, 0.0)
MOVES = [("humanoid_forward", 5), ("karel_forward", 5), ("humanoid_turn_left", 1), ("humanoid_forward", 4),
         ("karel_turn_left", 1), ("karel_forward", 4), ("humanoid_turn_right", 1), ("humanoid_forward", 5),
         ("humanoid_backward", 2), ("karel_turn_right", 1), ("karel_backward", 2)]
MOVING = {"forward", "backward", "turn_left", "turn_right"}


def step_length(deg, step_m):
    """The planner's straight step at a heading (docs/planner.md §2): L on multiples of 60°, √3·L between."""
    return step_m if round(deg) % 60 == 0 else math.sqrt(3) * step_m


def make_plan(h0, k0, moves, step_m=0.02, step_deg=30.0):
    h, k = list(h0), list(k0)
    steps = []
    for action, n in moves:
        robot, move = action.split("_", 1)
        for _ in range(n):
            p = h if robot == "humanoid" else k
            if move in ("forward", "backward"):
                s = step_length(p[2], step_m) * (1 if move == "forward" else -1)
                th = math.radians(p[2])
                p[0], p[1] = round(p[0] + s * math.cos(th), 6), round(p[1] + s * math.sin(th), 6)
            else:
                p[2] = (p[2] + (step_deg if move == "turn_left" else -step_deg) + 180.0) % 360.0 - 180.0
            steps.append({"action": action, "humanoid": list(h), "karel": list(k)})
    return {"status": "found", "cost": 1.0, "expansions": 10, "seconds": 0.01, "steps": steps}


class Sim:
    """World at 100 Hz, executor at 20 Hz; records every executor cycle."""

    def __init__(self, h0=H0, k0=K0, seed=1, cfg=None, est_noise=(0.003, 0.5), karel=None):
        self.models = Models()
        world = {"karel": karel} if karel else {}          # overrides of the ideal profile's [karel]
        self.world = World(WorldConfig(karel_start=tuple(k0), humanoid_start=tuple(h0)),
                           realize(load_truth(world), seed), floor_area(self.models), seed)
        self.ex = Executor(cfg or ExecutorConfig(), self.models)
        self.rng = np.random.default_rng(seed + 1000)
        self.noise = np.array([est_noise[0], est_noise[0], math.radians(est_noise[1])])
        self.t, self.i = 0.0, 0
        self.log = []             # (t, Commands, true humanoid, true karel)

    def run(self, t_max=90.0, marker=lambda t: True, hook=None, until_replan=True):
        while self.t < t_max:
            if hook:
                hook(self)
            h = self.world.humanoid + self.rng.normal(0.0, self.noise)
            k = self.world.karel + self.rng.normal(0.0, self.noise)
            cmd = self.ex.update(self.t, h, k, marker(self.t))
            self.log.append((self.t, cmd, self.world.humanoid.copy(), self.world.karel.copy()))
            if cmd.ir is not None:
                self.world.set_command(cmd.ir)
            self.world.set_wheel_speeds(*cmd.wheels)
            if self.ex.state in ("done", "failed") or (until_replan and cmd.replan is not None):
                return cmd
            for _ in range(5):
                self.world.step(0.01)
            self.i += 1
            self.t = self.i * 0.05
        raise AssertionError(f"not finished after {t_max} s: {self.ex.status()}")


def goal_error(sim, goal):
    h = sim.world.humanoid
    dth = math.remainder(h[2] - math.radians(goal[2]), 2 * math.pi)
    return math.hypot(h[0] - goal[0], h[1] - goal[1]), abs(math.degrees(dth))


@pytest.mark.parametrize("seed, gain", [(1, None), (2, None), (3, 1.1), (4, 0.9)])
def test_plan_is_executed_to_the_goal(seed, gain):
    """Humanoid within 0.10 m / 15° of the goal; gait gains forced to ±10% in two cases."""
    plan = make_plan(H0, K0, MOVES)
    sim = Sim(seed=seed)
    sim.ex.load(plan)

    def force_gain(s):
        if gain is not None:
            s.world.command_gain = (gain, gain)

    sim.run(hook=force_gain)
    goal = plan["steps"][-1]["humanoid"]
    d, dth = goal_error(sim, goal)
    assert sim.ex.state == "done" and sim.ex.reason == "goal_reached"
    assert d < 0.10 and dth < 15.0
    assert sim.ex.replans == 0
    kgoal = plan["steps"][-1]["karel"]
    assert math.hypot(sim.world.karel[0] - kgoal[0], sim.world.karel[1] - kgoal[1]) < 0.05
    # the team stayed close to the plan, so the camera-marker distance stayed near its 0.2-0.6 m band
    for _, _, h, k in sim.log:
        dist = math.hypot(h[0] - k[0] - 0.08 * math.cos(k[2]), h[1] - k[1] - 0.08 * math.sin(k[2]))
        assert 0.15 < dist < 0.65
    status = sim.log[-1][1].status
    assert status["progress"] == 1.0 and status["segments"] == 11 and status["segment"] == 10


def test_one_robot_moves_at_a_time_and_commands_repeat():
    sim = Sim(seed=5, cfg=ExecutorConfig(karel_gaze=False))
    sim.ex.load(make_plan(H0, K0, MOVES))
    sim.run()
    humanoid_cycles = karel_cycles = 0
    for _, cmd, _, _ in sim.log:
        assert cmd.ir is not None                       # repeated every cycle: never stale
        if cmd.ir in MOVING:
            humanoid_cycles += 1
            assert cmd.wheels == (0.0, 0.0)
        if cmd.wheels != (0.0, 0.0):
            karel_cycles += 1
            assert cmd.ir == "stop"
    assert humanoid_cycles > 40 and karel_cycles > 40
    progress = [c.status["progress"] for _, c, _, _ in sim.log]
    assert all(b >= a - 0.02 for a, b in zip(progress, progress[1:]))


@pytest.mark.parametrize("gap", [0.25, 0.4])          # the gap stays below ir_stale_s (0.45 s)
@pytest.mark.parametrize("chain", [True, False])
def test_min_gap_between_different_ir_codes(gap, chain):
    # single-step humanoid segments (0.25 s walks) make the gap bind; a walk right after a turn replaces
    # the turn's code without a stop between (humanoid_chain_turns), else every move ends with a stop
    moves = [("humanoid_forward", 1), ("humanoid_backward", 1), ("humanoid_turn_left", 1),
             ("humanoid_forward", 1), ("karel_forward", 1), ("humanoid_turn_right", 1), ("humanoid_forward", 2)]
    cfg = ExecutorConfig(min_gap_s=gap, humanoid_settle_s=max(0.3, gap), drift_pos_m=0.1,
                         humanoid_chain_turns=chain)
    sim = Sim(seed=6, cfg=cfg)
    sim.ex.load(make_plan(H0, K0, moves))
    sim.run()
    codes = [(sim.log[0][0], sim.log[0][1].ir)]
    codes += [(t, c.ir) for (t, c, _, _), (_, prev, _, _) in zip(sim.log[1:], sim.log) if c.ir != prev.ir]
    turn_stop = [] if chain else ["stop"]
    assert [ir for _, ir in codes] == ["forward", "stop", "backward", "stop", "turn_left", *turn_stop, "forward",
                                       "stop", "turn_right", *turn_stop, "forward", "stop"]
    times = [t for t, _ in codes]
    assert min(b - a for a, b in zip(times, times[1:])) >= gap - 1e-9
    assert sim.ex.state == "done"


def test_large_drift_triggers_replan_and_stops_both():
    plan = make_plan(H0, K0, MOVES)
    sim = Sim(seed=7)
    sim.ex.load(plan)
    pushed = []

    def push(s):   # shove the humanoid sideways while it walks its 30° leg (segment 4)
        st = s.ex.status()
        if not pushed and st["segment"] == 3 and st["segment_progress"] > 0.3:
            s.world.humanoid = s.world.humanoid + np.array([0.0, 0.15, 0.0])
            pushed.append(s.t)

    cmd = sim.run(hook=push)
    assert pushed and cmd.replan is not None
    assert cmd.replan.reason == "drift" and "humanoid" in cmd.replan.detail
    assert sim.ex.state == "replanning" and cmd.status["replans"] == 1
    assert pushed[0] < cmd.replan.time_s < pushed[0] + 1.0
    after = [c for t, c, _, _ in sim.log if t > pushed[0] + 0.3]
    assert after and all(c.ir == "stop" and c.wheels == (0.0, 0.0) for c in after)
    assert abs(cmd.replan.humanoid[1] - sim.world.humanoid[1]) < 0.02      # the request carries the estimate
    assert cmd.replan.start_poses()["humanoid"][2] == pytest.approx(math.degrees(cmd.replan.humanoid[2]))


def test_small_disturbance_does_not_replan():
    sim = Sim(seed=8)
    plan = make_plan(H0, K0, MOVES)
    sim.ex.load(plan)
    done = []

    def nudge(s):
        if not done and s.t > 6.0:
            s.world.humanoid = s.world.humanoid + np.array([0.0, 0.03, 0.0])
            done.append(1)

    sim.run(hook=nudge)
    assert done and sim.ex.state == "done" and sim.ex.replans == 0


def replan_humanoid(req, goal, k):
    """A stand-in planner: from the request's humanoid estimate, turn to ±90°, walk out the y error, turn back,
    walk out the x error (Karel still)."""
    hx, hy = round(req.humanoid[0] / 0.02) * 0.02, round(req.humanoid[1] / 0.02) * 0.02
    hth = round(math.degrees(req.humanoid[2]) / 30.0) * 30.0
    assert hth == 0.0
    ny, nx = round((goal[1] - hy) / 0.02), round((goal[0] - hx) / 0.02)
    turn = "humanoid_turn_left" if ny > 0 else "humanoid_turn_right"
    back = "humanoid_turn_right" if ny > 0 else "humanoid_turn_left"
    moves = [(turn, 3), ("humanoid_forward", abs(ny)), (back, 3),
             ("humanoid_forward" if nx > 0 else "humanoid_backward", abs(nx))]
    return make_plan((hx, hy, hth), k, [m for m in moves if m[1]])


def test_replan_then_load_reaches_the_goal():
    h0, k0 = (2.0, 1.5, 0.0), (1.5, 1.5, 0.0)
    plan = make_plan(h0, k0, [("humanoid_forward", 15)])
    goal = plan["steps"][-1]["humanoid"]
    sim = Sim(h0, k0, seed=9)
    sim.ex.load(plan)
    pushed = []

    def push(s):
        if not pushed and s.t > 1.5:
            s.world.humanoid = s.world.humanoid + np.array([0.0, -0.12, 0.0])
            pushed.append(s.t)

    cmd = sim.run(hook=push)
    assert cmd.replan is not None and cmd.replan.reason == "drift"
    sim.ex.load(replan_humanoid(cmd.replan, goal, k0))
    assert sim.ex.state == "running" and sim.ex.pending_replan is None
    sim.run()
    d, dth = goal_error(sim, goal)
    assert sim.ex.state == "done" and sim.ex.replans == 1
    assert d < 0.10 and dth < 15.0


def test_marker_lost_beyond_timeout_triggers_replan():
    cfg = ExecutorConfig(marker_timeout_s=1.5)
    sim = Sim(seed=10, cfg=cfg)
    sim.ex.load(make_plan(H0, K0, MOVES))
    cmd = sim.run(marker=lambda t: t < 3.0)
    assert cmd.replan is not None and cmd.replan.reason == "marker_lost"
    last_seen = max(t for t, _, _, _ in sim.log if t < 3.0)
    triggered = next(t for t, c, _, _ in sim.log if c.status["state"] == "replanning")
    assert last_seen + 1.5 < triggered <= last_seen + 1.5 + 0.05 + 1e-9      # the first cycle past the timeout
    assert cmd.replan.time_s <= triggered + 0.3 + 0.25 + 0.1     # settle (and a possible IR gap)
    assert all(c.ir == "stop" and c.wheels == (0.0, 0.0) for t, c, _, _ in sim.log if t > triggered + 0.3)


def test_marker_dropout_shorter_than_timeout_is_tolerated():
    sim = Sim(seed=11, cfg=ExecutorConfig(marker_timeout_s=1.5))
    sim.ex.load(make_plan(H0, K0, MOVES))
    sim.run(marker=lambda t: not (3.0 <= t < 4.2 or 8.0 <= t < 9.2))
    assert sim.ex.state == "done" and sim.ex.replans == 0


def test_karel_controller_tracks_its_legs_despite_wheel_errors():
    moves = [("karel_forward", 10), ("karel_turn_left", 2), ("karel_forward", 8), ("karel_turn_right", 3),
             ("karel_backward", 6), ("karel_turn_left", 1)]
    sim = Sim(h0=(3.0, 3.0, 0.0), k0=(2.0, 2.0, 0.0), seed=12,
              karel={"wheel_radius_right_frac": 0.03, "wheel_radius_left_frac": -0.03, "slip_per_step_frac": 0.05})
    plan = make_plan((3.0, 3.0, 0.0), (2.0, 2.0, 0.0), moves)
    sim.ex.load(plan)
    sim.run(marker=lambda t: True)
    assert sim.ex.state == "done"
    end = plan["steps"][-1]["karel"]
    k = sim.world.karel
    assert math.hypot(k[0] - 2.0, k[1] - 2.0) > 0.2                     # it really moved
    assert math.hypot(k[0] - end[0], k[1] - end[1]) < 0.02
    assert abs(math.degrees(math.remainder(k[2] - math.radians(end[2]), 2 * math.pi))) < 4.0


def test_heading_off_before_a_walk_is_aligned_first():
    """Started 12° off the planned heading, the humanoid turns back before walking (the walk's code replacing
    the turn's), then reaches the goal."""
    h0 = (2.0, 1.5, 12.0)
    plan = make_plan((2.0, 1.5, 0.0), K0, [("humanoid_forward", 10)])
    sim = Sim(h0=h0, seed=13)
    sim.ex.load(plan)
    sim.run()
    codes = [c.ir for (_, c, _, _), (_, prev, _, _) in zip(sim.log[1:], sim.log) if c.ir != prev.ir]
    assert sim.log[0][1].ir == "turn_right" and codes[:2] == ["forward", "stop"]
    d, dth = goal_error(sim, plan["steps"][-1]["humanoid"])
    assert sim.ex.state == "done" and d < 0.03 and dth < 5.0


def test_a_walk_started_off_its_line_aims_at_the_segments_end():
    """The humanoid stands 3.5 cm left of its planned 0.36 m walk, on the planned heading (plan start given):
    walking on would end 3.5 cm off, so it turns toward the segment's end first and ends near it; with the
    lateral rule off it walks straight and ends off. 1 cm off is walked as it stands."""
    plan = make_plan(H0, K0, [("humanoid_forward", 18)])
    plan["start"] = {"humanoid": list(H0), "karel": list(K0)}
    end = plan["steps"][-1]["humanoid"]

    def walk(offset_m: float, cfg: ExecutorConfig | None = None) -> tuple[list, float]:
        sim = Sim(h0=(H0[0], H0[1] + offset_m, 0.0), seed=15, est_noise=(0.0005, 0.1), cfg=cfg)
        sim.ex.load(plan)
        sim.run()
        assert sim.ex.state == "done"
        codes = [c.ir for (_, c, _, _), (_, prev, _, _) in zip(sim.log[1:], sim.log) if c.ir != prev.ir]
        return [sim.log[0][1].ir, *codes], abs(sim.world.humanoid[1] - end[1])

    codes, off = walk(0.035)
    assert codes[0] == "turn_right" and "forward" in codes and off < 0.02, (codes, off)
    codes, off_straight = walk(0.035, ExecutorConfig(align_lateral_m=1.0))
    assert codes[0] == "forward" and off_straight > 0.03 and off < off_straight - 0.015, (codes, off_straight)
    codes, _ = walk(0.01)
    assert codes[0] == "forward", codes


def test_karel_standing_turns_to_keep_the_walking_humanoid_in_view():
    """The humanoid turns 60° left and walks 0.3 m while Karel stands: the humanoid's bearing from the camera
    grows to 29°. With the gaze on, Karel turns toward it in place (the wheels turning while the humanoid
    walks), never more than karel_gaze_max_deg off its planned heading, and the bearing stays within
    karel_gaze_start_deg; the plan holds (no re-plan) either way."""
    plan = make_plan(H0, K0, [("humanoid_turn_left", 2), ("humanoid_forward", 15)])

    def walk(gaze: bool) -> tuple[Sim, float]:
        sim = Sim(seed=16, cfg=ExecutorConfig(karel_gaze=gaze))
        sim.ex.load(plan)
        sim.run()
        assert sim.ex.state == "done" and sim.ex.replans == 0, sim.ex.status()
        bearings = []
        for _, _, h, k in sim.log:
            cx, cy = k[0] + 0.08 * math.cos(k[2]), k[1] + 0.08 * math.sin(k[2])
            bearings.append(abs(math.degrees(math.remainder(math.atan2(h[1] - cy, h[0] - cx) - k[2], 2 * math.pi))))
        return sim, max(bearings)

    still, widest_still = walk(False)
    gazing, widest = walk(True)
    start = ExecutorConfig().karel_gaze_start_deg
    assert widest_still > start + 3.0 and widest <= start + 1.0, (widest_still, widest)
    assert any(cmd.ir == "forward" and cmd.wheels != (0.0, 0.0) for _, cmd, _, _ in gazing.log)
    assert all(abs(math.degrees(k[2])) <= ExecutorConfig().karel_gaze_max_deg + 1.0 for _, _, _, k in gazing.log)
    assert all(cmd.wheels == (0.0, 0.0) for _, cmd, _, _ in still.log)


def _gaze_until_still(bearing_deg: float, psi_deg: float, balance: bool, distance_m: float = 0.4
                      ) -> tuple[float, float, float]:
    """Karel at the origin facing +x, the humanoid ``distance_m`` from the camera at ``bearing_deg`` (left
    > 0) with heading ψ = ``psi_deg`` relative to Karel; Karel turns at the gaze's rate (20 Hz) until it
    stops. Returns (bearing, ψ, Karel's turn), degrees."""
    cfg = ExecutorConfig(karel_gaze_balance=balance)
    b = math.radians(bearing_deg)
    h = (0.08 + distance_m * math.cos(b), distance_m * math.sin(b), math.radians(psi_deg))
    k, gazing = [0.0, 0.0, 0.0], False
    for _ in range(400):
        gazing, w = gaze_rate(h, tuple(k), 0.0, gazing, cfg, 0.08)
        if w == 0.0:
            break
        k[2] += w / cfg.rate_hz
    cx, cy = 0.08 * math.cos(k[2]), 0.08 * math.sin(k[2])
    return (math.degrees(math.remainder(math.atan2(h[1] - cy, h[0] - cx) - k[2], 2 * math.pi)),
            math.degrees(math.remainder(h[2] - k[2], 2 * math.pi)), math.degrees(k[2]))


def test_the_balanced_gaze_keeps_bearing_and_marker_angle_alike_inside_their_limits():
    """The humanoid 20° left of the camera's axis, its heading 40° left of Karel's (ψ near the thesis's
    45°): centring the bearing does nothing (it is within 25°), the balanced gaze turns Karel left until
    both are within 32°. Where the two already balance (β = 30°, ψ = −30°) the balanced gaze leaves Karel
    still, while centring turns it until ψ reaches its guard (35°). Close by it does not turn toward the
    humanoid: that would bring the camera, ahead of Karel's centre, nearer still."""
    _, _, turned = _gaze_until_still(20.0, 40.0, balance=False)
    assert turned == 0.0
    b, psi, turned = _gaze_until_still(20.0, 40.0, balance=True)
    assert 8.0 < turned <= ExecutorConfig().karel_gaze_max_deg + 0.5, (b, psi, turned)
    assert max(abs(b), abs(psi)) < 32.0, (b, psi, turned)
    b, psi, turned = _gaze_until_still(30.0, -30.0, balance=True)
    assert abs(turned) < 3.0, (b, psi, turned)
    b, psi, turned = _gaze_until_still(30.0, -30.0, balance=False)
    assert turned > 3.0 and abs(psi) > 33.0, (b, psi, turned)
    # close by, turning toward the humanoid would bring the camera nearer than karel_gaze_min_distance_m
    _, _, turned = _gaze_until_still(20.0, 40.0, balance=True, distance_m=0.23)
    assert turned == 0.0


def test_karel_converges_onto_its_line_from_a_side_offset():
    """Karel starts 3 cm left of its planned leg (plan start given): the lateral term brings it onto the line."""
    plan = make_plan(H0, (1.3, 1.5, 0.0), [("karel_forward", 15)])
    plan["start"] = {"humanoid": list(H0), "karel": [1.3, 1.5, 0.0]}
    sim = Sim(k0=(1.3, 1.53, 0.0), seed=14)
    sim.ex.load(plan)
    sim.run()
    assert sim.ex.state == "done"
    assert abs(sim.world.karel[1] - 1.5) < 0.01 and abs(sim.world.karel[0] - 1.6) < 0.02


def test_humanoid_walks_a_30_degree_line_to_its_end():
    """At 30° the plan's steps go along the heading: after the turn the humanoid walks 0.83 m at 30°
    and ends on the plan."""
    moves = [("humanoid_turn_left", 1), ("karel_turn_left", 1), ("humanoid_forward", 12), ("karel_forward", 12),
             ("humanoid_forward", 12)]
    plan = make_plan(H0, K0, moves)
    sim = Sim(seed=15, cfg=ExecutorConfig(drift_pos_m=0.1))
    sim.ex.load(plan)
    sim.run()
    d, dth = goal_error(sim, plan["steps"][-1]["humanoid"])
    assert sim.ex.state == "done" and d < 0.025 and dth < 6.0


@pytest.mark.parametrize("lag", [0.0, 0.2])
def test_karel_brakes_into_each_leg_end_without_a_slow_tail(lag):
    """Karel's braking law (√(2·a·r) on the remainder left after the wheels' lag, docs/executor.md §4): a 0.2 m
    leg and a 60° turn each end within tolerance, overshooting by at most 1 cm / 4°, and each takes at most
    0.6 s more than at top speed (a P law's tail took about a second more); also with wheels that lag by
    0.2 s (the realistic profile's motor). The turn runs on into the leg after it without a settle."""
    plan = make_plan(H0, K0, [("karel_turn_left", 2), ("karel_forward", 10)])
    sim = Sim(seed=21, karel={"motor_lag_s": lag}, est_noise=(0.001, 0.2))
    sim.ex.load(plan)
    sim.run(t_max=20.0)
    assert sim.ex.state == "done"
    starts = {}
    for t, cmd, _, _ in sim.log:
        starts.setdefault(cmd.status["segment"], t)
    turn_s, leg_s = starts[1] - starts[0], sim.log[-1][0] - starts[1]
    cfg = ExecutorConfig()
    assert turn_s <= math.radians(60) / cfg.karel_turn_rate_radps + 0.6
    assert leg_s <= 0.2 / cfg.karel_speed_mps + 0.6 + cfg.karel_settle_s
    heading = [math.degrees(k[2]) for t, _, _, k in sim.log if t < starts[1] + 0.5]
    assert max(heading) <= 60.0 + (1.0 if lag == 0 else 4.0)      # 3.2° with lag 0.2 s, the lead 0.1 s
    x_end = plan["steps"][-1]["karel"][0]
    k = sim.world.karel
    assert max(k[0] for _, _, _, k in sim.log) <= x_end + 0.01
    assert abs(k[0] - x_end) <= cfg.karel_pos_tol_m + 0.005
