"""The camera's hardware backend against a real video file written with OpenCV."""

import time

import cv2
import numpy as np
import pytest

from services.camera.backends import CameraError, CvCamera
from services.camera.config import CameraConfig
from services.camera.render import render
from shared.images import decode_image, image_body
from shared.models import Models


@pytest.fixture
def video(tmp_path):
    path = tmp_path / "karel.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (320, 240))
    assert writer.isOpened(), "OpenCV cannot write MJPG/AVI here"
    for i in range(10):
        frame = render((1.5 + 0.02 * i, 1.5, 0.0), (1.9 + 0.02 * i, 1.5, 0.0), noise_std=0)
        writer.write(cv2.cvtColor(cv2.resize(frame, (320, 240)), cv2.COLOR_GRAY2BGR))
    writer.release()
    return path


def test_reads_every_frame_at_the_configured_size_and_reopens_at_the_end(video):
    cam = CvCamera(CameraConfig(backend="hardware", source=str(video), reconnect_s=0.05), Models())
    frames = []
    for _ in range(10):
        got = cam.grab(time.time_ns())
        assert got is not None
        frames.append(got)
    stamps = [s for s, _ in frames]
    assert stamps == sorted(stamps)
    assert all(img.shape == (480, 640) and img.dtype == np.uint8 for _, img in frames)   # resized, grey
    assert np.mean(np.abs(frames[0][1].astype(int) - frames[9][1].astype(int))) > 1.0   # the video moves
    assert cam.grab(time.time_ns()) is None            # end of file: the source is lost...
    time.sleep(0.06)
    assert cam.grab(time.time_ns()) is not None        # ...and reopened after reconnect_s
    assert cam.reconnects == 1
    cam.close()


def test_missing_source_is_a_clear_error(tmp_path):
    with pytest.raises(CameraError, match="cannot open camera source .*nothing.avi"):
        CvCamera(CameraConfig(backend="hardware", source=str(tmp_path / "nothing.avi")), Models())


def test_frames_survive_the_bus_encoding(video):
    cam = CvCamera(CameraConfig(backend="hardware", source=str(video)), Models())
    _, img = cam.grab(time.time_ns())
    np.testing.assert_array_equal(decode_image(image_body(img, "mono8")), img)
    jpeg = decode_image(image_body(img, "jpeg"))
    assert jpeg.shape == img.shape and np.mean(np.abs(jpeg.astype(int) - img.astype(int))) < 3.0
    cam.close()
