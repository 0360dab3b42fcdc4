"""The camera's calibration error in the humanoid filter: J_c against a perturbed camera, and the
relative NEES of a standing humanoid seen through a miscalibrated camera (docs/estimators.md §7)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from services.camera.scene import marker_points_world
from services.humanoid_kf.config import HumanoidKFConfig
from services.humanoid_kf.kf import HumanoidKF
from services.humanoid_kf.model import (
    MarkerMeasurement,
    calibration_cov_rel,
    calibration_covariance,
    invert,
    relative_pose,
    world_pose,
)
from shared.geometry import compose, wrap_scalar
from shared.models import CameraModel, MarkerModel
from shared.stats import chi2_ppf

CAM = CameraModel()
FRAME_NS = 66_666_667          # 15 Hz
CALIB = dict(calib_focal_halfwidth_frac=0.02, calib_principal_halfwidth_px=5.0, calib_yaw_halfwidth_deg=0.5,
             calib_lateral_halfwidth_m=0.01, calib_distortion_residual_px=0.3)


def true_features(true_cam, rel, marker, rng=None, pixel_std=0.0):
    """(h_I, u_I, l1, l2) of the 3-D rhombus projected by ``true_cam``, u_I from the *assumed* c_u."""
    pts = marker_points_world(world_pose(rel, np.zeros(3), CAM.offset_m), marker)
    uv = true_cam.project(pts)                     # top, bottom, left, right, centre (Karel at the origin)
    if rng is not None:
        uv = uv + rng.normal(0.0, pixel_std, uv.shape)
    top, bot, left, right, cen = uv
    return np.array([bot[1] - top[1], cen[0] - CAM.cu_px, cen[0] - left[0], right[0] - cen[0]])


@pytest.mark.parametrize("back_offset", [0.0, 0.05])
@pytest.mark.parametrize("rel", [(0.3, 0.0, 0.0), (0.45, 0.05, 0.3), (0.6, -0.08, -0.5)])
def test_calibration_jacobian_against_perturbed_camera(rel, back_offset):
    """J_c columns = finite differences of the inversion of features a perturbed CameraModel produces
    (focal, c_u, yaw, lateral) or of features shifted by ε (u_I, h_I)."""
    marker = MarkerModel(back_offset_m=back_offset)
    mm = MarkerMeasurement(CAM, marker)
    rel = np.array(rel)
    J = mm.calibration_jacobian(rel)
    eps = 1e-5
    for j, (attr, scale) in enumerate([("focal_px", CAM.focal_px), ("cu_px", 1.0), ("yaw_deg", 180.0 / math.pi),
                                       ("lateral_m", 1.0)]):
        def inv(sign, attr=attr, scale=scale):
            cam = replace(CAM, **{attr: getattr(CAM, attr) + sign * eps * scale})
            return invert(true_features(cam, rel, marker), mm)
        np.testing.assert_allclose((inv(1) - inv(-1)) / (2 * eps), J[:, j], atol=1e-6, err_msg=attr)
    feat = true_features(CAM, rel, marker)
    for j, k in ((4, 1), (5, 0)):                  # ε_u on u_I, ε_h on h_I
        dp, dm = feat.copy(), feat.copy()
        dp[k] += eps
        dm[k] -= eps
        np.testing.assert_allclose((invert(dp, mm) - invert(dm, mm)) / (2 * eps), J[:, j], atol=1e-6)
    # pitch, roll, height and c_v: no first-order effect with the marker centre at the camera's height
    base = invert(feat, mm)
    for attr, step in (("pitch_deg", 0.01), ("roll_deg", 0.01), ("height_m", 1e-4), ("cv_px", 0.01)):
        moved = invert(true_features(replace(CAM, **{attr: getattr(CAM, attr) + step}), rel, marker), mm)
        assert np.abs(moved - base).max() < 1e-6, attr


def test_calibration_covariance_priors():
    S = calibration_covariance(HumanoidKFConfig(**CALIB))
    r3 = math.sqrt(3.0)
    np.testing.assert_allclose(np.sqrt(np.diag(S)),
                               [0.02 / r3, 5.0 / r3, math.radians(0.5) / r3, 0.01 / r3, 0.3, 0.3 * math.sqrt(2)])
    assert not np.any(calibration_covariance(HumanoidKFConfig()))          # default: exact camera
    # at 0.45 m ahead: σ_d ≈ 5–6 mm (focal), σ_e ≈ 9 mm (c_u, lateral, yaw)
    s = np.sqrt(np.diag(calibration_cov_rel((0.45, 0.0, 0.0), MarkerMeasurement(CAM), S)))
    assert 0.004 < s[0] < 0.007 and 0.007 < s[1] < 0.011


def nees(err, S):
    err = np.array(err, float)
    err[2] = wrap_scalar(err[2])
    return float(err @ np.linalg.solve(S, err))


def standing_run(true_cam, config, seed=0, n=150):
    """A standing humanoid 0.45 m ahead of a still Karel, n + 1 detections through ``true_cam``
    (σ 1 px per point); relative NEES and error at the end."""
    rng = np.random.default_rng(seed)
    karel = np.array([2.0, 1.5, 0.4])
    human = compose(karel, (0.45 + CAM.offset_m, 0.03, 0.2))
    rel_true = relative_pose(human, karel, CAM.offset_m)
    kf = HumanoidKF(config, CAM, MarkerModel())
    kf.predict(0, 0.0, 0.0)
    for k in range(n + 1):
        kf.update(k * FRAME_NS, true_features(true_cam, rel_true, MarkerModel(), rng, 1.0), karel)
    assert kf.counters["accepted"] >= 0.95 * n
    rel, S = kf.relative()
    return nees(rel - rel_true, S), rel - rel_true


@pytest.mark.parametrize("true_cam", [replace(CAM, cu_px=CAM.cu_px + 5.0),
                                      replace(CAM, focal_px=CAM.focal_px * 1.02),
                                      replace(CAM, cu_px=CAM.cu_px - 5.0, focal_px=CAM.focal_px * 0.98)],
                         ids=["cx+5px", "focal+2%", "both"])
def test_miscalibrated_camera_relative_nees(true_cam):
    """150 detections cannot average a calibration bias away: with the feature noise alone the
    relative NEES is far outside χ²₃ [0.216, 9.35]; with J_c Σ_c J_cᵀ at the output it is inside
    (one bias draw = one independent sample, here at the edge of the tolerance)."""
    lo, hi = chi2_ppf(0.025, 3), chi2_ppf(0.975, 3)
    for seed in range(3):
        without, err = standing_run(true_cam, HumanoidKFConfig(), seed)
        with_cal, err2 = standing_run(true_cam, HumanoidKFConfig(**CALIB), seed)
        np.testing.assert_allclose(err, err2)          # the estimate itself is unchanged
        assert without > 5 * hi, without
        assert lo < with_cal < hi, with_cal


def test_world_covariance_includes_calibration():
    kf = HumanoidKF(HumanoidKFConfig(**CALIB), CAM, MarkerModel())
    rel = np.array([0.45, 0.02, 0.1])
    kf.update(0, true_features(CAM, rel, MarkerModel()), (1.0, 2.0, 0.3))
    base = HumanoidKF(HumanoidKFConfig(), CAM, MarkerModel())
    base.update(0, true_features(CAM, rel, MarkerModel()), (1.0, 2.0, 0.3))
    np.testing.assert_allclose(kf.relative()[1] - base.relative()[1], kf.calibration_cov(), atol=1e-15)
    _, S_w = kf.world()
    _, S_w0 = base.world()
    assert np.all(np.linalg.eigvalsh(S_w - S_w0) > -1e-15) and np.trace(S_w - S_w0) > 1e-5
