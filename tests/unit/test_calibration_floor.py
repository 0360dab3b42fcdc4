"""Mount calibration on floor frames rendered with a perturbed true camera."""

from __future__ import annotations

import inspect
import math
from dataclasses import replace

import numpy as np
import pytest

from calibration import CalibrationError
from calibration.floor import PARAMS, calibrate_floor, residuals_px, world_to_camera
from services.camera.render import render
from services.world.lens import TrueCamera
from shared.models import Models

ASSUMED = Models()
# the true mount: height +8 mm, pitch 1.2°, roll −0.7°, yaw 0.5°, lateral 6 mm
TRUE_MOUNT = dict(height_m=ASSUMED.camera.height_m + 0.008, pitch_deg=ASSUMED.camera.pitch_deg + 1.2,
                  roll_deg=-0.7, yaw_deg=0.5, lateral_m=0.006)
POSES = [(0.6, 0.55, math.radians(30)), (2.4, 1.3, math.radians(-40)), (1.5, 2.7, math.radians(120))]
RENDER_TAKES_CAMERA = "camera" in inspect.signature(render).parameters
LENS = dict(k1=-0.05, k2=0.004, p1=0.0004, p2=-0.0003)   # mild wide-angle distortion (f = 200 px)


def frames(mount: dict, poses=POSES, lens: dict | None = None, seed: int = 0):
    """Frames of the floor grid from Karel at ``poses`` with the camera truly mounted as ``mount``."""
    truth = replace(ASSUMED.camera, **mount, **(lens or {}))
    if RENDER_TAKES_CAMERA:
        cam = TrueCamera.like(truth)
        return [render(p, None, None, ASSUMED, rng=seed + i, noise_std=2.0, blur_px=0.7, camera=cam)
                for i, p in enumerate(poses)]
    assert not lens, "distorted frames need render(camera=...)"
    models = replace(ASSUMED, camera=truth)
    return [render(p, None, None, models, rng=seed + i, noise_std=2.0, blur_px=0.7) for i, p in enumerate(poses)]


def test_mount_convention_matches_the_world_camera():
    cam = TrueCamera.like(ASSUMED.camera, **TRUE_MOUNT)
    params = np.array([TRUE_MOUNT[k] for k in PARAMS])
    for pose in POSES:
        R, t = world_to_camera(params, cam.forward_m, pose)
        R2, t2 = cam.world_to_camera(pose)
        assert np.allclose(R, R2) and np.allclose(t, t2)


@pytest.fixture(scope="module")
def perturbed():
    return frames(TRUE_MOUNT)


def _check(res, truth: dict):
    est = res.values()
    print(res.report())
    assert abs(est["height_m"] - truth["height_m"]) < 0.002
    assert abs(est["lateral_m"] - truth["lateral_m"]) < 0.002
    for k in ("pitch_deg", "roll_deg", "yaw_deg"):
        assert abs(est[k] - truth[k]) < 0.1, k
    assert res.rms_px < 0.3


def test_recovers_a_perturbed_mount(perturbed):
    res = calibrate_floor(perturbed, POSES, ASSUMED.camera, ASSUMED.floor)
    _check(res, TRUE_MOUNT)
    snippet = res.snippet(ASSUMED.camera.offset_m)
    assert "[model.camera]" in snippet and "roll_deg" in snippet and "lateral_m" in snippet


def test_recovers_from_a_single_frame():
    pose = [(0.45, 0.5, math.radians(45))]            # looking diagonally across the grid: 4 tapes
    res = calibrate_floor(frames(TRUE_MOUNT, pose, seed=5), pose, ASSUMED.camera, ASSUMED.floor)
    _check(res, TRUE_MOUNT)


@pytest.mark.skipif(not RENDER_TAKES_CAMERA, reason="render() has no camera= (true camera with distortion) yet")
def test_recovers_the_mount_through_a_distorted_lens():
    imgs = frames(TRUE_MOUNT, lens=LENS)
    res = calibrate_floor(imgs, POSES, replace(ASSUMED.camera, **LENS), ASSUMED.floor)
    _check(res, TRUE_MOUNT)


def test_residual_is_zero_at_the_truth():
    # projected grid points, undistorted, lie exactly on their lines
    from calibration.floor import Observations
    params = np.array([TRUE_MOUNT[k] for k in PARAMS])
    R, t = world_to_camera(params, 0.08, POSES[0])
    ys = np.linspace(0.6, 1.5, 5)
    pts = np.column_stack([np.ones(5), ys, np.zeros(5)])
    pc = pts @ R.T + t
    obs = Observations(pc[:, :2] / pc[:, 2:], np.zeros(5, int), np.tile([0.0, 1.0], (5, 1)))
    assert np.allclose(residuals_px(params, obs, POSES[:1], 0.08, 200.0), 0.0, atol=1e-9)


def test_no_tapes_in_view_is_an_error(perturbed):
    blank = np.full_like(perturbed[0], 170)
    with pytest.raises(CalibrationError, match="too few floor tapes"):
        calibrate_floor([blank], POSES[:1], ASSUMED.camera, ASSUMED.floor)


def test_wrong_pose_is_an_error(perturbed):
    # Karel is not where the user says: the tapes are not where they are searched
    with pytest.raises(CalibrationError, match="too few floor tapes|did not converge|diverged|poorly determined"):
        calibrate_floor(perturbed[:1], [(0.1, 0.1, math.radians(75))], ASSUMED.camera, ASSUMED.floor)


def test_pose_count_must_match(perturbed):
    with pytest.raises(CalibrationError, match="poses"):
        calibrate_floor(perturbed, POSES[:2], ASSUMED.camera, ASSUMED.floor)
