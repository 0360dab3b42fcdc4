"""A driver's replay backend (shared/playback.py): its recorded stream only, at the recorded pace, re-stamped."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.deployed import build, deployed, deployment
from services.ir.config import IrConfig
from shared import codec, topics
from shared.buslog import BusLogWriter
from shared.errors import ConfigError
from shared.localbus import T0_NS, LocalBus
from shared.messages import IrCmd, Ticks
from shared.playback import PlaybackNode, ReplaySettings
from tests.integration.harness import ROOT

SIM = ROOT / "deploy/sim.toml"
S = 1_000_000_000


def record(path, messages) -> None:
    """A bus log of (topic, msg, log_time_ns) as the recorder writes it."""
    w = BusLogWriter(path)
    for topic, msg, log_ns in messages:
        w.write(f"tandem/{topic.path}", msg.SCHEMA, codec.encode_msg(msg, topic.frame), log_ns, msg.stamp_ns)
    w.close()


def test_the_wheels_replay_feeds_the_ekf_the_recorded_ticks_at_their_pace_on_the_live_clock(tmp_path):
    # a live run in process: the mission drives Karel, every tick and odometry pose kept as the recorder keeps them
    bus, _ = deployed(SIM, ["world", "wheels", "mission", "karel_ekf"], seed=3)
    run, odom = [], []
    bus.tap(topics.TICKS, lambda m: run.append((topics.TICKS, m, bus.now_ns)))
    bus.tap(topics.TRUTH_KAREL, lambda m: run.append((topics.TRUTH_KAREL, m, bus.now_ns)))
    bus.tap(topics.KAREL_POSE_ODOM, odom.append)
    bus.run_for(3.0)
    (tmp_path / "run").mkdir()
    record(tmp_path / "run" / "bus.mcap", run)

    # the wheels on the replay backend, an hour later on the live clock, feeding the EKF alone
    dep = deployment(SIM, seed=3, services={"wheels": {"backend": "replay", "replay": {"recording": str(tmp_path / "run")}}})
    live = LocalBus(t0_ns=T0_NS + 3600 * S)
    wheels = live.add(build("wheels", dep))
    live.add(build("karel_ekf", dep))
    assert isinstance(wheels, PlaybackNode)
    got, truth, odom_live = [], [], []
    live.tap(topics.TICKS, lambda m: got.append((live.now_ns, m)))
    live.tap(topics.TRUTH_KAREL, truth.append)
    live.tap(topics.KAREL_POSE_ODOM, odom_live.append)
    live.run_for(3.5)

    recorded = [(log, m) for t, m, log in run if t is topics.TICKS]
    assert len(got) == len(recorded) > 100 and not truth          # the driver's own stream only
    shift = T0_NS + 3600 * S - recorded[0][0]                     # the pass began as the replay started
    assert [t for t, _ in got] == [log + shift for log, _ in recorded]                  # the recorded pace
    assert [m.stamp_ns for _, m in got] == [m.stamp_ns + shift for _, m in recorded]   # re-stamped by as much
    assert [(m.right, m.left, m.ticks_per_rev) for _, m in got] == [(m.right, m.left, m.ticks_per_rev)
                                                                    for _, m in recorded]
    # the estimator cannot tell: the same odometry as the live run, on the live clock
    assert len(odom_live) == len(odom) and np.allclose([p.pose for p in odom_live], [p.pose for p in odom])
    assert [p.stamp_ns for p in odom_live] == [p.stamp_ns + shift for p in odom]
    assert wheels.ended and wheels.health()["passes"] == 1


def test_a_looping_replay_starts_again_a_mean_interval_after_the_last_message_re_stamped_anew(tmp_path):
    path = tmp_path / "ir.mcap"
    record(path, [(topics.IR_SENT, IrCmd(stamp_ns=10 * S + i * S // 2 - S // 10, command=c), 10 * S + i * S // 2)
                  for i, c in enumerate(("forward", "turn_left", "stop"))])
    bus = LocalBus()
    node = bus.add(PlaybackNode("ir", topics.IR_SENT, ReplaySettings(recording=str(path), loop=True)))
    got = []
    bus.tap(topics.IR_SENT, lambda m: got.append((bus.now_ns - T0_NS, m.stamp_ns - T0_NS, m.command)))
    bus.run_for(2.9)
    half, tenth = S // 2, S // 10
    assert got == [(0, -tenth, "forward"), (half, half - tenth, "turn_left"), (2 * half, 2 * half - tenth, "stop"),
                   (3 * half, 3 * half - tenth, "forward"), (4 * half, 4 * half - tenth, "turn_left"),
                   (5 * half, 5 * half - tenth, "stop")]
    assert node.health()["passes"] == 2 and not node.ended


def test_a_recording_that_cannot_be_replayed_is_one_line_naming_the_key(tmp_path):
    with pytest.raises(ConfigError, match=r"^services\.camera\.replay\.recording: .*nowhere: no such run folder"):
        PlaybackNode("camera", topics.IMAGE, ReplaySettings(recording=str(tmp_path / "nowhere")))
    record(tmp_path / "ticks.mcap", [(topics.TICKS, Ticks(stamp_ns=S, right=1, left=1, ticks_per_rev=100), S)])
    with pytest.raises(ConfigError, match=r"holds no karel/camera/image messages: nothing for the camera to replay"):
        PlaybackNode("camera", topics.IMAGE, ReplaySettings(recording=str(tmp_path / "ticks.mcap")))
    (tmp_path / "cut.mcap").write_bytes((tmp_path / "ticks.mcap").read_bytes()[:-200])   # a killed recorder's
    with pytest.raises(ConfigError, match=r"cut\.mcap: cannot read it: .*unfinished") as err:
        PlaybackNode("wheels", topics.TICKS, ReplaySettings(recording=str(tmp_path / "cut.mcap")))
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=r"services\.ir: replay\.recording must name a run folder"):
        deployment(SIM, services={"ir": {"backend": "replay"}}).service_config("ir", IrConfig)


@pytest.mark.parametrize("name, topic", [("camera", topics.IMAGE), ("ir", topics.IR_SENT)])
def test_each_driver_builds_the_replay_of_its_own_stream(tmp_path, name, topic):
    msg = (IrCmd(stamp_ns=S, command="stop") if topic is topics.IR_SENT else
           codec.decode_as(codec.encode("karel.image", {"encoding": "mono8", "width": 2, "height": 1,
                                                        "data": b"\x00\xff"}, S), topic.type))
    record(tmp_path / "bus.mcap", [(topic, msg, S)])
    node = build(name, deployment(SIM, services={name: {"backend": "replay", "replay": {"recording": str(tmp_path)}}}))
    assert isinstance(node, PlaybackNode) and [p.topic for p in node.ports] == [topic] and not node.inputs
