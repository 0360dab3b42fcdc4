"""The deployed nodes in one process (experiments/deployed.py): the simulated drivers, vision and both
filters of deploy/sim.toml (realistic world) on the LocalBus, exactly as the processes would run them."""

from __future__ import annotations

import numpy as np

from experiments.deployed import deployed
from shared import topics
from shared.config import read_toml
from shared.geometry import wrap_scalar
from shared.messages import IrCmd
from shared.node import Node
from tests.integration.harness import ROOT

NAMES = ["world", "wheels", "camera", "vision", "karel_ekf", "humanoid_kf", "ir"]


class Walker(Node):
    """The executor's part, scripted: the humanoid walks forward from 1 s to 3.5 s (IR refreshed at 10 Hz)."""

    def __init__(self):
        super().__init__("walker")
        self.ir = self.publisher(topics.IR_CMD_EXECUTOR)
        self.t0 = None
        self.every(0.1, self.tick)

    def tick(self, now_ns):
        self.t0 = self.t0 or now_ns
        t = (now_ns - self.t0) * 1e-9
        self.ir.put(IrCmd(stamp_ns=now_ns, command="forward" if 1.0 <= t < 3.5 else "stop"))


def run_once():
    bus, nodes = deployed(ROOT / "deploy/sim.toml", NAMES, seed=21, scenario=str(ROOT / "tests/data/short.toml"))
    bus.add(Walker())
    got = {t.name: [] for t in (topics.KAREL_POSE, topics.HUMANOID_POSE, topics.TRUTH_HUMANOID, topics.TRUTH_KAREL,
                                topics.MARKER)}
    for name in got:
        bus.tap(topics.BY_NAME[name], got[name].append)
    bus.run_for(5.0)
    return got, nodes


def test_the_deployed_nodes_track_both_robots_in_process_and_deterministically():
    got, nodes = run_once()
    services = read_toml(ROOT / "deploy/sim.toml")["services"]
    wheels_hz, camera_hz = services["wheels"]["rate_hz"], services["camera"]["rate_hz"]
    assert len(got["karel_pose"]) > 0.8 * 5.0 * wheels_hz      # a pose per wheel sample, for 5 s
    assert len(got["humanoid_pose"]) > 0.6 * 5.0 * camera_hz   # a pose per frame once the marker is seen
    found = [m for m in got["marker"] if m.found]
    assert len(found) >= 0.9 * len(got["marker"])
    truth = {m.stamp_ns: m.pose for m in got["truth_humanoid"]}
    walked = np.hypot(*(got["truth_humanoid"][-1].pose - got["truth_humanoid"][0].pose)[:2])
    assert walked > 0.1                                                    # it did walk
    last = got["humanoid_pose"][-1]
    nearest = min(truth, key=lambda s: abs(s - last.stamp_ns))
    err = last.pose - truth[nearest]
    assert np.hypot(err[0], err[1]) < 0.10 and abs(wrap_scalar(err[2])) < np.radians(10)
    k, tk = got["karel_pose"][-1].pose, got["truth_karel"][-1].pose
    assert np.hypot(*(k - tk)[:2]) < 0.05
    assert nodes["vision"].counters["frames"] == len(got["marker"])
    # the same seed, the same inputs: the same estimates, bit for bit
    again, _ = run_once()
    assert [m.pose.tobytes() for m in again["humanoid_pose"]] == [m.pose.tobytes() for m in got["humanoid_pose"]]
    assert [m.pose.tobytes() for m in again["karel_pose"]] == [m.pose.tobytes() for m in got["karel_pose"]]
