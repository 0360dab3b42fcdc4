"""``tandem doctor``'s judgements without devices: the calibration's plausibility, the clocks, a check that hangs."""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import pytest

from calibration.floor import PARAMS
from calibration.intrinsics import LENS_KEYS
from shared.bus import BusConfig
from shared.models import CameraModel, Models
from tandem.doctor import (
    NA,
    OK,
    PROBLEM,
    Finding,
    Job,
    calibration_problems,
    clock_offsets,
    distortion_fold_px,
    format_table,
    host_clocks,
    one_host,
)

ALL_KEYS = (*LENS_KEYS, *PARAMS)
WEBCAM = CameraModel(width_px=640, height_px=480, focal_px=540.0, cu_px=322.5, cv_px=236.0, k1=-0.32, k2=0.12,
                     p1=0.001, p2=-0.0005, height_m=0.31, pitch_deg=12.0, roll_deg=-0.8, yaw_deg=1.5,
                     lateral_m=0.004)   # a 61° webcam as `tandem calibrate` might find it


def problems(given=ALL_KEYS, **camera) -> list[str]:
    return [p for p, _ in calibration_problems(Models(camera=replace(WEBCAM, **camera)), given, "hw.toml")]


def test_a_calibrated_webcam_is_plausible():
    assert calibration_problems(Models(camera=WEBCAM), ALL_KEYS) == []
    assert calibration_problems(Models(), ALL_KEYS) == []        # the simulated camera (116°, level) too


def test_a_deploy_file_without_the_calibrations_keys_is_told_which_and_the_commands():
    out = calibration_problems(Models(camera=WEBCAM), {"focal_px", "height_m", "offset_m"}, "deploy/hw.toml")
    assert [p for p, _ in out] == [
        "[model.camera] has no width_px, height_px, cu_px, cv_px, k1, k2, p1, p2, k3 (the lens: the defaults are "
        "the simulated camera's)",
        "[model.camera] has no pitch_deg, roll_deg, yaw_deg, lateral_m (the mount: the defaults are the "
        "simulated camera's)"]
    assert out[0][1].startswith("tandem calibrate intrinsics photos/*.png")
    assert out[1][1].startswith("tandem calibrate floor f1.png --pose X,Y,THETA_DEG --deploy deploy/hw.toml")


@pytest.mark.parametrize("camera, expected", [
    ({"focal_px": 2000.0}, "focal_px 2000 gives a 18 deg field of view across 640 px"),
    ({"focal_px": 80.0}, "focal_px 80 gives a 152 deg field of view"),
    # calibrated at 1280x720, used at 640x480: the centre of the other image
    ({"cu_px": 640.0, "cv_px": 360.0}, "the principal point (640, 360) is +320, +120 px off the centre of the "
                                       "640x480 image: it fits a 1280x720 one"),
    ({"height_m": 3.0}, "height_m 3 (plausible: 0.05-1.5 m above the floor)"),
    ({"pitch_deg": -40.0}, "pitch_deg -40: only 0 of 480 rows show the floor"),
    ({"roll_deg": 20.0}, "roll_deg 20 (plausible: within 10)"),
    ({"yaw_deg": -30.0}, "yaw_deg -30 (plausible: within 15)"),
    ({"offset_m": 0.4}, "offset_m 0.4, lateral_m 0.004: the camera 0.3 m or more from Karel's centre"),
    ({"k1": -0.9, "k2": 0.0}, "the distortion (k1 -0.9, k2 0, k3 0) folds back"),
    ({"p1": 0.05}, "tangential distortion p1 0.05, p2 -0.0005 (plausible: within 0.02)"),
])
def test_an_implausible_value_is_named_with_what_would_be_plausible(camera, expected):
    found = problems(**camera)
    assert len(found) == 1 and found[0].startswith(expected), found


def test_the_distortion_must_grow_out_to_the_farthest_corner():
    assert distortion_fold_px(Models(camera=WEBCAM)) is None
    # k1 = -0.9: d/dr r(1 + k1 r²) = 1 - 2.7 r² = 0 at r = 0.609, 329 px out at f = 540: inside (the corner: 400 px)
    fold = distortion_fold_px(Models(camera=replace(WEBCAM, k1=-0.9, k2=0.0)))
    assert fold == pytest.approx(540 * (1 / 2.7) ** 0.5, abs=1.0)
    # the same lens on a smaller sensor: the fold is past the corners
    assert distortion_fold_px(Models(camera=replace(WEBCAM, k1=-0.9, k2=0.0, width_px=400, height_px=300,
                                                    cu_px=200.0, cv_px=150.0))) is None


def test_clock_offsets_are_the_smallest_arrival_minus_stamp_per_service():
    ms = 1_000_000
    samples = [("vision", 1000 * ms, 1003 * ms), ("vision", 2000 * ms, 2001 * ms), ("camera", 1000 * ms, 880 * ms)]
    assert clock_offsets(samples) == pytest.approx({"vision": 0.001, "camera": -0.120})
    row = host_clocks(clock_offsets(samples), "tls/router:7448")
    assert row.result == PROBLEM and row.detail == "camera's clock -120 ms from this host's"
    assert "chrony" in row.fix
    assert host_clocks({"vision": 0.001}, "tls/router:7448").result == OK
    assert host_clocks({}, "tls/router:7448").result == NA


def test_one_host_means_every_endpoint_on_loopback():
    assert one_host(BusConfig())
    assert one_host(BusConfig(mode="client", listen=[], connect=["tls/localhost:7448"]))
    assert not one_host(BusConfig(mode="client", listen=[], connect=["tls/karel-laptop:7448"]))
    assert not one_host(BusConfig(listen=["tcp/0.0.0.0:7447"]))


def test_a_check_that_hangs_is_a_problem_naming_its_target_and_the_rows_after_it_are_not_checked():
    release = threading.Event()
    job = Job([("camera", "rtsp://10.0.0.9/stream"), ("floor lines", "rtsp://10.0.0.9/stream")],
              lambda: release.wait() and [])
    rows = job.findings(time.monotonic() + 0.1, timeout_s=0.1)
    release.set()
    assert [(r.check, r.result) for r in rows] == [("camera", PROBLEM), ("floor lines", NA)]
    assert rows[0].detail == "no answer within 0.1 s from rtsp://10.0.0.9/stream"
    assert rows[1].detail == "not checked: camera did not finish"


def test_a_check_that_raises_is_a_problem_row_not_a_crash():
    def broken():
        raise OSError("bus error")
    rows = Job([("ir", "/dev/ttyUSB0")], broken).findings(time.monotonic() + 5, timeout_s=5)
    assert [(r.check, r.target, r.result) for r in rows] == [("ir", "/dev/ttyUSB0", PROBLEM)]
    assert rows[0].detail == "the check failed: OSError: bus error"


def test_the_table_puts_a_problems_fix_under_it():
    table = format_table([Finding("ir", "/dev/ttyUSB0", PROBLEM, "no PONG", "plug it in"),
                          Finding("camera", "0", OK, "15 frames")]).splitlines()
    assert table[0].split() == ["check", "target", "result", "what", "was", "seen"]
    assert table[1].split() == ["ir", "/dev/ttyUSB0", "problem", "no", "PONG"]
    assert table[2].strip() == "fix: plug it in" and table[2].index("fix") == table[1].index("no PONG")
    assert table[3].split() == ["camera", "0", "ok", "15", "frames"]
