"""A stalled Karel (services/karel_ekf/stall.py): its wheels turn, its view of the floor stands still.

The monitor on made-up detections of the model grid (x·cos α + y·sin α = ρ in Karel's frame), then the
deployed karel_ekf node on the LocalBus fed wheel samples of a forward drive and a camera's lines.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.deployed import deployed
from services.karel_ekf.odometry import ArcOdometry
from services.karel_ekf.stall import StallConfig, StallMonitor, moved_line
from shared import topics
from shared.messages import Lines, Ticks
from shared.models import Models
from tests.integration.harness import ROOT

KAREL = Models().karel
ODO = ArcOdometry.from_model(KAREL)
STEP_RAD = 0.2          # a wheel sample's rotation of both wheels: ~7 mm forward


def grid_lines(x: float, y: float, th: float, xs=(1.0, 2.0), ys=(1.0,)) -> list[tuple[float, float]]:
    """The grid lines x = c and y = c as Karel at (x, y, θ) sees them, normalized ρ ≥ 0."""
    out = []
    for c in xs:                    # x = c: normal +x in W, α = −θ, ρ = c − x·1 (from Karel) ...
        out.append((c - x, -th))
    for c in ys:
        out.append((c - y, math.pi / 2 - th))
    return [(r, math.remainder(a, 2 * math.pi)) if r >= 0 else (-r, math.remainder(a + math.pi, 2 * math.pi))
            for r, a in out]


def drive(mon: StallMonitor, frames: int, seen) -> list[bool]:
    """``frames`` frames, two wheel samples before each; ``seen(i)``: frame i's lines."""
    found = []
    for i in range(frames):
        for _ in range(2):
            mon.wheels(STEP_RAD, STEP_RAD)
        found.append(mon.frame(i, seen(i)))
    return found


def forward_m(samples: int) -> float:
    return samples * ODO.body(STEP_RAD, STEP_RAD)[0]


def test_moved_line_is_the_line_seen_from_the_moved_frame():
    assert moved_line((1.0, 0.0), 0.1, 0.0, 0.0) == pytest.approx((0.9, 0.0))
    assert moved_line((1.0, math.pi / 2), 0.1, 0.0, 0.0) == pytest.approx((1.0, math.pi / 2))   # parallel: unmoved
    assert moved_line((1.0, 0.0), 0.0, 0.0, 0.1) == pytest.approx((1.0, -0.1))


def test_lines_that_stand_still_while_the_wheels_drive_on_are_a_stall():
    mon = StallMonitor(StallConfig(), ODO)
    still = grid_lines(0.5, 0.5, 0.0)
    found = drive(mon, 40, lambda i: still)
    assert sum(found) == 1 and mon.stalled and mon.stalls == 1
    first = found.index(True)
    assert forward_m(2 * (first + 1)) <= 0.1 + 1e-9  # found within 10 cm of the wheels' travel
    assert mon.since_ns == 0                          # from the first still frame on


def test_lines_that_move_as_the_wheels_say_are_no_stall_and_end_one():
    mon = StallMonitor(StallConfig(), ODO)
    step = forward_m(2)
    assert not any(drive(mon, 60, lambda i: grid_lines(0.5 + (i + 1) * step, 0.5, 0.0)))
    assert mon.checks > 5 and not mon.stalled
    mon2 = StallMonitor(StallConfig(), ODO)
    drive(mon2, 20, lambda i: grid_lines(0.5, 0.5, 0.0))
    assert mon2.stalled
    drive(mon2, 20, lambda i: grid_lines(0.5 + (i + 1) * step, 0.5, 0.0))   # free again: it drives on
    assert not mon2.stalled and mon2.stalls == 1


def test_a_stalled_karel_turning_in_place_stays_stalled_until_it_moves_again():
    """Karel's footprint is round: a box stops its motion, not its turn. Stalled, it turns 40° in place (the
    lines turning as the wheels say) and is still stalled; then it drives off, the lines moving: free."""
    mon = StallMonitor(StallConfig(), ODO)
    drive(mon, 20, lambda i: grid_lines(0.5, 0.5, 0.0))
    assert mon.stalled
    turn = ODO.body(STEP_RAD, -STEP_RAD)[1]         # one sample's turn in place
    th, i = 0.0, 100
    while math.degrees(th) < 40:
        mon.wheels(STEP_RAD, -STEP_RAD)
        th += turn
        i += 1
        mon.frame(i, grid_lines(0.5, 0.5, th))
    assert mon.stalled and i > 105
    step = forward_m(2)
    drive(mon, 20, lambda i: grid_lines(0.5 + (i + 1) * step * math.cos(th), 0.5 + (i + 1) * step * math.sin(th), th))
    assert not mon.stalled and mon.stalls == 1


def test_what_moves_with_karel_or_along_its_way_says_nothing():
    step = forward_m(2)
    # a line that stays put in Karel's frame (an edge of the humanoid it follows) beside floor lines that move
    mon = StallMonitor(StallConfig(), ODO)
    drive(mon, 60, lambda i: grid_lines(0.5 + (i + 1) * step, 0.5, 0.0) + [(0.35, 0.3)])
    assert mon.stalls == 0
    # only lines along the way (y = c, driving along x): nothing to check, never a stall
    mon = StallMonitor(StallConfig(), ODO)
    drive(mon, 60, lambda i: grid_lines(0.5, 0.5, 0.0, xs=(), ys=(1.0, 0.0)))
    assert mon.checks == 0 and mon.stalls == 0
    # one line across the way standing still is enough by default, not with min_lines 2
    for min_lines, stalls in ((1, 1), (2, 0)):
        mon = StallMonitor(StallConfig(min_lines=min_lines), ODO)
        drive(mon, 60, lambda i: grid_lines(0.5, 0.5, 0.0, xs=(1.0,), ys=()))
        assert mon.checks > 0 and mon.stalls == stalls, min_lines


def test_the_node_keeps_a_stalled_karel_where_it_stands_and_says_so():
    """Wheels driving forward 0.05 m/s for 6 s; the camera sees the grid from where Karel truly is: standing
    at its start (a stall), or moving with its wheels. Stalled, the EKF's pose stays within 10 cm of the start
    (the odometry-only baseline runs 0.3 m away) and the status says "stalled"."""
    def run(stands: bool):
        bus, nodes = deployed(ROOT / "deploy/sim.toml", ["karel_ekf"])
        node = nodes["karel_ekf"]
        x0, y0, th0 = node.ekf.mu
        poses, odom, statuses = [], [], []
        bus.tap(topics.KAREL_POSE, lambda m: poses.append(m.pose.copy()))
        bus.tap(topics.KAREL_POSE_ODOM, lambda m: odom.append(m.pose.copy()))
        bus.tap(topics.KAREL_EKF_STATUS, statuses.append)
        per_rev = 4096
        dtheta = 0.05 / KAREL.wheel_radius_right_m * 0.02          # 0.05 m/s in 20 ms
        ticks = 0.0
        for i in range(300):
            ticks += dtheta / (2 * math.pi) * per_rev
            bus.publish(topics.TICKS, Ticks(stamp_ns=bus.now_ns, right=round(ticks), left=round(ticks),
                                            ticks_per_rev=per_rev))
            if i % 4 == 0:
                x = x0 if stands else x0 + ticks / per_rev * 2 * math.pi * KAREL.wheel_radius_right_m
                z = np.array(grid_lines(x, y0, th0, xs=(math.floor(x0) + 1.0, math.floor(x0) + 2.0),
                                        ys=(math.floor(y0) + 1.0,)))
                bus.publish(topics.LINES, Lines(stamp_ns=bus.now_ns, lines=z, segments=np.zeros((len(z), 4))))
            bus.run_for(0.02)
        return (math.hypot(poses[-1][0] - x0, poses[-1][1] - y0), math.hypot(odom[-1][0] - x0, odom[-1][1] - y0),
                node.counters.get("stalls", 0), statuses[-1])

    moved, odom_moved, stalls, status = run(stands=True)
    assert odom_moved > 0.25 and moved < 0.10 and stalls == 1, (moved, odom_moved, stalls)
    assert status.state == "stalled" and status.fields["stalled"] and status.fields["stalls"] == 1
    moved, odom_moved, stalls, status = run(stands=False)
    assert moved > 0.25 and stalls == 0 and status.state == "running", (moved, stalls, status.state)
