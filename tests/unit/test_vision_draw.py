"""The detection overlay (recorder, docs) and the two-detector frame pipeline."""

from __future__ import annotations

import math

import numpy as np

from services.camera.render import render
from services.vision.draw import CENTRE_COLOUR, LINE_COLOUR, VERTEX_COLOUR, draw_detections
from services.vision.lines import detect_floor_lines
from services.vision.marker import detect_marker
from services.vision.pipeline import process_frame
from shared.geometry import compose
from shared.models import Models

MODELS = Models()


def test_overlay_marks_lines_and_the_five_points():
    karel = (3.3, 1.4, math.radians(60))
    img = render(karel, compose(karel, (0.45, 0.05, 0.2)), None, MODELS, rng=1)
    before = img.copy()
    det = detect_marker(img, MODELS.camera, MODELS.marker)
    lines = detect_floor_lines(img, MODELS.camera)
    out = draw_detections(img, lines, det)
    assert np.array_equal(img, before)                       # input untouched
    assert out.shape == img.shape + (3,) and out.dtype == np.uint8
    u0, v0, u1, v1 = lines[0].segment_px
    mid = out[int(round((v0 + v1) / 2)), int(round((u0 + u1) / 2))]
    assert np.abs(mid.astype(int) - LINE_COLOUR).max() < 60
    cu, cv = (int(round(c)) for c in det.centre)
    assert np.abs(out[cv, cu].astype(int) - CENTRE_COLOUR).max() < 60
    u, v = det.top
    ring = out[int(round(v)) - 5:int(round(v)) + 6, int(round(u)) - 5:int(round(u)) + 6].reshape(-1, 3)
    assert np.any(np.abs(ring.astype(int) - VERTEX_COLOUR).max(axis=1) < 40)


def test_overlay_without_detections_is_the_frame_in_colour():
    img = render((1.0, 1.0, 0.0), None, None, MODELS, rng=2)
    out = draw_detections(img, [], None)
    assert np.array_equal(out[..., 0], img) and np.array_equal(out[..., 2], img)
    assert np.array_equal(draw_detections(out), out)


def test_process_frame_runs_both_detectors():
    karel = (3.3, 1.4, math.radians(60))
    img = render(karel, compose(karel, (0.45, 0.05, 0.2)), None, MODELS, rng=1)
    res = process_frame(img, MODELS)
    assert res.marker == detect_marker(img, MODELS.camera, MODELS.marker)
    assert len(res.exclude) == 1 and res.lines
    assert process_frame(render(karel, None, None, MODELS, rng=1), MODELS).exclude == []


def test_the_vision_node_publishes_the_marker_before_it_searches_for_lines():
    from services.vision.config import VisionConfig
    from services.vision.node import VisionNode
    from shared import topics
    from shared.images import image_body
    from shared.localbus import LocalBus
    from shared.messages import Image

    karel = (2.5, 1.5, 0.3)
    img = render(karel, compose(karel, (MODELS.camera.offset_m + 0.4, 0.0, 0.0)), None, MODELS, rng=1)
    bus = LocalBus()
    bus.add(VisionNode(VisionConfig(), MODELS))
    order = []
    bus.tap(topics.MARKER, lambda m: order.append(("marker", m.stamp_ns, m.found)))
    bus.tap(topics.LINES, lambda m: order.append(("lines", m.stamp_ns, len(m.lines) > 0)))
    bus.publish(topics.IMAGE, Image(stamp_ns=123, **image_body(img, "mono8")))
    bus.run_for(0.0)
    assert order == [("marker", 123, True), ("lines", 123, True)]


def test_the_vision_node_counts_and_skips_images_it_cannot_use():
    from services.vision.config import VisionConfig
    from services.vision.node import VisionNode
    from shared import topics
    from shared.images import image_body
    from shared.localbus import LocalBus
    from shared.messages import Image

    bus = LocalBus()
    node = bus.add(VisionNode(VisionConfig(), MODELS))
    out = []
    bus.tap(topics.MARKER, out.append)
    for w, h in ((1, 1), (0, 0), (320, 240)):          # schema-valid, but not this camera's frames
        bus.publish(topics.IMAGE, Image(stamp_ns=1, encoding="mono8", width=w, height=h, data=bytes(w * h)))
    bus.publish(topics.IMAGE, Image(stamp_ns=2, encoding="jpeg", width=640, height=480, data=b"not a jpeg"))
    bus.run_for(0.0)
    assert node.counters["bad_images"] == 4 and out == []
    good = render((2.5, 1.5, 0.3), None, None, MODELS, rng=1)
    bus.publish(topics.IMAGE, Image(stamp_ns=3, **image_body(good, "jpeg")))
    bus.run_for(0.0)
    assert [m.stamp_ns for m in out] == [3]                   # and goes on with the next good one


def test_the_vision_node_looks_round_the_last_marker_first_and_over_the_whole_frame_when_it_is_gone():
    from services.vision.config import VisionConfig
    from services.vision.node import VisionNode
    from shared import topics
    from shared.images import image_body
    from shared.localbus import LocalBus
    from shared.messages import Image

    bus = LocalBus()
    node = bus.add(VisionNode(VisionConfig(), MODELS))
    out = []
    bus.tap(topics.MARKER, out.append)
    offset = MODELS.camera.offset_m
    frames = [(2.5 + 0.01 * i, 1.5, 0.3 + 0.02 * i) for i in range(6)]       # Karel drives and turns behind it
    humanoid = compose(frames[0], (offset + 0.42, 0.02, 0.0))
    for i, karel in enumerate(frames):
        img = render(karel, humanoid, None, MODELS, rng=i)
        bus.publish(topics.IMAGE, Image(stamp_ns=i + 1, **image_body(img, "mono8")))
        bus.run_for(0.0)
        whole = detect_marker(img, MODELS.camera, MODELS.marker)
        assert out[-1].found and np.abs(out[-1].points - whole.points()).max() < 0.2, i
    assert node.counters.get("window_hits") == len(frames) - 1 and not node.counters.get("window_misses")
    bus.publish(topics.IMAGE, Image(stamp_ns=10, **image_body(render(frames[-1], None, None, MODELS, rng=9),
                                                                "mono8")))
    bus.run_for(0.0)
    assert not out[-1].found and node.counters["window_misses"] == 1     # gone: searched, then the whole frame
    assert node._window is None
