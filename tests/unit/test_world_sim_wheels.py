"""The sim wheel backend counts the world's true wheel rotation with the TRUE encoder resolution,
and the humanoid truth message carries the sway and roll."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from services.wheels.backends import SimWheels, open_backend
from services.world.truth import KarelTruth
from shared import codec
from shared.codec import Message
from shared.models import KarelModel


class FakeBus:
    def __init__(self):
        self.keys = SimpleNamespace(truth_karel="sim/truth/karel", sim_karel_drive="sim/actuator/karel")
        self.msg = None
        self.sent = []
        bus = self

        class Sub:
            def latest(self):
                return bus.msg

        class Pub:
            def put(self, body, stamp):
                bus.sent.append((body, stamp))

        self._sub, self._pub = Sub(), Pub()

    def subscribe(self, key, schema, latest=False):
        return self._sub

    def publisher(self, key, schema, frame):
        return self._pub


def test_sim_wheels_quantize_with_the_true_ticks_per_rev_not_the_model():
    bus = FakeBus()
    wheels = open_backend("sim", bus, KarelModel(ticks_per_rev=4096), cfg=None, truth=KarelTruth(ticks_per_rev=360))
    assert isinstance(wheels, SimWheels) and wheels.ticks_per_rev == 360
    per = 2 * math.pi / 360
    bus.msg = Message("sim.truth", 10, "world", 0, {"pose": np.zeros(3), "wheel_angles": np.array([10.5 * per,
                                                                                                   -3.2 * per])})
    assert wheels.poll(10) == [(10, 10, -4)]
    assert wheels.poll(11) == []                       # same truth stamp: no new reading


def test_sim_wheels_need_the_truth():
    with pytest.raises(ValueError):
        open_backend("sim", FakeBus(), KarelModel(), cfg=None)


def test_humanoid_truth_message_carries_sway_and_roll():
    msg = codec.decode(codec.encode("sim.truth", {"pose": np.zeros(3), "sway_m": 0.012, "roll_rad": -0.1}, 1))
    assert msg["sway_m"] == pytest.approx(0.012) and msg["roll_rad"] == pytest.approx(-0.1)
