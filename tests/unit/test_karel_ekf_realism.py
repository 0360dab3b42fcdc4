"""Karel's EKF against a realistic camera: range-dependent R floor, lines at the frame's stamp,
no association to the neighbouring grid line under a pitch bias (rendered frames, real vision)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from services.camera.render import render
from services.karel_ekf.config import KarelEKFConfig
from services.karel_ekf.ekf import KarelEKF
from services.karel_ekf.lines import LineMap, calibration_noise, normalize_line
from services.karel_ekf.odometry import ArcOdometry
from services.vision.lines import line_from_floor_points, world_line_in_karel
from services.vision.pipeline import process_frame
from shared.geometry import wrap_scalar
from shared.models import CameraModel, FloorGrid, KarelModel, Models
from shared.stats import chi2_ppf

KAREL, GRID, CAM = KarelModel(), FloorGrid(), CameraModel()
DT_NS = 20_000_000


def test_line_between_wheel_samples_is_applied_at_the_interpolated_pose():
    cfg = KarelEKFConfig(stamp_std_ms=0.0, calib_pitch_std_deg=0.0, calib_height_std_m=0.0)
    step = 0.02 / KAREL.wheel_radius_right_m          # 2 cm straight ahead per sample
    R = np.diag([1e-6, 1e-6])
    results = {}
    for order in ("line first", "line late"):
        ekf = KarelEKF(cfg, GRID, KAREL)
        ekf.reset(0, [2.3, 1.5, 0.0], np.diag([1e-4, 1e-4, 1e-6]))
        ekf.predict(DT_NS, step, step)                  # at 20 ms: x = 2.32
        z = [(3.0 - 2.33, 0.0)]                         # line x = 3 seen exactly at 30 ms (x = 2.33)
        if order == "line first":
            res = ekf.update_lines(DT_NS + DT_NS // 2, z, R=R)
            assert res.pending == 1 and ekf.status()["pending_lines"] == 1
            ekf.predict(2 * DT_NS, step, step)
        else:
            ekf.predict(2 * DT_NS, step, step)
            res = ekf.update_lines(DT_NS + DT_NS // 2, z, R=R)
            assert res.accepted == 1 and res.replayed == 1
        results[order] = (ekf.mu, ekf.Sigma)
        # exact measurement at the interpolated pose: no correction, x = 2.34 at 40 ms
        assert ekf.mu[0] == pytest.approx(2.34, abs=1e-9) and ekf.counters["accepted"] == 1
    np.testing.assert_array_equal(results["line first"][0], results["line late"][0])
    np.testing.assert_array_equal(results["line first"][1], results["line late"][1])
    # the previous policy (pose of the earlier sample, x = 2.32) moves x by ~1 cm towards 2.33
    ekf = KarelEKF(cfg, GRID, KAREL)
    ekf.reset(0, [2.3, 1.5, 0.0], np.diag([1e-4, 1e-4, 1e-6]))
    ekf.predict(DT_NS, step, step)
    ekf.update_lines(DT_NS, [(3.0 - 2.33, 0.0)], R=R)
    assert ekf.mu[0] > 2.328


def test_split_wheel_sample_keeps_mean_and_covariance():
    odo = ArcOdometry.from_model(KAREL, 0.05, 0.05)
    mu, S = np.array([1.0, 2.0, 0.3]), np.diag([1e-4, 2e-4, 1e-3])
    whole = odo.propagate(mu, S, 0.4, 0.3)
    a = odo.propagate(mu, S, 0.4, 0.3, fraction=0.3)
    b = odo.propagate(*a, 0.4, 0.3, fraction=0.7)
    np.testing.assert_allclose(b[0], whole[0], atol=1e-12)
    np.testing.assert_allclose(b[1], whole[1], rtol=0.02)


def test_calibration_floor_grows_with_range_as_derived():
    sig_th, sig_h = math.radians(1.0), 0.01
    h, D = CAM.height_m, CAM.offset_m
    prev = None
    for r in (0.3, 0.6, 1.0, 1.5, 2.0):
        R = calibration_noise((D + r, 0.0), D, 0.0, h, sig_th, sig_h, 0.002, math.radians(0.1))
        want_rho = 0.002 ** 2 + (sig_th * (h * h + r * r) / h) ** 2 + (sig_h * r / h) ** 2
        assert R[0, 0] == pytest.approx(want_rho, rel=1e-12)
        assert R[1, 1] == pytest.approx(math.radians(0.1) ** 2, rel=1e-12)   # α = 0: no angle term
        R90 = calibration_noise((r, math.pi / 2), D, 0.0, h, sig_th, sig_h)   # a line beside Karel at r
        assert math.sqrt(R90[1, 1]) == pytest.approx(sig_th * r / h, rel=1e-12)
        if prev is not None:
            assert R[0, 0] > prev
        prev = R[0, 0]
    # σ_ρ at 2 m: ~24 cm for a 1° pitch uncertainty (far lines carry little position information)
    assert 0.2 < math.sqrt(prev) < 0.3


@pytest.mark.parametrize("alpha_deg", [0.0, 30.0, -60.0, 55.0])
def test_pitch_jacobian_matches_backprojection_through_the_camera_model(alpha_deg):
    """J_θ against CameraModel: a floor line seen by a camera pitched 0.3° more than assumed."""
    delta = math.radians(0.3)
    assumed, true = CameraModel(pitch_deg=2.0), CameraModel(pitch_deg=2.0 + math.degrees(delta))
    a = math.radians(alpha_deg)
    n, t = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    r = 1.0                                            # from the camera's foot point
    foot = np.array([CAM.offset_m, 0.0])
    p, q = foot + r * n - 0.3 * t, foot + r * n + 0.3 * t
    uv = true.project(np.array([[*p, 0.0], [*q, 0.0]]))
    fp = assumed.pixels_to_floor(uv)
    rho0, a0 = normalize_line(float(n @ p), a)
    rho1, a1 = line_from_floor_points(fp[0], fp[1])
    if abs(wrap_scalar(a1 - a0)) > math.pi / 2:
        rho1, a1 = -rho1, a1 + math.pi
    measured = np.array([rho1 - rho0, wrap_scalar(a1 - a0)])
    h = CAM.height_m
    rs = rho0 - CAM.offset_m * math.cos(a0)
    j_a = -math.sin(a0) * rs / h
    j_th = np.array([-math.cos(a0) * (h * h + rs * rs) / h - j_a * CAM.offset_m * math.sin(a0), j_a])
    np.testing.assert_allclose(calibration_noise((rho0, a0), CAM.offset_m, 0.0, h, 1.0, 0.0), np.outer(j_th, j_th),
                               rtol=1e-12)
    # the assumed pitch is too small by δ: the same as the model's pitch moved by −δ
    np.testing.assert_allclose(measured, -j_th * delta, atol=0.05 * np.abs(j_th).max() * delta)


def test_far_line_biased_by_pitch_towards_the_next_grid_line_is_rejected_as_ambiguous():
    """Camera pitched 1.5° more than assumed: line x = 4, 2.6 m ahead, back-projects ~0.77 m too far."""
    pose = (1.32, 1.5, 0.0)
    true_cam, assumed = CameraModel(pitch_deg=1.5), CameraModel()
    pts = np.array([[4.0 - pose[0], -0.3, 0.0], [4.0 - pose[0], 0.3, 0.0]])     # x = 4 in K
    fp = assumed.pixels_to_floor(true_cam.project(pts))
    z = line_from_floor_points(fp[0], fp[1])
    assert 0.6 < z[0] - 2.68 < 0.95                                          # biased towards x = 5
    ekf = KarelEKF(KarelEKFConfig(calib_pitch_std_deg=1.0), GRID, KAREL, camera=assumed)
    ekf.reset(0, pose, np.diag([0.02 ** 2, 0.02 ** 2, math.radians(1.0) ** 2]))
    R = np.diag([0.002 ** 2, math.radians(0.1) ** 2])
    a = ekf.map.associate(np.array(z), ekf.mu, ekf.Sigma, R + ekf.calibration_floor(z))
    assert ekf.map.c[a.index] == 5.0 and a.d2 <= chi2_ppf(0.99, 2)           # the nearest is the wrong line
    before = ekf.mu
    res = ekf.update_lines(1, [z], R=R)
    assert res.accepted == 0 and ekf.status()["rejected_ambiguous"] == 1, ekf.status()
    np.testing.assert_array_equal(ekf.mu, before)
    res = ekf.update_lines(2, [(3.0 - pose[0], 0.0)], R=R)                   # a near line: x = 3 only
    assert res.accepted == 1


# ------------------------------------------------------------------ rendered drive, biased pitch
def drive(pitch_error_deg: float, frames: int = 30, seed: int = 4):
    """Karel drives 3 s past grid lines; frames rendered with a camera pitched more than assumed."""
    rng = np.random.default_rng(seed)
    models = Models()
    world = replace(models, camera=replace(models.camera, pitch_deg=pitch_error_deg))
    cfg = KarelEKFConfig(alpha_right=0.03, alpha_left=0.03)
    ekf = KarelEKF(cfg, GRID, KAREL, camera=models.camera)
    odo = ArcOdometry.from_model(KAREL)
    truth = np.array([2.35, 1.45, 0.35])
    ekf.reset(0, truth, np.diag([1e-4, 1e-4, math.radians(0.5) ** 2]))
    lm = LineMap(GRID)
    log = []                                               # (d², d²_second, index, true index) per association
    source: dict[tuple[float, float], int] = {}
    orig = ekf.map.associate

    def spy(z, pose, Sigma, R, cross=None):
        a = orig(z, pose, Sigma, R, cross)
        # z is the detection less C b̂ (b̂ = 0 unless the calibration is estimated): its nearest source
        key = min(source, key=lambda k: abs(k[0] - z[0]) + abs(wrap_scalar(k[1] - z[1])))
        log.append((a.d2, a.d2_second, a.index, source[key]))
        return a
    ekf.map.associate = spy
    r, b = KAREL.wheel_radius_right_m, KAREL.wheel_separation_m
    errors, n_lines = [], 0
    for k in range(1, frames * 5 + 1):
        t = k * DT_NS * 1e-9
        v, w = 0.3, 0.5 * math.sin(1.3 * t)
        mr, ml = (v + w * b / 2) / r * DT_NS * 1e-9, (v - w * b / 2) / r * DT_NS * 1e-9
        tr, tl = mr * (1 + rng.normal(0, 0.01)), ml * (1 + rng.normal(0, 0.01))
        if k % 5 == 3:                                     # a frame 7 ms after the previous wheel sample
            at_frame = odo.g(truth, 0.35 * tr, 0.35 * tl)
            found = process_frame(render(at_frame, None, None, world, rng=k), models)
            z = np.array([ln.rho_alpha for ln in found.lines]).reshape(-1, 2)
            covs = np.array([ln.cov for ln in found.lines]).reshape(-1, 2, 2)
            source.clear()                                 # this frame's detections, associated at the next sample
            for zi in z:
                zz = normalize_line(*zi)
                truths = [world_line_in_karel(bt, c, at_frame) for bt, c in zip(lm.beta, lm.c, strict=True)]
                cost = [min(abs(zz[0] - tt[0]) + abs(wrap_scalar(zz[1] - tt[1])),
                            abs(zz[0] + tt[0]) + abs(wrap_scalar(zz[1] - tt[1] - math.pi))) for tt in truths]
                source[(zz[0], zz[1])] = int(np.argmin(cost))
            n_lines += len(z)
            ekf.update_lines(k * DT_NS - 13_000_000, z, R=covs)
        truth = odo.g(truth, tr, tl)
        ekf.predict(k * DT_NS, mr, ml)
        errors.append(float(np.hypot(*(ekf.mu[:2] - truth[:2]))))
    return ekf, np.array(errors), log, n_lines


@pytest.fixture(scope="module")
def biased_drive():
    return drive(1.5)


def test_pitch_error_never_associates_the_neighbouring_grid_line(biased_drive):
    ekf, errors, log, n_lines = biased_drive
    gate, amb = chi2_ppf(0.99, 2), chi2_ppf(0.9999, 2)
    accepted = [(i, j) for d2, d2s, i, j in log if d2 <= gate and d2s > amb]
    assert n_lines >= 40 and len(accepted) >= 15, (n_lines, len(accepted), ekf.status())
    wrong = [(i, j) for i, j in accepted if i != j]
    assert not wrong, wrong
    assert ekf.counters["accepted"] >= 15


def test_pitch_error_keeps_the_error_bounded(biased_drive):
    ekf, errors, _, _ = biased_drive
    assert errors.max() < 0.05, (errors.max(), ekf.status())
