"""The assumed camera's new keys (lens distortion, lateral offset, roll, yaw) and vision's undistortion."""

from __future__ import annotations

import inspect
import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from services.camera.render import render
from services.vision.features import features_from_poses
from services.vision.lines import same_line, world_line_in_karel
from services.vision.pipeline import (
    _undistort_maps,
    find_marker,
    find_marker_near,
    process_frame,
    search_window,
    undistort,
)
from services.world.lens import TrueCamera
from shared.models import CameraModel, Models

MODELS = Models()
K1, K2 = -0.3, 0.08


def old_R_ck(pitch_deg):
    c, s = math.cos(math.radians(pitch_deg)), math.sin(math.radians(pitch_deg))
    return np.array([[0.0, -1.0, 0.0], [-s, 0.0, -c], [c, 0.0, -s]])


@pytest.mark.parametrize("pitch_deg", [0.0, 1.0, -3.0, 10.0])
def test_new_keys_zero_give_the_old_numbers(pitch_deg):
    cam = CameraModel(pitch_deg=pitch_deg)
    R = old_R_ck(pitch_deg)
    np.testing.assert_array_equal(cam.R_ck, R)
    np.testing.assert_array_equal(cam.t_k, [0.08, 0.0, 0.30])
    t = -R @ np.array([0.08, 0.0, 0.30])
    np.testing.assert_array_equal(cam.floor_homography(), cam.K @ np.column_stack([R[:, 0], R[:, 1], t]))
    uv = np.array([[320.0, 400.0], [10.0, 470.0], [600.0, 300.0]])
    rays = np.column_stack([(uv - [320.0, 240.0]) / 200.0, np.ones(3)]) @ R
    old = np.array([0.08, 0.0]) + (-0.30 / rays[:, 2])[:, None] * rays[:, :2]
    np.testing.assert_array_equal(cam.pixels_to_floor(uv), old)
    assert cam.horizon_v_px == 240.0 - 200.0 * math.tan(math.radians(pitch_deg))
    assert cam.horizon_v_max_px == cam.horizon_v_px
    assert not cam.has_distortion


@pytest.mark.parametrize("kw", [dict(roll_deg=3.0), dict(yaw_deg=-4.0, lateral_m=0.03),
                                dict(pitch_deg=6.0, roll_deg=-2.0, yaw_deg=2.5, lateral_m=-0.02)])
def test_mount_agrees_with_the_simulators_true_camera(kw):
    """TrueCamera is independent code with the same documented convention: a cross-check."""
    cam = CameraModel(**kw)
    true = TrueCamera.like(cam)
    np.testing.assert_allclose(cam.R_ck, true.R_ck, atol=1e-15)
    pose = (2.0, 1.0, 0.4)
    rng = np.random.default_rng(0)
    fk = np.column_stack([rng.uniform(0.4, 2.0, 50), rng.uniform(-0.8, 0.8, 50), np.zeros(50)])
    c, s = math.cos(pose[2]), math.sin(pose[2])
    fw = np.column_stack([pose[0] + c * fk[:, 0] - s * fk[:, 1], pose[1] + s * fk[:, 0] + c * fk[:, 1], fk[:, 2]])
    uv = true.project_world(pose, fw, distort=False)
    np.testing.assert_allclose(cam.project(fk), uv, atol=1e-9)
    np.testing.assert_allclose(cam.pixels_to_floor(uv), fk[:, :2], atol=1e-9)
    # the horizon: just below it the floor, just above it none, along the whole (tilted) line
    u = np.linspace(0, cam.width_px - 1, 9)
    hv = cam.horizon_v_at(u)
    assert np.all(np.isfinite(cam.pixels_to_floor(np.column_stack([u, hv + 0.5]))))
    assert np.all(np.isnan(cam.pixels_to_floor(np.column_stack([u, hv - 0.5]))))
    assert cam.horizon_v_max_px == pytest.approx(float(hv.max()), abs=1e-9)


def test_lines_with_roll_yaw_and_lateral_offset():
    """Rendered through a rolled, yawed, shifted camera (the renderer projects with CameraModel)."""
    cam = CameraModel(roll_deg=2.0, yaw_deg=3.0, lateral_m=0.03, pitch_deg=4.0)
    models = replace(MODELS, camera=cam)
    errs = []
    for pose in [(2.3, 1.4, 0.3), (4.6, 2.7, 2.0), (6.4, 4.3, -1.2)]:
        img = render(pose, None, None, models, rng=1)
        found = process_frame(img, models)
        truth = [world_line_in_karel(b, c, pose) for b, c in MODELS.floor.lines()]
        for ln in found.lines:
            match = [t for t in truth if same_line(t, ln.rho_alpha, 0.05, math.radians(3))]
            assert match, ln.rho_alpha
            errs.append((abs(ln.rho_m - match[0][0]), abs(math.remainder(ln.alpha_rad - match[0][1], math.pi))))
    errs = np.array(errs)
    assert len(errs) >= 5
    assert np.max(errs[:, 0]) < 0.01 and np.max(errs[:, 1]) < math.radians(0.5), errs.max(axis=0)


# --------------------------------------------------------------------------- distortion
_MAPS: dict = {}


def distort_image(img: np.ndarray, lens: TrueCamera) -> np.ndarray:
    """What a camera with ``lens`` shows, from an ideal-pinhole render with the same K."""
    key = tuple(lens.distortion)
    if key not in _MAPS:
        v, u = np.mgrid[0:lens.height_px, 0:lens.width_px]
        ideal = lens.ideal_pixels_of(np.column_stack([u.ravel(), v.ravel()]).astype(float))
        _MAPS[key] = (ideal[:, 0].reshape(u.shape).astype(np.float32), ideal[:, 1].reshape(u.shape).astype(np.float32))
    mx, my = _MAPS[key]
    return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def distorted_render(karel, humanoid, seed):
    lens = TrueCamera.like(MODELS.camera, k1=K1, k2=K2)
    if "camera" in inspect.signature(render).parameters:
        return render(karel, humanoid, None, MODELS, rng=seed, camera=lens)
    img = distort_image(render(karel, humanoid, None, MODELS, rng=seed, noise_std=0.0), lens)
    noise = np.random.default_rng(seed).normal(0.0, 2.0, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


POSES = [((2.3, 1.4, 0.3), (2.85, 1.55, 0.1)), ((4.6, 2.7, 2.0), (4.45, 3.15, 1.7)),
         ((6.4, 4.3, -1.2), (6.55, 3.9, -1.0)), ((3.5, 5.6, 3.0), (3.05, 5.5, 3.3)),
         ((7.7, 1.3, 1.0), (7.9, 1.75, 1.4)), ((1.6, 3.2, -0.6), (2.0, 3.0, -0.8))]


def run_vision(camera: CameraModel):
    """(line errors (N, 2) [m, rad], lines found, marker feature errors (M, 4) px) over POSES."""
    models = replace(MODELS, camera=camera)
    line_err, marker_err, n_lines = [], [], 0
    for i, (karel, hp) in enumerate(POSES):
        found = process_frame(distorted_render(karel, hp, seed=i), models)
        truth = [world_line_in_karel(b, c, karel) for b, c in MODELS.floor.lines()]
        for ln in found.lines:
            n_lines += 1
            match = [t for t in truth if same_line(t, ln.rho_alpha, 0.15, math.radians(8))]
            if not match:
                line_err.append((math.inf, math.inf))
                continue
            line_err.append((abs(ln.rho_m - match[0][0]), abs(math.remainder(ln.alpha_rad - match[0][1], math.pi))))
        exact = features_from_poses(karel, hp, MODELS.camera, MODELS.marker)
        if found.marker is None:
            marker_err.append((math.inf,) * 4)
        else:
            f = found.marker.features
            marker_err.append((abs(f.h_I - exact.h_I), abs(f.u_I - exact.u_I), abs(f.l1 - exact.l1),
                               abs(f.l2 - exact.l2)))
    return np.array(line_err).reshape(-1, 2), n_lines, np.array(marker_err)


@pytest.fixture(scope="module")
def with_and_without():
    return run_vision(CameraModel(k1=K1, k2=K2)), run_vision(CameraModel())


def test_undistorted_vision_finds_lines_and_marker(with_and_without):
    (lines, n, marker), _ = with_and_without
    assert n >= 12
    assert np.max(lines[:, 0]) < 0.01 and np.max(lines[:, 1]) < math.radians(0.5), lines.max(axis=0)
    assert np.all(np.isfinite(marker)), marker
    assert np.max(marker) < 0.5, marker


def test_missing_coefficients_are_measurably_worse(with_and_without):
    (lines, n, marker), (lines0, n0, marker0) = with_and_without
    rho_med, rho0_med = np.median(lines[:, 0]), np.median(np.where(np.isfinite(lines0[:, 0]), lines0[:, 0], 1.0))
    assert n0 < n or rho0_med > 5 * rho_med, (n0, n, rho0_med, rho_med)
    worst0 = np.where(np.isfinite(marker0), marker0, 99.0).max(axis=1)
    assert np.median(worst0) > 2 * np.median(marker.max(axis=1)), (worst0, marker.max(axis=1))


def test_undistort_skipped_without_coefficients_and_maps_points():
    img = np.random.default_rng(0).integers(0, 255, (480, 640), dtype=np.uint8)
    assert undistort(img, CameraModel()) is img
    cam = CameraModel(k1=K1, k2=K2)
    lens = TrueCamera.like(cam)
    # a dot at an ideal pixel, drawn where the lens puts it, comes back at the ideal pixel
    ideal = np.array([[520.0, 400.0]])
    xn = (ideal - [320.0, 240.0]) / 200.0
    dist = lens.camera_to_pixels(np.column_stack([xn, [1.0]]))[0]
    frame = np.zeros((480, 640), np.uint8)
    cv2.circle(frame, (int(round(dist[0] * 16)), int(round(dist[1] * 16))), 3 * 16, 255, -1, cv2.LINE_AA, 4)
    out = undistort(frame, cam).astype(float)
    v, u = np.mgrid[0:480, 0:640]
    centroid = np.array([(out * u).sum(), (out * v).sum()]) / out.sum()
    assert np.linalg.norm(centroid - ideal[0]) < 0.6, centroid


def test_the_marker_found_in_a_search_window_is_the_whole_frames_within_a_fifth_of_a_pixel():
    """The vision node looks first round the last frame's marker, undistorting only that window: the same
    pixels there as the whole frame's undistortion, and the same marker, moved or not within the window."""
    models = replace(MODELS, camera=CameraModel(k1=K1, k2=K2))
    found = 0
    for i, (karel, hp) in enumerate(POSES):
        raw = distorted_render(karel, hp, seed=i)
        full = undistort(raw, models.camera)
        whole = find_marker(full, models)
        if whole is None:
            continue
        found += 1
        box = search_window(whole, raw.shape)
        assert box is not None and (box[2] - box[0]) * (box[3] - box[1]) < 0.3 * raw.size, box
        u0, v0, u1, v1 = box
        m1, m2 = _undistort_maps(models.camera)
        crop = cv2.remap(raw, m1[v0:v1, u0:u1], m2[v0:v1, u0:u1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        assert np.array_equal(crop, full[v0:v1, u0:u1])
        for du, dv in ((0, 0), (14, -9), (-20, 12)):          # the window of a marker that moved since
            shifted = (max(0, u0 + du), max(0, v0 + dv), min(640, u1 + du), min(480, v1 + dv))
            near = find_marker_near(raw, models, shifted)
            assert near is not None, (i, shifted)
            assert np.abs(near.points() - whole.points()).max() < 0.2, (i, near.points() - whole.points())
            f, g = near.features, whole.features
            assert abs(f.u_I - g.u_I) < 0.2 and abs(f.h_I - g.h_I) < 0.2, (f, g)
        far = (0, 0, 120, 100) if whole.centre[0] > 200 else (500, 0, 640, 100)
        assert find_marker_near(raw, models, far) is None                 # not there: the node searches it all
    assert found >= 5
