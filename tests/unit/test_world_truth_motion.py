"""The simulator's true physics (services/world/core.py) against closed-form expectations.

Each test builds a World from an explicit truth (no noise unless the test is
about noise), drives it with a known command sequence and checks a number a
real robot with those parameters would show.
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from services.world.config import Disturbance, WorldConfig
from services.world.core import World
from services.world.truth import (
    HumanoidTruth,
    KarelTruth,
    Realized,
    RealizedHumanoid,
    RealizedKarel,
    WorldTruth,
    load_truth,
    realize,
)
from shared.arena import Arena, Rect

ARENA = Arena(Rect(0.0, 30.0, 0.0, 30.0, "border"))
QUIET_H = {"command_gain_std_frac": 0.0, "step_std_frac": 0.0}
DT = 0.01


def make(karel=None, humanoid=None, rk=None, rh=None, seed=1, k0=(2.0, 2.0, 0.0), h0=(20.0, 20.0, 0.0),
         disturbance=None):
    """A World from explicit truth; rk/rh override the per-run draw (default: nominal sizes, unit gains)."""
    kt, ht = KarelTruth(**(karel or {})), HumanoidTruth(**{**QUIET_H, **(humanoid or {})})
    rk = RealizedKarel(**{"radius_right_m": kt.wheel_radius_m, "radius_left_m": kt.wheel_radius_m,
                          "separation_m": kt.wheel_separation_m, **(rk or {})})
    rh = RealizedHumanoid(**{"speed_gain": 1.0, "turn_gain": 1.0, "drift_rad_per_m": 0.0, **(rh or {})})
    realized = Realized(truth=WorldTruth(karel=kt, humanoid=ht), camera=None, karel=rk, humanoid=rh,
                        camera_latency_ms=0.0, seed=seed)
    cfg = WorldConfig(karel_start=k0, humanoid_start=h0, disturbance=disturbance or Disturbance())
    return World(cfg, realized, ARENA, seed)


def run(world, seconds, dt=DT):
    for _ in range(int(round(seconds / dt))):
        world.step(dt)


# --- Karel ---------------------------------------------------------------

def test_radius_error_bends_a_straight_drive_by_the_expected_heading():
    rr, rl, b = 0.0505, 0.0495, 0.30
    w = make(rk={"radius_right_m": rr, "radius_left_m": rl, "separation_m": b})
    w.set_wheel_speeds(8.0, 8.0)
    run(w, 3.0)
    phi = 8.0 * 3.0
    assert w.wheel_angles == pytest.approx([phi, phi])
    assert w.karel[2] == pytest.approx((rr - rl) * phi / b, rel=1e-6)
    # an arc of radius R = b (rr + rl) / (2 (rr - rl)): chord geometry of the end point
    dth = (rr - rl) * phi / b
    R = b * (rr + rl) / (2 * (rr - rl))
    assert w.karel[0] - 2.0 == pytest.approx(R * math.sin(dth), rel=1e-4)
    assert w.karel[1] - 2.0 == pytest.approx(R * (1 - math.cos(dth)), rel=1e-3)


def test_motor_lag_reaches_63_percent_after_one_time_constant():
    tau = 0.2
    w = make(karel={"motor_lag_s": tau})
    w.set_wheel_speeds(5.0, -5.0)
    run(w, tau)
    assert w.wheel_speeds_radps == pytest.approx([5.0 * (1 - math.exp(-1)), -5.0 * (1 - math.exp(-1))], rel=1e-3)
    # the angle integrates the lagged speed: u (t - tau (1 - e^(-t/tau)))
    assert w.wheel_angles[0] == pytest.approx(5.0 * (tau - tau * (1 - math.exp(-1))), rel=1e-3)
    run(w, 5 * tau)
    assert w.wheel_speeds_radps[0] == pytest.approx(5.0, rel=0.01)


def test_an_undriven_wheel_stops_dead_below_the_stop_speed():
    tau, stop = 0.2, 0.2
    coasting, held = make(karel={"motor_lag_s": tau}), make(karel={"motor_lag_s": tau, "stop_speed_radps": stop})
    for w in (coasting, held):
        w.set_wheel_speeds(5.0, 5.0)
        run(w, 2.0)
        w.set_wheel_speeds(0.0, 0.0)
    t_stop = tau * math.log(5.0 / stop)             # when the lagged speed falls below the stop speed
    run(held, t_stop - 0.05)
    assert held.wheel_speeds_radps[0] > stop        # still turning just before
    run(held, 0.1)
    run(coasting, t_stop + 0.05)
    assert list(held.wheel_speeds_radps) == [0.0, 0.0]          # exactly: Karel stands still
    assert 0.0 < coasting.wheel_speeds_radps[0] < stop         # without friction it creeps on
    pose = held.karel.copy()
    run(held, 1.0)
    assert np.array_equal(held.karel, pose)


def test_no_lag_follows_the_set_point_at_once_and_clips_at_max_speed():
    w = make(karel={"max_wheel_speed_radps": 10.0})
    w.set_wheel_speeds(50.0, 3.0)
    w.step(DT)
    assert w.wheel_speeds_radps == pytest.approx([10.0, 3.0])
    assert w.wheel_angles == pytest.approx([0.1, 0.03])


def _heading_after(seed, slip_frac, seconds, karel_extra=None):
    w = make(karel={"slip_frac_of_distance": slip_frac, **(karel_extra or {})}, seed=seed)
    w.set_wheel_speeds(10.0, 10.0)                  # 0.5 m/s: 1 m wheel travel in 2 s
    out = []
    for s in seconds:
        run(w, s - w.t_s, dt=0.02)
        out.append(w.karel[2])
    return out


def test_random_walk_slip_grows_with_the_square_root_of_distance():
    f, b, n = 0.02, 0.30, 150
    th = np.array([_heading_after(seed, f, (2.0, 4.0)) for seed in range(n)])
    s1, s2 = th.std(axis=0)
    # heading error = (e_r - e_l) / b, each e ~ N(0, f² L): σ_θ = f sqrt(2 L) / b
    assert s1 == pytest.approx(f * math.sqrt(2 * 1.0) / b, rel=0.2)
    assert s2 / s1 == pytest.approx(math.sqrt(2.0), rel=0.15)
    assert abs(th[:, 0].mean()) < 3 * s1 / math.sqrt(n)


def test_disturbance_zone_multiplies_the_slip_variance():
    zone = Disturbance(centre_m=(2.0, 2.0), radius_m=5.0, slip_variance_factor=9.0)
    spread = []
    for dist in (None, zone):
        hs = []
        for seed in range(60):
            w = make(karel={"slip_per_step_frac": 0.05}, seed=seed, disturbance=dist)
            w.set_wheel_speeds(10.0, 10.0)
            run(w, 1.0, dt=0.02)
            hs.append(w.karel[2])
        spread.append(np.std(hs))
    assert spread[1] / spread[0] == pytest.approx(3.0, rel=0.3)


def test_encoders_count_with_the_true_resolution():
    w = make(karel={"ticks_per_rev": 1000})
    w.set_wheel_speeds(2 * math.pi, -math.pi)      # one turn / half a turn backwards per second
    run(w, 1.0)
    assert w.wheel_angles == pytest.approx([2 * math.pi, -math.pi])
    w.step(0.0023)                                 # + 2.3 / - 1.15 counts
    assert w.encoder_counts() == (1002, -502)
    assert w.encoder_counts() == tuple(math.floor(a / (2 * math.pi / 1000)) for a in w.wheel_angles)


def test_collision_with_the_other_robot_is_refused_and_counted():
    w = make(k0=(2.0, 2.0, 0.0), h0=(2.3, 2.0, 0.0))   # footprints 0.15 + 0.12 = 0.27 m
    w.set_wheel_speeds(10.0, 10.0)
    run(w, 0.5)
    assert w.karel[0] < 2.3 - 0.27 + 1e-9 and w.blocked["karel"] > 0


def test_a_blocked_karel_keeps_its_turn_and_its_wheels_turn_on():
    """Pressed against the humanoid, Karel driving an arc stays where it is, but turns (its footprint is
    round) and its encoders count its wheels' slip."""
    w = make(k0=(2.0, 2.0, 0.0), h0=(2.28, 2.0, 0.0))
    w.set_wheel_speeds(12.0, 8.0)
    run(w, 0.5)
    assert w.blocked["karel"] > 0
    assert math.hypot(w.karel[0] - 2.0, w.karel[1] - 2.0) < 0.01
    assert w.karel[2] > math.radians(10)
    assert min(w.wheel_angles) > 3.0


# --- humanoid ------------------------------------------------------------

def test_per_run_speed_gain_shows_in_the_distance_walked():
    w = make(rh={"speed_gain": 1.2})
    w.set_command("forward")
    run(w, 10.0)
    assert w.humanoid[0] - 20.0 == pytest.approx(0.08 * 1.2 * 10.0, rel=1e-6)
    assert w.humanoid[1] == pytest.approx(20.0) and w.humanoid[2] == pytest.approx(0.0)


def test_turn_gain_shows_in_the_angle_turned():
    w = make(rh={"turn_gain": 0.8})
    w.set_command("turn_left")
    run(w, 2.0)
    assert w.humanoid[2] == pytest.approx(0.5 * 0.8 * 2.0, rel=1e-6)
    assert w.humanoid[:2] == pytest.approx([20.0, 20.0])


def test_drift_bends_a_straight_walk_by_drift_l_squared_over_two():
    k = 0.1                                               # rad/m
    w = make(rh={"drift_rad_per_m": k}, humanoid={"walk_speed_mps": 0.1})
    w.set_command("forward")
    run(w, 10.0)                                          # L = 1 m
    assert w.humanoid[2] == pytest.approx(k * 1.0, rel=1e-6)
    assert w.humanoid[1] - 20.0 == pytest.approx(k * 1.0 ** 2 / 2, rel=0.02)


def test_command_gain_is_drawn_per_new_command_only():
    w = make(humanoid={"command_gain_std_frac": 0.1})
    w.set_command("forward")
    g = w.command_gain
    assert g != (1.0, 1.0)
    w.set_command("forward")                              # a repeat: same gait
    assert w.command_gain == g
    w.set_command("stop")
    assert w.command_gain != g


def test_ir_code_time_and_start_delay_postpone_a_walk_and_stop_fades():
    w = make(humanoid={"ir_code_ms": 28.0, "start_delay_s": 0.3, "stop_delay_s": 0.4})
    w.set_command("forward")
    run(w, 0.32)
    assert w.humanoid[0] == pytest.approx(20.0)           # still standing at 0.32 s < 0.328 s
    run(w, 1.68)                                          # t = 2.0 s
    assert w.humanoid[0] - 20.0 == pytest.approx(0.08 * (2.0 - 0.328), abs=1e-4)
    x_stop = w.humanoid[0]
    w.set_command("stop")
    run(w, 1.0)
    # 28 ms more at full speed, then a linear fade over 0.4 s: half of it
    assert w.humanoid[0] - x_stop == pytest.approx(0.08 * (0.028 + 0.2), abs=1e-4)


def test_turn_in_place_shuffles_the_centre_by_the_configured_amount():
    d = []
    for seed in range(150):
        w = make(humanoid={"turn_displacement_m": 0.03}, seed=seed)
        w.set_command("turn_left")
        run(w, 2 * math.pi / 0.5, dt=0.05)                # one full turn
        d.append(w.humanoid[:2] - 20.0)
    rms = math.sqrt(np.mean(np.sum(np.square(d), axis=1)))
    assert rms == pytest.approx(0.03, rel=0.2)


def _loss_rate(karel_xy, n=4000, **hum):
    w = make(humanoid={"ir_loss_range_m": 3.0, **hum}, k0=(*karel_xy, 0.0), h0=(20.0, 20.0, 0.0))
    for i in range(n):
        w.set_command("forward" if i % 2 else "stop")
    assert w.ir_lost + w.ir_received == n
    return w.ir_lost / n, w.ir_loss_probability()


def test_ir_loss_rate_matches_the_configured_probability():
    # behind the humanoid (it faces +x, its receiver -x) at 0.5 m: p = 0.2 (1 + 0.5/3)
    rate, p = _loss_rate((19.5, 20.0), ir_loss_frac=0.2)
    assert p == pytest.approx(0.2 * (1 + 0.5 / 3))
    assert abs(rate - p) < 3 * math.sqrt(p * (1 - p) / 4000)
    # 60° off the receiver's axis at 1 m: p = (0.05 + 0.1) (1 + 1/3)
    a = math.radians(60)
    rate, p = _loss_rate((20.0 - math.cos(a), 20.0 + math.sin(a)), ir_loss_frac=0.05, ir_loss_wide_frac=0.1)
    assert p == pytest.approx(0.15 * (1 + 1 / 3))
    assert abs(rate - p) < 3 * math.sqrt(p * (1 - p) / 4000)


def test_a_lost_code_leaves_the_humanoid_in_its_gait():
    w = make(humanoid={"ir_loss_frac": 0.5, "ir_loss_range_m": 3.0}, k0=(19.7, 20.0, 0.0))
    while not w.set_command("forward"):
        pass
    while w.set_command("stop"):                          # until a stop is lost ...
        while not w.set_command("forward"):
            pass
    assert w.command == "forward" and w.ir_lost > 0       # ... and the humanoid walks on
    x = w.humanoid[0]
    run(w, 1.0)
    assert w.humanoid[0] - x == pytest.approx(0.08, rel=1e-6)


def test_sway_and_roll_amplitudes_at_the_gait_frequency_and_fade_when_stopped():
    w = make(humanoid={"sway_m": 0.025, "roll_deg": 8.0, "gait_hz": 1.5})
    w.set_command("forward")
    run(w, 2.0)                                           # envelope settles (τ = 1/3 s)
    sway, roll = [], []
    for _ in range(400):
        w.step(DT)
        sway.append(w.sway_m)
        roll.append(w.roll_rad)
    sway, roll = np.array(sway), np.array(roll)
    assert sway.max() == pytest.approx(0.025, rel=0.03) and sway.min() == pytest.approx(-0.025, rel=0.03)
    assert np.abs(roll).max() == pytest.approx(math.radians(8.0), rel=0.03)
    crossings = np.count_nonzero(np.diff(np.sign(sway)) != 0)
    assert crossings == pytest.approx(2 * 1.5 * 4.0, abs=1)
    # the marker is beside the centre of the gait (+ = the humanoid's left; it faces +x)
    assert w.humanoid_marker()[1] - w.humanoid[1] == pytest.approx(w.sway_m)
    w.set_command("stop")
    run(w, 3.0)
    assert abs(w.sway_m) < 0.025 * 0.01 and abs(w.roll_rad) < math.radians(8.0) * 0.01


def test_humanoid_collision_is_refused():
    w = make(k0=(20.4, 20.0, 0.0), h0=(20.0, 20.0, 0.0))
    w.set_command("forward")
    run(w, 3.0)
    assert w.humanoid[0] <= 20.4 - 0.27 + 1e-9 and w.blocked["humanoid"] > 0


def test_humanoid_against_a_wall_slides_along_it_and_can_turn_away():
    # walking at 45° into the border x = 30: the step's x part is refused, its y part slides on
    w = make(h0=(29.5, 20.0, 45.0))
    w.set_command("forward")
    run(w, 12.0)
    r = w.ht.footprint_radius_m
    assert w.humanoid[0] <= 30.0 - r + 1e-9 and w.humanoid[0] > 30.0 - r - 0.03
    assert w.humanoid[1] > 20.0 + 0.3 and w.blocked["humanoid"] > 0
    # facing the wall head-on, it still turns in place, then walks away
    w = make(h0=(30.0 - r - 0.001, 20.0, 0.0))
    w.set_command("turn_left")
    run(w, math.pi / w.ht.turn_rate_radps)
    assert abs(math.degrees(w.humanoid[2])) > 150.0
    w.set_command("forward")
    run(w, 3.0)
    assert w.humanoid[0] < 30.0 - r - 0.1


# --- whole profiles ------------------------------------------------------

def _trajectory(realized, seed):
    cfg = WorldConfig(karel_start=(2.0, 2.0, 0.0), humanoid_start=(2.6, 2.0, 0.0))
    w = World(cfg, realized, ARENA, seed)
    out = []
    for i in range(300):
        if i % 50 == 0:
            w.set_command(["forward", "turn_left", "stop", "backward", "turn_right", "forward"][i // 50])
        w.set_wheel_speeds(6.0, 5.0 + (i % 7) * 0.2)
        w.step(DT)
        out.append(np.concatenate([w.karel, w.humanoid, w.wheel_angles, [w.sway_m, w.roll_rad, w.ir_lost]]))
    return np.array(out)


def test_equal_seeds_give_equal_runs_and_different_seeds_differ():
    realistic = realize(load_truth({"profile": "realistic"}), 5)
    a, b = _trajectory(realistic, 3), _trajectory(realistic, 3)
    assert np.array_equal(a, b)
    c = _trajectory(realistic, 4)
    assert not np.allclose(a, c)
    assert not np.array_equal(_trajectory(realize(load_truth({"profile": "realistic"}), 6), 3), a)


def test_ideal_profile_reproduces_the_old_simulator():
    """The old world: radii 0.05 (1 + 0.004) / 0.05 (1 - 0.003), 3 % slip per step, gait noise 5 % / 10 %,
    no lag, no delays, no IR loss."""
    ideal = realize(load_truth({}), 1)
    assert ideal.karel.radius_right_m == pytest.approx(0.05 * 1.004)
    assert ideal.karel.radius_left_m == pytest.approx(0.05 * 0.997)
    heads, walks = [], []
    for seed in range(20):
        w = World(WorldConfig(karel_start=(2.0, 2.0, 0.0), humanoid_start=(5.0, 5.0, 0.0)), ideal, ARENA, seed)
        w.set_wheel_speeds(10.0, 10.0)
        w.set_command("forward")
        w.step(DT)
        assert w.wheel_speeds_radps == pytest.approx([10.0, 10.0])      # no lag
        assert w.humanoid[0] > 5.0                                       # no delay
        run(w, 2.0 - DT)
        heads.append(w.karel[2])
        walks.append(w.humanoid[0] - 5.0)
    expected = 0.05 * (1.004 - 0.997) * 20.0 / 0.30
    assert np.mean(heads) == pytest.approx(expected, abs=0.006)
    assert np.mean(walks) == pytest.approx(0.16, rel=0.04) and 0.01 < np.std(walks) / 0.16 < 0.12


def test_the_world_is_written_apart_from_the_estimators():
    src = Path(__file__).resolve().parents[2] / "services" / "world" / "core.py"
    tree = ast.parse(src.read_text())
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            mods.add(node.module or "")
    for m in mods:
        assert not m.startswith(("services.karel_ekf", "services.humanoid_kf", "shared.models")), m
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} | \
            {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    assert not names & {"Models", "KarelModel", "HumanoidModel", "models"}


def test_the_world_node_steps_at_rate_hz_and_publishes_truth_at_truth_hz():
    from services.world.node import WorldNode
    from shared import topics
    from shared.localbus import LocalBus

    cfg = WorldConfig(rate_hz=100.0, truth_hz=40.0, karel_start=(2.0, 2.0, 0.0), humanoid_start=(20.0, 20.0, 0.0))
    world = make(k0=(2.0, 2.0, 0.0))
    steps = []
    step = world.step
    world.step = lambda dt: (steps.append(dt), step(dt))
    bus = LocalBus()
    node = bus.add(WorldNode(cfg, world))
    got = []
    bus.tap(topics.TRUTH_KAREL, lambda m: got.append(m.stamp_ns))
    bus.tap(topics.TRUTH_HUMANOID, lambda m: got.append(m.stamp_ns))
    bus.run_for(2.0)
    bus.stop()
    assert 195 <= len(steps) <= 201 and all(abs(dt - 0.01) < 1e-6 for dt in steps)
    stamps = sorted(set(got))
    assert len(got) == 2 * len(stamps)                   # both robots, same instants
    gaps = np.diff(stamps) * 1e-9
    assert 70 <= len(stamps) <= 81 and np.all((gaps > 0.0199) & (gaps < 0.0301))   # 40 Hz on a 10 ms step grid
    assert node.name == "world"
