"""The recorder's Rerun translation: what is drawn, how often, and as which entities (read back from the .rrd)."""

from __future__ import annotations

import cv2
import numpy as np
import rerun as rr
from rerun.chunk import RrdReader

from services.recorder.core import RerunLogger
from shared import codec
from shared.keys import Keys
from shared.maps import floor_area
from shared.messages import Image, IrCmd, Lines, Marker, Msg, Pose2D, Status, Ticks, WheelCmd
from shared.models import Models

KEYS = Keys()
S = 1_000_000_000


def logger_at(path, **kw) -> tuple[rr.RecordingStream, RerunLogger]:
    rec = rr.RecordingStream("tandem-test", recording_id="t")
    rec.save(path)
    models = Models()
    return rec, RerunLogger(rec, KEYS, models, floor_area(models), **kw)


def feed(logger: RerunLogger, key: str, msg: Msg) -> bool:
    """As the recorder node does: decode only what the logger wants."""
    payload = codec.encode_msg(msg)
    if not logger.wants(key, codec.header(payload)[1]):
        return False
    logger.handle(key, codec.decode(payload))
    return True


def rows(path) -> dict[str, int]:
    out: dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        if "stamp" in chunk.timeline_names:
            out[chunk.entity_path] = out.get(chunk.entity_path, 0) + chunk.num_rows
    return out


def column(path, entity: str, component: str) -> list:
    out: list = []
    for c in RrdReader(path).stream():
        if c.entity_path == entity and component in c.to_record_batch().schema.names:
            out += c.to_record_batch().column(component).to_pylist()
    return out


def test_by_default_every_message_is_drawn_at_its_full_rate(tmp_path):
    rec, lg = logger_at(tmp_path / "r.rrd")
    jpeg = cv2.imencode(".jpg", np.full((48, 64), 128, np.uint8))[1].tobytes()
    commands = ["forward", "stop", "turn_left"]
    for i in range(50):                                   # 1 s at 50 Hz: truth, EKF, ticks, wheel commands
        t = 10 * S + i * S // 50
        feed(lg, KEYS.truth_karel, Pose2D(stamp_ns=t, pose=np.array([1.0 + 0.01 * i, 2.0, 0.0]), cov=np.zeros((3, 3))))
        feed(lg, KEYS.karel_pose, Pose2D(stamp_ns=t, pose=np.array([1.02 + 0.01 * i, 2.0, 0.1]), cov=np.eye(3) * 1e-4))
        feed(lg, KEYS.karel_pose_odom, Pose2D(stamp_ns=t, pose=np.array([1.0, 2.0, 0.0]), cov=np.zeros((3, 3))))
        feed(lg, KEYS.ticks, Ticks(stamp_ns=t, right=i, left=2 * i, ticks_per_rev=1000))
        feed(lg, KEYS.wheel_cmd_executor, WheelCmd(stamp_ns=t, right_radps=1.0, left_radps=-1.0))
        if i % 3 == 0:                                    # ~15 Hz: frames, their marker, the relative pose
            feed(lg, KEYS.image, Image(stamp_ns=t, encoding="jpeg", width=64, height=48, data=jpeg))
            feed(lg, KEYS.marker, Marker(stamp_ns=t, found=True, points=np.ones((5, 2)),
                                         features=np.array([1.0, 2.0, 3.0, 4.0])))
            feed(lg, KEYS.humanoid_pose_rel, Pose2D(stamp_ns=t, pose=np.array([0.5, 0.01, 0.1]), cov=np.eye(3)))
    for i, c in enumerate(commands):
        feed(lg, KEYS.ir_cmd_executor, IrCmd(stamp_ns=10 * S + i * S // 3, command=c))
        feed(lg, "tandem/service/camera/status", Status(stamp_ns=10 * S + i * S // 3, state="running",
                                                         fields={"frames": 15 * i, "drops": 0}))
    assert lg.flush() > 0 and lg.flush() == 0            # the gathered rows go once
    rec.flush()
    rec.disconnect()
    got = rows(tmp_path / "r.rrd")
    for entity in ("/map/karel/truth", "/map/karel/ekf", "/map/karel/odometry", "/errors/karel/ekf",
                   "/map/karel/ekf/cov", "/map/karel/camera_cone", "/sensors/ticks", "/commands/karel/wheels/executor"):
        assert got[entity] == 50, entity
    assert "/map/karel/odometry/cov" not in got            # an all-zero covariance is no covariance
    assert got["/camera/image"] == got["/camera/marker"] == got["/vision/marker_px"] == got["/relative/humanoid"] == 17
    assert column(tmp_path / "r.rrd", "/camera/image", "EncodedImage:blob")[0] == [list(jpeg)]   # the bytes as sent
    assert column(tmp_path / "r.rrd", "/commands/humanoid/ir/executor", "TextLog:text") == [[c] for c in commands]
    assert got["/status/services/camera"] == 3
    assert np.allclose(column(tmp_path / "r.rrd", "/sensors/ticks", "Scalars:scalars")[7], [7.0, 14.0])
    errors = np.array(column(tmp_path / "r.rrd", "/errors/karel/ekf", "Scalars:scalars"))
    assert np.allclose(errors[:, 0], 0.02) and np.allclose(errors[:, 1], np.degrees(0.1))
    rel = column(tmp_path / "r.rrd", "/relative/humanoid", "Scalars:scalars")[0]
    assert np.allclose(rel, [0.5, 0.01, np.degrees(0.1)])


def test_frames_overlays_and_numbers_are_drawn_at_their_rates(tmp_path):
    rec, lg = logger_at(tmp_path / "r.rrd", image_hz=2.0, pose_hz=5.0)
    img = np.zeros((48, 64), np.uint8)
    drawn_images = drawn_lines = 0
    for i in range(30):                                   # 3 s of a 10 fps camera
        t = 10 * S + i * S // 10
        drawn_images += feed(lg, KEYS.image, Image(stamp_ns=t, encoding="mono8", width=64, height=48,
                                                   data=img.tobytes()))
        drawn_lines += feed(lg, KEYS.lines, Lines(stamp_ns=t, lines=np.zeros((1, 2)), segments=np.zeros((1, 4)),
                                                  covs=np.zeros((1, 2, 2))))
        feed(lg, KEYS.marker, Marker(stamp_ns=t, found=False, points=np.zeros((0, 2)),
                                     features=np.array([1.0, 2.0, 3.0, 4.0])))
    for i in range(3):                                    # status once a second, a counter appearing late
        fields = {"fused": i, "rejected_gate": 2 * i} | ({"reinitialized": 1} if i == 2 else {})
        feed(lg, KEYS.humanoid_kf_status, Status(stamp_ns=10 * S + i * S, state="running", fields=fields))
    lg.flush()
    rec.flush()
    rec.disconnect()
    got = rows(tmp_path / "r.rrd")
    assert drawn_images == 6 and drawn_lines == 6        # 2 Hz of stamps; each drawn frame keeps its lines
    assert got["/camera/image"] == 6 and got["/camera/lines"] == 6
    assert got["/vision/marker_px"] == 15                 # the features at pose_hz, one entity for the four
    assert got["/status/humanoid_kf"] == 3                # one row per status, every number a named series
    assert not any(e.startswith("/status/humanoid_kf/") for e in got)


def test_estimates_are_drawn_at_pose_hz_and_scored_against_the_truth_as_one_series(tmp_path):
    rec, lg = logger_at(tmp_path / "r.rrd", pose_hz=5.0)
    drawn = 0
    for i in range(50):                                   # 2 s of 25 Hz truth and EKF poses, the EKF 3 cm off
        t = 10 * S + i * S // 25
        feed(lg, KEYS.truth_karel, Pose2D(stamp_ns=t, pose=np.array([1.0 + 0.01 * i, 2.0, 0.0]), cov=np.zeros((3, 3))))
        drawn += feed(lg, KEYS.karel_pose, Pose2D(stamp_ns=t, pose=np.array([1.03 + 0.01 * i, 2.0, 0.0]),
                                                  cov=np.eye(3) * 1e-4))
    lg.flush()
    rec.flush()
    rec.disconnect()
    got = rows(tmp_path / "r.rrd")
    assert drawn == 10 and got["/map/karel/ekf"] == 10     # 5 Hz of stamps
    assert got["/errors/karel/ekf"] == 10                  # position and heading: one row each time
    assert not any(e.startswith("/errors/karel/ekf/") for e in got)
    errors = [c for c in RrdReader(tmp_path / "r.rrd").stream() if c.entity_path == "/errors/karel/ekf"]
    values = np.concatenate([np.asarray(c.to_record_batch().column("Scalars:scalars").to_pylist(), float)
                             for c in errors if "Scalars:scalars" in c.to_record_batch().schema.names])
    assert np.allclose(values[:, 0], 0.03, atol=1e-9) and np.allclose(values[:, 1], 0.0)


def test_the_bus_log_keeps_raw_frames_as_png_losslessly_and_compressed_ones_as_sent(tmp_path):
    from services.recorder.config import RecorderConfig
    from services.recorder.node import RecorderNode
    from shared.buslog import read_bus_log
    from shared.images import decode_image, image_body

    rng = np.random.default_rng(3)
    raw = rng.integers(0, 256, (48, 64), dtype=np.uint8)
    rec, lg = logger_at(tmp_path / "r.rrd")
    node = RecorderNode(RecorderConfig(bus_log_frames="png"), tmp_path, lambda: (rec, lg))
    node.start()
    sent = [codec.encode_msg(Image(stamp_ns=10 * S, **image_body(raw, "mono8")), frame="camera", seq=7),
            codec.encode_msg(Image(stamp_ns=11 * S, **image_body(raw, "jpeg")), frame="camera", seq=8),
            codec.encode("karel.image", {"encoding": "mono8", "width": 5, "height": 5, "data": b"xx"}, 12 * S)]
    for i, payload in enumerate(sent):
        node.on_payload(KEYS.image, payload, 10 * S + i)
    node.stop()
    kept = [payload for _, payload, _, _ in read_bus_log(tmp_path / "bus.mcap")]
    png = codec.decode(kept[0])
    assert (png["encoding"], png.frame, png.seq, png.stamp_ns) == ("png", "camera", 7, 10 * S)
    np.testing.assert_array_equal(decode_image(png.body), raw)               # lossless: a replay is bit for bit
    assert kept[1] == sent[1]                                                 # a JPEG frame as it came
    assert kept[2] == sent[2] and node.counters["frames_kept_raw"] == 1      # pixels that do not decode: as sent
