import msgpack
import numpy as np
import pytest

from shared import codec
from shared.errors import DecodeError


def pose_payload(**over):
    body = {"pose": np.array([1.0, 2.0, 0.5]), "cov": np.eye(3) * 0.01}
    body.update(over)
    return codec.encode("pose2d", body, stamp_ns=123_456_789, frame="world", seq=7)


def test_round_trip_keeps_header_and_arrays():
    msg = codec.decode(pose_payload())
    assert (msg.schema, msg.stamp_ns, msg.frame, msg.seq) == ("pose2d", 123_456_789, "world", 7)
    np.testing.assert_array_equal(msg["pose"], [1.0, 2.0, 0.5])
    np.testing.assert_array_equal(msg["cov"], np.eye(3) * 0.01)
    assert msg["cov"].dtype == np.float64 and msg["cov"].shape == (3, 3)


def test_float32_and_int_arrays_are_normalized():
    payload = codec.encode("karel.lines", {"lines": np.zeros((2, 2), np.float32), "segments": np.ones((2, 4), np.int32)}, 1)
    msg = codec.decode(payload)
    assert msg["lines"].dtype == np.float64 and msg["segments"].dtype == np.int64


def test_image_bytes_round_trip():
    img = np.arange(12, dtype=np.uint8).tobytes()
    msg = codec.decode(codec.encode("karel.image", {"encoding": "mono8", "width": 4, "height": 3, "data": img}, 5))
    assert msg["data"] == img


@pytest.mark.parametrize("cut", [1, 5, 20, -1])
def test_truncated_payload_rejected(cut):
    with pytest.raises(DecodeError):
        codec.decode(pose_payload()[:cut])


def test_wrong_version_rejected():
    raw = msgpack.unpackb(pose_payload())
    raw["v"] = 2
    with pytest.raises(DecodeError, match="version"):
        codec.decode(msgpack.packb(raw))


def test_wrong_type_rejected():
    raw = msgpack.unpackb(codec.encode("karel.ticks", {"right": 1, "left": 2, "ticks_per_rev": 4096}, 1))
    raw["body"]["right"] = "12"
    with pytest.raises(DecodeError, match="expected int"):
        codec.decode(msgpack.packb(raw))


def test_wrong_shape_and_missing_field_rejected():
    with pytest.raises(DecodeError, match="shape"):
        codec.decode(pose_payload(pose=np.zeros(4)))
    raw = msgpack.unpackb(pose_payload())
    del raw["body"]["cov"]
    with pytest.raises(DecodeError, match="missing"):
        codec.decode(msgpack.packb(raw))


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_values_rejected(bad):
    with pytest.raises(DecodeError, match="NaN|finite"):
        codec.decode(pose_payload(pose=np.array([0.0, bad, 0.0])))
    with pytest.raises(DecodeError, match="finite"):
        codec.decode(codec.encode("karel.wheel_cmd", {"right_radps": bad, "left_radps": 0.0}, 1))


def test_array_bytes_must_fill_shape():
    raw = msgpack.unpackb(pose_payload())
    raw["body"]["pose"]["data"] = raw["body"]["pose"]["data"][:-8]
    with pytest.raises(DecodeError, match="fill"):
        codec.decode(msgpack.packb(raw))


def test_schema_mismatch_and_garbage_rejected():
    with pytest.raises(DecodeError, match="expected schema"):
        codec.decode(pose_payload(), expect="karel.ticks")
    for junk in (b"", b"\xc1", msgpack.packb([1, 2]), msgpack.packb({"v": 1, "schema": "nope"})):
        with pytest.raises(DecodeError):
            codec.decode(junk)


def test_optional_field_may_be_absent():
    msg = codec.decode(codec.encode("sim.truth", {"pose": np.zeros(3)}, 1))
    assert "wheel_angles" not in msg.body


def test_a_plan_travels_typed_and_comes_back_as_the_planner_wrote_it():
    from services.planner import load_scenario, plan_scenario
    from shared.messages import PlanMsg

    plan = plan_scenario(load_scenario("tests/data/short.toml")).to_json()
    wire = codec.encode_msg(PlanMsg.from_json(5, plan))
    raw = codec.decode(wire)
    assert raw.schema == "plan" and raw["actions"] == [s["action"] for s in plan["steps"]]
    assert raw["humanoid_path"].shape == (len(plan["steps"]), 3)
    back = codec.decode_as(wire, PlanMsg).to_json()
    assert {k: back[k] for k in plan if k != "steps_per_robot"} == {k: plan[k] for k in plan if k != "steps_per_robot"}
    refused = codec.decode_as(codec.encode_msg(PlanMsg.from_json(1, {"status": "invalid request", "reason": "r"})),
                              PlanMsg)
    assert refused.status == "invalid request" and refused.cost is None and refused.to_json()["steps"] == []
    with pytest.raises(DecodeError, match="list of str"):
        codec.decode(codec.encode("plan", {**raw.body, "actions": [1, 2]}, 1))


def test_values_outside_an_enumeration_rejected():
    with pytest.raises(DecodeError, match="not one of"):
        codec.decode(codec.encode("humanoid.ir_cmd", {"command": "jump"}, 1))
    with pytest.raises(DecodeError, match="not one of"):
        codec.decode(codec.encode("karel.image", {"encoding": "rgb8", "width": 1, "height": 1, "data": b"x"}, 1))
    assert codec.decode(codec.encode("humanoid.ir_cmd", {"command": "turn_left"}, 1))["command"] == "turn_left"


def test_values_beyond_their_declared_limits_are_refused_at_decode():
    from shared.messages import Pose2D, Ticks, Truth

    bad = [codec.encode_msg(Ticks(stamp_ns=1, right=0, left=0, ticks_per_rev=0)),          # a division by zero
           codec.encode_msg(Truth(stamp_ns=1, pose=np.array([1e300, 0.0, 0.0]))),          # an overflow
           codec.encode_msg(Pose2D(stamp_ns=1, pose=np.array([0.0, -2e4, 0.0]), cov=np.eye(3))),
           codec.encode("karel.image", {"encoding": "mono8", "width": 0, "height": 0, "data": b""}, 1)]
    for payload in bad:
        with pytest.raises(DecodeError, match="below|beyond"):
            codec.decode(payload)
    ok = codec.decode(codec.encode_msg(Truth(stamp_ns=1, pose=np.array([9999.0, -9999.0, 3.1]))))
    assert ok["pose"][0] == 9999.0


def test_a_payload_larger_than_its_schema_allows_is_refused_before_it_is_unpacked(monkeypatch):
    from shared.messages import Pose2D

    wide = msgpack.packb({"v": 1, "schema": "pose2d", "stamp_ns": 1, "frame": "world", "seq": 1,
                          "body": {f"k{i}": i for i in range(50_000)}}, use_bin_type=True)   # ~400 KB of keys
    assert len(wide) > Pose2D.MAX_BYTES
    unpacked = []
    monkeypatch.setattr(codec.msgpack, "unpackb", lambda *a, **k: unpacked.append(1))
    with pytest.raises(DecodeError, match="beyond its 65536"):
        codec.decode_as(wide, Pose2D)
    with pytest.raises(DecodeError, match="beyond the largest"):
        codec.decode(b"\x00" * (codec.LARGEST + 1))
    assert unpacked == []                                   # neither was unpacked
    monkeypatch.undo()
    with pytest.raises(DecodeError, match="beyond its 65536"):
        codec.decode(wide)                                  # untyped: refused once its schema is read
