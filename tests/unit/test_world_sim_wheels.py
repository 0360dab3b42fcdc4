"""The sim wheel backend counts the world's true wheel rotation with the TRUE encoder resolution,
and the humanoid truth message carries the sway and roll."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.wheels.backends import SimWheels, open_backend
from services.wheels.config import WheelsConfig
from services.wheels.node import WheelsNode
from services.world.config import WorldConfig
from services.world.truth import KarelTruth
from shared import codec, topics
from shared.localbus import LocalBus
from shared.messages import Truth, WheelCmd
from shared.models import KarelModel
from shared.node import Node


def test_sim_wheels_quantize_with_the_true_ticks_per_rev_not_the_model():
    bus, node = LocalBus(), Node("wheels")
    wheels = open_backend("sim", node, KarelModel(ticks_per_rev=4096), cfg=WheelsConfig(),
                          truth=KarelTruth(ticks_per_rev=360))
    drives = []
    bus.tap(topics.SIM_KAREL_DRIVE, drives.append)
    bus.add(node)
    assert isinstance(wheels, SimWheels) and wheels.ticks_per_rev == 360
    per = 2 * math.pi / 360
    bus.publish(topics.TRUTH_KAREL, Truth(stamp_ns=10, pose=np.zeros(3), wheel_angles=np.array([10.5 * per, -3.2 * per])))
    bus.run_for(0.0)
    t = bus.now_ns
    wheels.set_speeds(1.5, -0.5)                       # a new set point goes to the world at once
    assert wheels.poll(t) == [(10, 10, -4)]
    assert wheels.poll(t + 1) == []                    # same truth stamp: no new reading
    bus.run_for(0.0)
    assert [(d.stamp_ns, d.right_radps, d.left_radps) for d in drives] == [(t, 1.5, -0.5)]   # once
    refresh = int(SimWheels.DRIVE_REFRESH_S * 1e9)
    wheels.poll(t + refresh - 1)                       # unchanged: the world keeps it
    bus.run_until(t + refresh // 2)
    wheels.set_speeds(0.0, 0.0)                        # changed: sent at once, not at the next poll
    wheels.poll(t + refresh)                           # sent less than the refresh period ago: not again
    wheels.poll(t + refresh // 2 + refresh)            # unchanged for the refresh period: sent again
    bus.run_for(0.0)
    assert [(d.stamp_ns, d.right_radps) for d in drives] == [(t, 1.5), (t + refresh // 2, 0.0),
                                                             (t + refresh // 2 + refresh, 0.0)]
    assert SimWheels.DRIVE_REFRESH_S * 1e3 < WorldConfig().actuator_timeout_ms / 2   # never stopped by the world


def test_sim_wheels_publish_a_reading_when_the_truth_arrives_not_at_the_next_poll():
    bus = LocalBus()
    cfg = WheelsConfig(rate_hz=50.0)
    node = bus.add(WheelsNode(cfg, 4096, lambda n: open_backend("sim", n, KarelModel(), cfg, KarelTruth())))
    got = []
    bus.tap(topics.TICKS, lambda m: got.append((m.stamp_ns, bus.now_ns)))
    t0 = bus.now_ns + 3_000_000                        # between two polls (every 20 ms)
    for k in range(4):                                 # truth at 100 Hz: read at most 50 times a second
        bus.at(t0 + k * 10_000_000, bus.publish, topics.TRUTH_KAREL,
               Truth(stamp_ns=t0 + k * 10_000_000, pose=np.zeros(3), wheel_angles=np.array([0.1 * k, 0.0])))
    bus.run_for(0.05)
    assert [s for s, _ in got] == [t0, t0 + 20_000_000]
    assert all(at == s for s, at in got)               # published the instant the truth came
    assert node.name == "wheels"


def test_sim_wheels_need_the_truth():
    with pytest.raises(ValueError):
        open_backend("sim", Node("wheels"), KarelModel(), cfg=None)


def test_humanoid_truth_message_carries_sway_and_roll():
    msg = codec.decode(codec.encode("sim.truth", {"pose": np.zeros(3), "sway_m": 0.012, "roll_rad": -0.1}, 1))
    assert msg["sway_m"] == pytest.approx(0.012) and msg["roll_rad"] == pytest.approx(-0.1)


class _Backend:
    """A wheel backend that remembers what it was told, and when."""

    def __init__(self, bus):
        self.bus, self.sent = bus, []

    def set_speeds(self, right, left):
        self.sent.append((self.bus.now_ns, right, left))

    def poll(self, now_ns):
        return []


def test_the_wheel_driver_clamps_set_points_to_its_limit_and_counts_them():
    bus = LocalBus()
    backend = _Backend(bus)
    node = bus.add(WheelsNode(WheelsConfig(max_wheel_radps=12.0), 4096, lambda n: backend))
    for right, left in ((1000.0, -3.0), (5.0, -1e6), (12.0, -12.0)):
        bus.publish(topics.WHEEL_CMD_EXECUTOR, WheelCmd(stamp_ns=1, right_radps=right, left_radps=left))
    bus.run_for(0.0)
    assert [(r, l) for _, r, l in backend.sent] == [(12.0, -3.0), (5.0, -12.0), (12.0, -12.0)]
    assert node.counters["clamped"] == 2


def test_stale_commands_stop_the_wheels_at_the_timeout_exactly_not_at_the_next_poll():
    bus = LocalBus()
    backend = _Backend(bus)
    cfg = WheelsConfig(rate_hz=50.0, cmd_timeout_ms=450.0)
    node = bus.add(WheelsNode(cfg, 4096, lambda n: backend))
    t0 = bus.now_ns + 3_000_000                        # off the 20 ms poll grid
    last = t0 + 2 * 137_000_000
    for k in range(3):                                 # three commands, then silence
        bus.at(t0 + k * 137_000_000, bus.publish, topics.WHEEL_CMD_EXECUTOR, WheelCmd(stamp_ns=1, right_radps=2.0, left_radps=2.0))
    bus.run_for(1.5)
    stops = [t for t, r, l in backend.sent if (r, l) == (0.0, 0.0)]
    assert stops == [last + 450_000_000] and node.counters["watchdog_stops"] == 1
