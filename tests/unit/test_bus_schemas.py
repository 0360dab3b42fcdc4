"""The JSON Schemas of the bus (shared/json_schema.py) against real payloads, the codec, the services' status
dicts and the recorder's MCAP log."""

from __future__ import annotations

import json
import math
import typing

import msgpack
import numpy as np
import pytest
from jsonschema import Draft202012Validator
from mcap.reader import make_reader

from services.executor.config import ExecutorConfig
from services.executor.core import STATES, Executor
from services.humanoid_kf.kf import HumanoidKF
from services.karel_ekf.config import KarelEKFConfig
from services.karel_ekf.ekf import KarelEKF
from services.planner import planner
from services.planner.actions import ACTIONS
from shared import codec, topics
from shared.buslog import BusLogWriter
from shared.errors import DecodeError
from shared.json_schema import UNDECODABLE, message_schema, payload_as_json
from shared.localbus import LocalBus
from shared.messages import (
    EXECUTOR_STATES,
    MESSAGES,
    PLAN_ACTIONS,
    PLAN_HEURISTICS,
    Image,
    IrCmd,
    LauncherEvent,
    Lines,
    Marker,
    Msg,
    PlanMsg,
    PlanRequest,
    Pose2D,
    Status,
    SwapRequest,
    Ticks,
    Truth,
    WheelCmd,
)
from shared.models import FloorGrid, KarelModel, Models
from shared.node import Node
from shared.runner import _Counters, health_fields

T = 1_765_000_000_000_000_000
PLAN_OK = {"status": "ok", "reason": "", "cost": 0.04, "expansions": 12, "seconds": 0.5, "heuristic": "team",
           "exhausted": False, "start": {"humanoid": [1.0, 1.0, 0.0], "karel": [0.6, 1.0, 0.0]},
           "goal": {"humanoid": [1.04, 1.0, 0.0]},
           "steps": [{"action": "humanoid_forward", "humanoid": [1.02, 1.0, 0.0], "karel": [0.6, 1.0, 0.0]},
                     {"action": "karel_turn_left", "humanoid": [1.02, 1.0, 0.0], "karel": [0.6, 1.0, 30.0]}]}

POSE = Pose2D(stamp_ns=T, pose=np.array([1.0, 2.0, -0.5]), cov=np.eye(3) * 1e-4)
WHEELS = WheelCmd(stamp_ns=T, right_radps=1.5, left_radps=-1.5)
TICKS = Ticks(stamp_ns=T, right=1234, left=-56, ticks_per_rev=4096)
IMAGE = Image(stamp_ns=T, encoding="mono8", width=4, height=3, data=bytes(range(12)))
NO_LINES = Lines(stamp_ns=T, lines=np.zeros((0, 2)), segments=np.zeros((0, 4)))
IR = IrCmd(stamp_ns=T, command="turn_left")
PLAN = PlanMsg.from_json(T, PLAN_OK)
STATUS = Status(stamp_ns=T, state="marker lost", fields={"lost_for_s": math.inf, "stamp_ns": None, "x": {"y": [1]}})

#: one or more real messages of every schema, special cases included
SAMPLES: list[Msg] = [
    POSE, Pose2D(stamp_ns=T, pose=np.array([1.0, 2.0, 3.0]), cov=np.zeros((3, 3))),    # the geometric baseline's
    WHEELS, TICKS, IMAGE, NO_LINES,
    Lines(stamp_ns=T, lines=np.array([[0.5, 0.1]]), segments=np.array([[1.0, 2.0, 300.0, 400.0]]),
          covs=np.eye(2)[None] * 1e-4),
    Marker(stamp_ns=T, found=True, points=np.arange(10.0).reshape(5, 2), features=np.array([40.0, -3.0, 9.0, 11.0])),
    Marker(stamp_ns=T, found=False, points=np.zeros((0, 2)), features=np.zeros(0)),
    IR,
    Truth(stamp_ns=T, pose=np.array([1.0, 1.0, 0.0]), wheel_angles=np.array([10.0, 10.5])),
    Truth(stamp_ns=T, pose=np.array([1.0, 1.0, 0.0]), sway_m=0.01, roll_rad=-0.05),
    PLAN, PlanMsg.from_json(T, {"status": "invalid request", "reason": "no start for the karel"}),
    PlanRequest(stamp_ns=T, humanoid_goal=np.array([2.0, 1.0, math.pi / 2])),
    PlanRequest(stamp_ns=T, scenario="s1", humanoid_start=np.zeros(3), karel_start=np.ones(3),
                humanoid_goal=np.zeros(3)),
    STATUS,
    SwapRequest(stamp_ns=T, service="wheels", backend="hardware", settings={"hardware.port": "/dev/ttyACM1"}),
    LauncherEvent(stamp_ns=T, event="swapped", service="wheels", backend="hardware", previous="sim",
                  settings={"hardware.port": "/dev/ttyACM1", "rate_hz": 40.0}, pid=4242,
                  detail="runs recordings/r/config.wheels-1.toml"),
]


def validator(schema: str) -> Draft202012Validator:
    return Draft202012Validator(message_schema(schema))


def errors(schema: str, payload: bytes) -> list[str]:
    return [e.message for e in validator(schema).iter_errors(payload_as_json(payload))]


def test_every_schema_is_a_valid_draft_2020_12_schema():
    for name in MESSAGES:
        Draft202012Validator.check_schema(message_schema(name))


def test_the_samples_cover_every_message_schema():
    assert {m.SCHEMA for m in SAMPLES} == set(MESSAGES)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: m.SCHEMA)
def test_real_payloads_satisfy_their_schema(msg):
    payload = codec.encode_msg(msg, frame="world", seq=3)
    codec.decode(payload)                                   # the codec takes it, and so does the schema
    assert errors(msg.SCHEMA, payload) == []


def test_bytes_travel_as_base64_in_the_json_view():
    view = payload_as_json(codec.encode_msg(IMAGE))
    assert view["body"]["data"] == "AAECAwQFBgcICQoL"
    assert set(view["body"]) == {"encoding", "width", "height", "data"}


def mutated(msg: Msg, change) -> bytes:
    raw = msgpack.unpackb(codec.encode_msg(msg), raw=False)
    change(raw)
    return msgpack.packb(raw, use_bin_type=True)


def _set(path: str, value):
    def change(raw):
        *head, last = path.split(".")
        for k in head:
            raw = raw[k]
        if value is KeyError:
            del raw[last]
        else:
            raw[last] = value
    return change


BAD = [
    (IR, _set("body.command", "jump")),                            # not an IR command
    (IMAGE, _set("body.encoding", "rgb8")),                        # not an image encoding
    (PLAN, _set("body.actions", ["humanoid_forward", "fly"])),     # not a team action
    (PLAN, _set("body.status", "found")),
    (POSE, _set("body.cov", KeyError)),                            # a missing field
    (POSE, _set("body.pose.shape", [4])),                          # a wrong shape
    (POSE, _set("body.pose.dtype", "<f2")),
    (POSE, _set("body.pose.extra", 1)),
    (TICKS, _set("body.right", True)),                             # a bool is no int
    (TICKS, _set("body.left", 1.5)),
    (NO_LINES, _set("body.covs", None)),                           # optional: absent, never nil
    (STATUS, _set("body.fields", [1, 2])),                         # status fields are a map
    (POSE, _set("v", 2)),
    (POSE, _set("stamp_ns", -1)),
    (POSE, _set("seq", "1")),
    (POSE, _set("frame", KeyError)),
]


@pytest.mark.parametrize("msg, change", BAD)
def test_the_schema_rejects_what_the_codec_rejects(msg, change):
    payload = mutated(msg, change)
    with pytest.raises(DecodeError):
        codec.decode(payload)
    assert errors(msg.SCHEMA, payload)


def test_unknown_body_fields_are_ignored_by_both():
    payload = mutated(WHEELS, _set("body.new_field", "x"))
    codec.decode(payload)
    assert errors("karel.wheel_cmd", payload) == []


def body_errors(topic: topics.Topic, state: str, fields: dict) -> list[str]:
    """Errors of a status body against its topic's structure (status.json's $defs)."""
    schema = message_schema("status")
    sub = {"$schema": schema["$schema"], **schema["$defs"][topic.name]}
    return [f"{'.'.join(map(str, e.path))}: {e.message}"
            for e in Draft202012Validator(sub).iter_errors({"state": state, "fields": fields})]


def undeclared(topic: topics.Topic, fields: dict) -> set[str]:
    spec = topic.status.fields
    return set() if spec.others is not None else set(fields) - set(spec.keys)


def test_the_executor_status_is_as_declared():
    assert STATES is EXECUTOR_STATES
    ex = Executor(ExecutorConfig(), Models())
    h, k = (1.0, 1.0, 0.0), (0.6, 1.0, 0.0)
    seen = [ex.update(0.0, h, k, True).status]
    ex.load(PLAN_OK)
    for i in range(1, 40):
        seen.append(ex.update(i * 0.05, h, k, True).status)
    assert {"idle", "running"} <= {s["state"] for s in seen}
    for st in seen:
        assert body_errors(topics.EXECUTOR_STATUS, st["state"], st) == []
        assert undeclared(topics.EXECUTOR_STATUS, st) == set()
    assert set(topics.EXECUTOR_STATUS.status.fields.keys) == set(seen[0])
    assert body_errors(topics.EXECUTOR_STATUS, "lost", seen[0])            # a state it does not have


def node_statuses(topic: topics.Topic) -> list[Status]:
    """What the deployed node publishes on a status topic in 1.5 s of wheel samples (and nothing else)."""
    from experiments.deployed import build, deployment
    from tests.integration.harness import ROOT

    dep = deployment(ROOT / "deploy/sim.toml")
    bus = LocalBus()
    for name in ("karel_ekf", "humanoid_kf"):
        bus.add(build(name, dep))
    out: list[Status] = []
    bus.tap(topic, out.append)
    for _ in range(75):
        bus.publish(topics.TICKS, Ticks(stamp_ns=bus.now_ns, right=0, left=0, ticks_per_rev=4096))
        bus.run_for(0.02)
    return out


def test_the_filters_status_is_as_declared():
    for topic in (topics.KAREL_EKF_STATUS, topics.HUMANOID_KF_STATUS):     # as the nodes publish it
        published = node_statuses(topic)
        assert published, topic.name
        for msg in published:
            assert body_errors(topic, msg.state, msg.fields) == [] and undeclared(topic, msg.fields) == set()
    kf = HumanoidKF()
    st = kf.status(T)
    assert st["lost_for_s"] == math.inf                                     # the special value, on the wire
    st["frame_age_s"] = math.inf                                            # the node's
    assert body_errors(topics.HUMANOID_KF_STATUS, "marker lost", st) == []
    assert undeclared(topics.HUMANOID_KF_STATUS, st) == set()
    ekf = KarelEKF(KarelEKFConfig(calibration_states="estimate", calib_yaw_std_deg=1.0), FloorGrid(), KarelModel())
    ekf.predict(T, 0.01, 0.01)
    node_adds = {"stalled": False, "stalls": 0, "stall_checks": 0}          # the node adds the stall monitor's
    st = {**ekf.status(), "ticks_age_s": 0.02, "lines_age_s": math.inf, **node_adds}    # and the inputs' ages
    assert any(k.startswith("calib_std_yaw") for k in st)                   # the keys described as <other>
    assert body_errors(topics.KAREL_EKF_STATUS, "running", st) == []
    assert body_errors(topics.KAREL_EKF_STATUS, "running", {**st, "calib_x_m": "?"})
    plain = {**KarelEKF(KarelEKFConfig(calibration_states="off"), FloorGrid(), KarelModel()).status(),
             "ticks_age_s": 0.0, "lines_age_s": 0.5, **node_adds}
    assert undeclared(topics.KAREL_EKF_STATUS, plain) == set() and body_errors(topics.KAREL_EKF_STATUS, "running",
                                                                                 plain) == []


def test_the_health_status_is_as_declared():
    node = Node("x")
    node.count("handler_errors")
    fields = health_fields(node, 2, {"image": _Counters()}, {"publishes": ["tandem/x"], "subscribes": [], "serves": [],
                                                             "asks": []})
    assert body_errors(topics.SERVICE_STATUS, "running", fields) == []
    assert body_errors(topics.SERVICE_STATUS, "running", {**fields, "inboxes": {"image": {"received": "7"}}})


def test_the_planner_speaks_the_declared_vocabulary():
    assert ACTIONS is PLAN_ACTIONS
    assert set(typing.get_args(planner.Heuristic)) == set(PLAN_HEURISTICS)


def test_the_bus_log_stores_a_json_schema_per_channel(tmp_path):
    path = tmp_path / "bus.mcap"
    log = BusLogWriter(path)
    for i, msg in enumerate(SAMPLES):
        log.write(f"tandem/k{i}", msg.SCHEMA, codec.encode_msg(msg), T + i, msg.stamp_ns)
    log.write("tandem/k0", UNDECODABLE, b"\x00garbage", T, T)     # a bad payload on a good key
    log.close()
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert {s.name for s in summary.schemas.values()} == {*MESSAGES, UNDECODABLE}
        for s in summary.schemas.values():
            assert s.encoding == "jsonschema"
            Draft202012Validator.check_schema(json.loads(s.data))
        assert {c.message_encoding for c in summary.channels.values()} == {"msgpack"}
        checked = 0
        for schema, channel, message in reader.iter_messages():
            if schema.name == UNDECODABLE:
                assert channel.topic == "tandem/k0" and message.data == b"\x00garbage"
                continue
            assert list(Draft202012Validator(json.loads(schema.data)).iter_errors(payload_as_json(message.data))) == []
            checked += 1
    assert checked == len(SAMPLES)
