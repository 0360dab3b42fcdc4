"""SimCamera: the scene as it was at exposure time, drops, and stamps like the hardware driver."""

from __future__ import annotations

import time
from dataclasses import replace

import cv2
import numpy as np
import pytest

from services.camera.backends import CvCamera, SimCamera
from services.camera.config import CameraConfig
from services.camera.render import render
from services.world.truth import CameraTruth, WorldTruth, realize
from shared.images import decode_image
from shared.maps import floor_area
from shared.messages import Truth
from shared.models import Models

MODELS = replace(Models(), camera=replace(Models().camera, width_px=160, height_px=120, focal_px=50.0,
                                          cu_px=80.0, cv_px=60.0))
CLEAN = CameraTruth(focal_px=50.0, cu_px=80.0, cv_px=60.0, noise_std=0.0, blur_px=0.0)
SPEED = 1.0                       # Karel drives along +x at 1 m/s in the fed truth
T0 = 10**12


def karel_at(t_ns: int) -> tuple[float, float, float]:
    return (2.0 + SPEED * (t_ns - T0) * 1e-9, 2.5, 0.0)


def sim(truth: CameraTruth, cfg: CameraConfig | None = None, seed: int = 3) -> SimCamera:
    """A sim camera sending raw frames (its render process encodes them as the config says)."""
    real = realize(WorldTruth(camera=truth), seed, 160, 120)
    return SimCamera(None, MODELS, floor_area(MODELS), replace(cfg or CameraConfig(), encoding="mono8"), seed, real)


def grab(cam: SimCamera, t_ns: int) -> tuple[int, np.ndarray] | None:
    """A grab's stamp and pixels."""
    got = cam.grab(t_ns)
    return None if got is None else (got[0], decode_image(got[1]))


def feed(cam: SimCamera, until_ns: int, since_ns: int = T0, step_ns: int = 10_000_000) -> None:
    """Truth at 100 Hz, as the world publishes it."""
    ks, hs = [], []
    for t in range(since_ns, until_ns + 1, step_ns):
        ks.append(Truth(stamp_ns=t, pose=np.array(karel_at(t))))
        hs.append(Truth(stamp_ns=t, pose=np.array([karel_at(t)[0] + 0.5, 2.5, 0.0])))
    cam.take(ks, hs)


def shown(img: np.ndarray, t_ns: int) -> float:
    """Mean absolute difference between ``img`` and an ideal render of the truth at ``t_ns``."""
    k = karel_at(t_ns)
    ref = render(k, (k[0] + 0.5, 2.5, 0.0), models=MODELS, noise_std=0)
    return float(np.mean(np.abs(img.astype(int) - ref)))


def test_ideal_profile_shows_and_stamps_the_newest_truth():
    cam = sim(CLEAN)
    assert cam.grab(T0) is None                                  # no truth yet
    feed(cam, T0 + 500_000_000)
    stamp, img = grab(cam, T0 + 503_000_000)
    assert stamp == T0 + 500_000_000                             # the truth instant it shows
    assert shown(img, stamp) == 0.0                              # exactly that scene


def test_the_scene_is_the_one_at_exposure_time_and_the_stamp_is_arrival_minus_the_offset():
    truth = replace(CLEAN, latency_ms=120.0)
    cam = sim(truth, CameraConfig(latency_offset_ms=100.0))
    feed(cam, T0 + 1_000_000_000)
    stamp, img = grab(cam, T0 + 1_000_000_000)
    arrival = T0 + 1_000_000_000
    assert stamp == arrival - 100_000_000                        # host receive time − latency_offset_ms
    assert shown(img, arrival - 120_000_000) == 0.0              # exposed 120 ms (the true latency) earlier
    assert shown(img, stamp) > 0.3                               # not the instant the stamp claims


def test_a_frame_waits_for_the_truth_it_must_show_and_arrives_as_late_as_it_comes():
    # a = min(t, N + L − S): with 30 ms of latency and 50 ms of exposure the last row ends 20 ms after the read
    truth = replace(CLEAN, latency_ms=30.0, exposure_ms=50.0)
    cam = sim(truth)
    feed(cam, T0 + 1_000_000_000)
    stamp, _ = cam.grab(T0 + 1_005_000_000)
    assert stamp == T0 + 1_000_000_000 + 30_000_000 - cam.exposure.span_ns


def test_the_next_frame_is_rendered_ahead_once_the_truth_covers_it_and_is_the_frame_rendered_at_its_grab():
    truth = replace(CLEAN, latency_ms=120.0, exposure_ms=20.0, readout_ms=20.0)
    period = int(1e9 / 15)
    t1, t2 = T0 + 1_000_000_000, T0 + 1_000_000_000 + period
    ahead, at_grab = sim(truth), sim(truth)
    feed(ahead, t2)
    feed(at_grab, t2)
    assert ahead.grab(t1) is not None
    assert ahead._job is not None and ahead._job[0] == t2         # the truth covers frame 2: rendering already
    stamp, img = grab(ahead, t2)
    stamp_b, img_b = grab(at_grab, t2)                            # its first grab: rendered there and then
    assert stamp == stamp_b == t2
    assert np.array_equal(img, img_b)
    assert shown(img, t2 - 100_000_000) < shown(img, t2)         # the scene as it was mid-exposure


def test_latency_jitter_changes_the_instant_shown():
    cam = sim(replace(CLEAN, latency_ms=100.0, latency_jitter_ms=10.0))
    feed(cam, T0 + 1_000_000_000)
    frames = [grab(cam, T0 + 1_000_000_000)[1] for _ in range(4)]
    assert any(not np.array_equal(frames[0], f) for f in frames[1:])


def test_frames_are_dropped_at_the_configured_rate():
    cam = sim(replace(CLEAN, drop_fraction=0.2))
    feed(cam, T0 + 100_000_000)
    n = 300
    got = sum(cam.grab(T0 + 100_000_000) is not None for _ in range(n))
    assert cam.dropped == n - got
    assert (n - got) / n == pytest.approx(0.2, abs=0.06)         # ±2.6σ


def test_history_is_kept_only_as_long_as_needed():
    cam = sim(replace(CLEAN, latency_ms=100.0))
    feed(cam, T0 + 10_000_000_000)
    assert len(cam.history._karel.t) < 200                     # ~1.1 s at 100 Hz, not 10 s


def test_hardware_frames_are_stamped_host_time_minus_the_offset(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (160, 120))
    assert writer.isOpened()
    for _ in range(3):
        writer.write(np.full((120, 160, 3), 128, np.uint8))
    writer.release()
    cam = CvCamera(CameraConfig(backend="hardware", source=str(path), latency_offset_ms=80.0), MODELS)
    before = time.time_ns()
    stamp, _ = cam.grab(before)
    after = time.time_ns()
    cam.close()
    assert before - 80_000_000 <= stamp <= after - 80_000_000
