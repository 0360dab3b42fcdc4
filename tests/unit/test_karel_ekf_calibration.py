"""Karel's EKF with the camera's calibration errors as states (``calibration_states``, docs/estimators.md §2–3):
a constant pitch bias keeps the pose NEES honest ("consider", "estimate") where the white floor ("off") is
overconfident; "estimate" recovers a known pitch error from rendered frames; late lines stay bit-identical."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from services.camera.render import render
from services.karel_ekf.config import KarelEKFConfig
from services.karel_ekf.ekf import KarelEKF
from services.karel_ekf.lines import (
    CameraGeometry,
    LineMap,
    calibration_jacobians,
    calibration_noise,
    camera_jacobians,
    normalize_line,
)
from services.karel_ekf.odometry import ArcOdometry
from services.vision.lines import line_from_floor_points
from services.vision.pipeline import process_frame
from services.world.lens import TrueCamera
from shared.config import from_dict
from shared.errors import ConfigError
from shared.geometry import wrap_scalar
from shared.models import CameraModel, FloorGrid, KarelModel, Models
from shared.stats import chi2_ppf
from tests.unit.test_karel_ekf_filter import visible_lines as raw_visible_lines

KAREL, GRID, CAM = KarelModel(), FloorGrid(), CameraModel()
DT_NS = 20_000_000
VISION_R = np.diag([0.002 ** 2, math.radians(0.2) ** 2])     # the fit's own noise (vision's "covs")
ALPHA = 0.02


def visible_lines(pose, lm):
    """(ρ ≥ 0, α) in K of the grid lines crossing the floor patch ahead."""
    return [normalize_line(*z) for z in raw_visible_lines(pose, lm, x_range=(0.35, 1.8), y_half=0.8)]


def biased_run(mode: str, b_true, seed: int, duration_s: float = 12.0, line_every: int = 2):
    """Wobbly drive; every detection is z = h(truth) + C(z) b_true + vision noise (b constant over the run)."""
    rng = np.random.default_rng(seed)
    cfg = KarelEKFConfig(alpha_right=ALPHA, alpha_left=ALPHA, calibration_states=mode)
    ekf = KarelEKF(cfg, GRID, KAREL, camera=CAM)
    odo, lm = ArcOdometry.from_model(KAREL), LineMap(GRID)
    truth = np.array([2.4, 1.6, 0.2])
    P0 = np.diag([0.01 ** 2, 0.01 ** 2, math.radians(1.0) ** 2])
    ekf.reset(0, truth + rng.multivariate_normal(np.zeros(3), P0), P0)
    r, b = KAREL.wheel_radius_right_m, KAREL.wheel_separation_m
    nees = []
    for k in range(1, int(duration_s / 0.02) + 1):
        v, w = 0.3, 0.35 + 0.4 * math.sin(0.4 * k * 0.02)
        mr, ml = (v + w * b / 2) / r * 0.02, (v - w * b / 2) / r * 0.02
        truth = odo.g(truth, mr + rng.normal(0, ALPHA * abs(mr)), ml + rng.normal(0, ALPHA * abs(ml)))
        ekf.predict(k * DT_NS, mr, ml)
        if k % line_every == 0:
            zs = []
            for z in visible_lines(truth, lm):
                C = calibration_jacobians(z, CAM.offset_m, CAM.lateral_m, CAM.height_m, v, w)
                zs.append(normalize_line(*(np.array(z) + C @ b_true + rng.multivariate_normal(np.zeros(2), VISION_R))))
            if zs:
                ekf.update_lines(k * DT_NS, zs, R=np.broadcast_to(VISION_R, (len(zs), 2, 2)))
        e = ekf.mu - truth
        e[2] = wrap_scalar(e[2])
        nees.append(e @ np.linalg.solve(ekf.Sigma, e))
    return ekf, np.array(nees)


PITCH_1SD = np.array([math.radians(1.0), 0.0, 0.0])         # exactly the prior σ_θ, constant


@pytest.fixture(scope="module")
def nees_by_mode():
    runs = 6
    out = {}
    for mode in ("off", "consider", "estimate"):
        per_run, ekfs = [], []
        for i in range(runs):
            ekf, nees = biased_run(mode, PITCH_1SD * (1 if i % 2 == 0 else -1), seed=i)
            per_run.append(nees[100:].mean())                # after the first 2 s
            ekfs.append(ekf)
        out[mode] = (np.array(per_run), ekfs)
    return out


def test_constant_pitch_bias_keeps_pose_nees_inside_bounds_with_calibration_states(nees_by_mode):
    runs = len(nees_by_mode["off"][0])
    lo, hi = chi2_ppf(0.025, 3 * runs) / runs, chi2_ppf(0.975, 3 * runs) / runs     # one sample per run
    for mode in ("consider", "estimate"):
        nees, ekfs = nees_by_mode[mode]
        assert lo <= nees.mean() <= hi, (mode, nees, lo, hi)
        assert all(e.counters["accepted"] > 1000 and e.counters["rejected_gate"] < 0.01 * e.counters["accepted"] for e in ekfs), mode
    off = nees_by_mode["off"][0]
    assert off.mean() > 2 * hi, (off, hi)                                            # white floor: overconfident


def test_estimate_mode_learns_the_synthetic_pitch_bias_and_consider_keeps_the_prior(nees_by_mode):
    for i, ekf in enumerate(nees_by_mode["estimate"][1]):
        b, Pbb = ekf.calibration
        want = PITCH_1SD[0] * (1 if i % 2 == 0 else -1)
        assert abs(b[0] - want) < 0.1 * math.radians(1.0), (math.degrees(b[0]), math.degrees(want))
        assert math.sqrt(Pbb[0, 0]) < 0.2 * math.radians(1.0)
    b, Pbb = nees_by_mode["consider"][1][0].calibration
    np.testing.assert_array_equal(b, 0.0)
    np.testing.assert_allclose(np.sqrt(np.diag(Pbb)), [math.radians(1.0), 0.01, 0.010], rtol=1e-12)


def test_height_column_matches_backprojection_through_the_camera_model():
    """C's height column (J_h) with b_h = assumed − true height, through CameraModel."""
    true, assumed = CameraModel(height_m=CAM.height_m - 0.01), CAM
    for a_deg in (0.0, 40.0, -70.0):
        a = math.radians(a_deg)
        n, t = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
        p = np.array([CAM.offset_m, 0.0]) + 1.2 * n
        pts = np.array([[*(p - 0.3 * t), 0.0], [*(p + 0.3 * t), 0.0]])
        fp = assumed.pixels_to_floor(true.project(pts))
        z0 = normalize_line(float(n @ p), a)
        z1 = line_from_floor_points(fp[0], fp[1])
        C = calibration_jacobians(z0, CAM.offset_m, 0.0, CAM.height_m)
        np.testing.assert_allclose([z1[0] - z0[0], wrap_scalar(z1[1] - z0[1])], C[:, 1] * 0.01, atol=0.002)   # to first order (exact: 3 % more at r = 1.2 m)


def test_off_mode_uses_the_white_floor_and_the_floor_is_C_prior_Ct():
    ekf = KarelEKF(KarelEKFConfig(calibration_states="off"), GRID, KAREL)
    assert ekf.calibration[0].shape == (0,) and ekf.Sigma.shape == (3, 3)
    z = (1.3, 0.4)
    C = calibration_jacobians(z, CAM.offset_m, CAM.lateral_m, CAM.height_m, 0.3, -0.2)
    sd = KarelEKFConfig().calibration_prior_std
    want = np.diag([0.002 ** 2, math.radians(0.1) ** 2]) + C @ np.diag(sd ** 2) @ C.T
    got = calibration_noise(z, CAM.offset_m, CAM.lateral_m, CAM.height_m, sd[0], sd[1], 0.002, math.radians(0.1),
                            0.3, -0.2, sd[2])
    np.testing.assert_allclose(got, want, rtol=1e-12)
    with pytest.raises(ConfigError):
        from_dict(KarelEKFConfig, {"calibration_states": "maybe"}, "t.toml:")


def test_gate_uses_the_full_innovation_covariance_with_the_bias_terms():
    """S = H_f P H_fᵀ + R with H_f = [H C]: at rest after a reset the white floor's S, then the cross terms."""
    ekf = KarelEKF(KarelEKFConfig(calibration_states="consider"), GRID, KAREL)
    ekf.reset(0, [2.3, 1.5, 0.0], np.diag([1e-4, 1e-4, 1e-4]))
    seen = []
    orig = ekf.map.associate

    def spy(z, pose, Sigma, R, cross=None):
        a = orig(z, pose, Sigma, R, cross)
        seen.append((np.array(z), a, ekf._P.copy()))
        return a
    ekf.map.associate = spy
    R = np.diag([1e-6, 1e-6])
    white = R + np.diag([0.002 ** 2, math.radians(0.1) ** 2])
    ekf.update_lines(1, [(0.7, 0.0)], R=R)
    first = len(seen)                    # (each frame's lines are associated once more before the updates)
    z, a, P = seen[-1]
    np.testing.assert_allclose(a.S, a.H @ P[:3, :3] @ a.H.T + R + ekf.calibration_floor(z), rtol=1e-12)
    ekf.update_lines(2, [(0.69, 0.0), normalize_line(1.0 - 1.5, math.pi / 2)], R=R)
    for z, a, P in seen[first:]:
        assert np.abs(P[:3, 3:]).max() > 0                       # the pose is now correlated with b
        Hf = np.hstack([a.H, ekf.calibration_columns(z)])
        np.testing.assert_allclose(a.S, Hf @ P @ Hf.T + white, rtol=1e-10)
        assert a.d2 == pytest.approx(a.nu @ np.linalg.solve(Hf @ P @ Hf.T + white, a.nu), rel=1e-9)
    assert ekf.counters["accepted"] == 3


EXTRA_PRIORS = dict(calib_yaw_std_deg=0.289, calib_roll_std_deg=0.289, calib_lateral_std_m=0.00577,
                    calib_principal_std_px=2.89, calib_focal_std_frac=0.0115)


@pytest.mark.parametrize("extra", [False, True], ids=["3-states", "9-states"])
@pytest.mark.parametrize("mode", ["consider", "estimate"])
@pytest.mark.parametrize("refuse", [False, True], ids=["every-frame", "new-viewpoint"])
def test_late_lines_bit_identical_to_in_order_with_calibration_states(mode, extra, refuse):
    rng = np.random.default_rng(5)
    view = dict(refuse_move_m=0.05, refuse_turn_deg=3.0, refuse_interval_s=5.0) if refuse else {}
    cfg = KarelEKFConfig(alpha_right=ALPHA, alpha_left=ALPHA, calibration_states=mode,
                         **(EXTRA_PRIORS if extra else {}), **view)
    odo, lm = ArcOdometry.from_model(KAREL), LineMap(GRID)
    r, b = KAREL.wheel_radius_right_m, KAREL.wheel_separation_m
    truth = np.array([2.4, 1.6, 0.2])
    stream = []
    for k in range(1, 201):
        v, w = 0.3, 0.35 + 0.4 * math.sin(0.4 * k * 0.02)
        mr, ml = (v + w * b / 2) / r * 0.02, (v - w * b / 2) / r * 0.02
        truth = odo.g(truth, mr * (1 + rng.normal(0, ALPHA)), ml * (1 + rng.normal(0, ALPHA)))
        stream.append((k * DT_NS, 0, (mr, ml)))
        if k % 3 == 0:
            zs = [normalize_line(*(np.array(z) + calibration_jacobians(z, CAM.offset_m, 0.0, CAM.height_m, v, w)
                                   @ PITCH_1SD + rng.multivariate_normal(np.zeros(2), VISION_R)))
                  for z in visible_lines(truth, lm)]
            stream.append((k * DT_NS - 7_000_000, 1, zs))   # between two wheel samples
    delay_ns = 6 * DT_NS + 1_000_000
    filters = []
    for key in (lambda s: (s[0], s[1]), lambda s: (s[0] + (delay_ns if s[1] else 0), s[1])):
        ekf = KarelEKF(cfg, GRID, KAREL, camera=CAM)
        ekf.reset(0, [2.4, 1.6, 0.2], np.diag([1e-4, 1e-4, 1e-4]))
        for stamp, kind, item in sorted(stream, key=key):
            if kind == 0:
                ekf.predict(stamp, *item)
            else:
                ekf.update_lines(stamp, item, R=np.broadcast_to(VISION_R, (len(item), 2, 2)))
        filters.append(ekf)
    inorder, late = filters
    assert late.counters["out_of_order"] > 20 and late.counters["replayed_events"] > 100
    assert late.counters["accepted"] == inorder.counters["accepted"] > 100
    assert late.counters["skipped_same_view"] == inorder.counters["skipped_same_view"]
    assert (inorder.counters["skipped_same_view"] > 20) == refuse
    np.testing.assert_array_equal(late.mu, inorder.mu)
    np.testing.assert_array_equal(late.Sigma, inorder.Sigma)
    for x, y in zip(late.calibration, inorder.calibration, strict=True):
        np.testing.assert_array_equal(x, y)
    if mode == "estimate":
        assert abs(late.calibration[0][0]) > 0.3 * PITCH_1SD[0]   # it did learn something


# ----------------------------------------------------------- rendered frames, real vision, known pitch error
def rendered_drive(mode: str, true_pitch_deg: float, seconds: float = 6.0, seed: int = 3):
    """Karel drives past grid lines; frames rendered by a camera pitched ``true_pitch_deg`` (assumed 0)."""
    rng = np.random.default_rng(seed)
    models = Models()
    cam = TrueCamera.like(models.camera, pitch_deg=true_pitch_deg)
    ekf = KarelEKF(KarelEKFConfig(alpha_right=0.03, alpha_left=0.03, calibration_states=mode), GRID, KAREL,
                   camera=models.camera)
    odo = ArcOdometry.from_model(KAREL)
    truth = np.array([2.35, 1.45, 0.35])
    ekf.reset(0, truth, np.diag([1e-4, 1e-4, math.radians(0.5) ** 2]))
    r, b = KAREL.wheel_radius_right_m, KAREL.wheel_separation_m
    errors = []
    for k in range(1, int(seconds / 0.02) + 1):
        t = k * 0.02
        v, w = 0.3, 0.5 * math.sin(1.3 * t)
        mr, ml = (v + w * b / 2) / r * 0.02, (v - w * b / 2) / r * 0.02
        tr, tl = mr * (1 + rng.normal(0, 0.01)), ml * (1 + rng.normal(0, 0.01))
        if k % 5 == 3:                                    # a frame 7 ms after the previous wheel sample
            at_frame = odo.g(truth, 0.35 * tr, 0.35 * tl)
            found = process_frame(render(at_frame, None, None, models, rng=k, camera=cam), models)
            z = np.array([ln.rho_alpha for ln in found.lines]).reshape(-1, 2)
            if len(z):
                ekf.update_lines(k * DT_NS - 13_000_000, z, R=np.array([ln.cov for ln in found.lines]))
        truth = odo.g(truth, tr, tl)
        ekf.predict(k * DT_NS, mr, ml)
        errors.append(float(np.hypot(*(ekf.mu[:2] - truth[:2]))))
    return ekf, np.array(errors)


def test_estimate_mode_recovers_a_known_pitch_error_from_rendered_frames():
    true_pitch = 0.8                                     # the camera looks 0.8° further down than assumed
    ekf, errors = rendered_drive("estimate", true_pitch)
    b, Pbb = ekf.calibration
    sigma0 = math.radians(ekf.config.calib_pitch_std_deg)
    want = math.radians(0.0 - true_pitch)                # b_θ = assumed − true pitch
    assert ekf.counters["accepted"] >= 40, ekf.status()
    assert abs(b[0] - want) < 0.25 * sigma0, (math.degrees(b[0]), math.degrees(want), ekf.status())
    assert math.sqrt(Pbb[0, 0]) < 0.5 * sigma0                        # and knows it learnt it
    assert abs(b[0] - want) < 3 * math.sqrt(Pbb[0, 0]) + math.radians(0.05)
    assert errors.max() < 0.05, errors.max()


# ------------------------------------------- every camera-error column against finite differences
_FIELDS = {"pitch": ("pitch_deg", True), "yaw": ("yaw_deg", True), "roll": ("roll_deg", True),
           "height": ("height_m", False), "lateral": ("lateral_m", False), "cx": ("cu_px", False),
           "cy": ("cv_px", False), "focal": ("focal_px", False)}


def _seen_line(assumed, true, p, t):
    """The floor line through p along t, imaged by ``true`` and back-projected by ``assumed``."""
    pts = np.array([[*(p - 0.3 * t), 0.0], [*(p + 0.3 * t), 0.0]])
    fp = assumed.pixels_to_floor(true.project(pts))
    return np.array(line_from_floor_points(fp[0], fp[1]))


@pytest.mark.parametrize("cam", [CameraModel(),
                                 CameraModel(pitch_deg=12.0, yaw_deg=3.0, roll_deg=2.0, lateral_m=0.03)],
                         ids=["nominal", "pitched-yawed-rolled"])
def test_camera_jacobians_match_central_differences_through_the_camera_model(cam):
    """C's columns (b = assumed − true) against perturbing the true camera, projecting a floor line with it
    and back-projecting with the assumed one: central differences, every column, several lines."""
    geom = CameraGeometry.from_camera(cam)
    names = tuple(_FIELDS)
    foot = np.array([cam.offset_m, cam.lateral_m])
    checked = 0
    for a_deg in (0.0, 40.0, -70.0, 90.0, -90.0, 60.0):
        for r in (0.6, 1.5):
            a = math.radians(a_deg)
            n, t = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
            p = foot + r * n
            p = p + t * (t[0] * 0.8 - t @ (p - foot))          # the line's point 0.8 m ahead along t
            z0 = normalize_line(float(n @ p), a)
            C = camera_jacobians(z0, geom, names)
            for j, name in enumerate(names):
                field, angle = _FIELDS[name]
                eps = 1e-3 if angle else (1e-4 if name in ("height", "lateral") else 0.05)

                def seen(b, field=field, angle=angle, p=p, t=t):    # the true camera's value = assumed − b
                    value = getattr(cam, field) - (math.degrees(b) if angle else b)
                    return _seen_line(cam, dataclasses.replace(cam, **{field: value}), p, t)
                zp, zm = seen(eps), seen(-eps)
                fd = np.array([zp[0] - zm[0], wrap_scalar(zp[1] - zm[1])]) / (2 * eps)
                assert np.all(np.isfinite(fd)), (name, a_deg, r)
                np.testing.assert_allclose(C[:, j], fd, rtol=1e-3, atol=1e-6 * max(1.0, np.abs(fd).max()),
                                           err_msg=f"{name} at α = {a_deg}°, r = {r} m")
                checked += 1
    assert checked == 6 * 2 * len(names)
    # the former pitch/height columns are the general ones at a level, unyawed camera
    if cam == CameraModel():
        z = (1.3, 0.4)
        np.testing.assert_allclose(camera_jacobians(z, geom, ("pitch", "height")),
                                   calibration_jacobians(z, cam.offset_m, cam.lateral_m, cam.height_m)[:, :2],
                                   rtol=1e-12)


def test_principal_point_is_not_a_yaw_for_lines_across_the_heading():
    """Why cx, cy are states of their own (docs/estimators.md §2): a cx error turns a line along the
    heading like a yaw of cx/f but leaves a line across it (α = 0) unturned; yaw turns every line."""
    geom = CameraGeometry.from_camera(CAM)
    f = CAM.focal_px
    along = camera_jacobians((0.5, math.pi / 2), geom, ("yaw", "cx", "cy", "pitch"))
    across = camera_jacobians((1.2, 0.0), geom, ("yaw", "cx", "cy", "pitch"))
    assert along[1, 1] * f == pytest.approx(along[1, 0], rel=1e-9)           # Δα = b_cx/f, as a yaw
    assert across[1, 0] == 1.0 and abs(across[1, 1]) < 1e-12                 # yaw turns it, cx does not
    # cy moves a line ahead like a pitch of −cy/f, without the pitch's h term: r²/h against (h² + r²)/h
    assert across[0, 2] * f == pytest.approx((1.2 - CAM.offset_m) ** 2 / CAM.height_m, rel=1e-9)
    assert across[0, 3] == pytest.approx(-((1.2 - CAM.offset_m) ** 2 + CAM.height_m ** 2) / CAM.height_m, rel=1e-9)


def test_further_camera_states_are_added_only_with_a_prior_and_reported():
    cfg = KarelEKFConfig(calib_yaw_std_deg=0.289, calib_roll_std_deg=0.289, calib_lateral_std_m=0.00577,
                         calib_principal_std_px=2.89)
    ekf = KarelEKF(cfg, GRID, KAREL, camera=CAM)
    assert ekf.calibration_names == ("pitch", "height", "stamp", "yaw", "roll", "lateral", "cx", "cy")
    b, Pbb = ekf.calibration
    np.testing.assert_allclose(np.sqrt(np.diag(Pbb))[3:], [math.radians(0.289)] * 2 + [0.00577, 2.89, 2.89])
    st = ekf.status()
    assert st["calib_std_yaw_deg"] == pytest.approx(0.289) and st["calib_std_cx_px"] == pytest.approx(2.89)
    assert KarelEKF(KarelEKFConfig(), GRID, KAREL).calibration_names == ("pitch", "height", "stamp")
    # "off": the white floor holds every column
    off = KarelEKF(dataclasses.replace(cfg, calibration_states="off"), GRID, KAREL, camera=CAM)
    C = ekf.calibration_columns((1.1, 0.3))
    np.testing.assert_allclose(off.calibration_floor((1.1, 0.3)),
                               np.diag([0.002 ** 2, math.radians(0.1) ** 2]) + C @ Pbb @ C.T, rtol=1e-12)
