"""The §6 marker model, its Jacobians, pose conversions and the geometric inversion."""

import math

import numpy as np
import pytest

from services.humanoid_kf.config import HumanoidKFConfig
from services.humanoid_kf.geometric import GeometricHumanoid, as_features, invert
from services.humanoid_kf.model import (
    MarkerMeasurement,
    relative_jacobians,
    relative_pose,
    relative_with_cov,
    world_jacobians,
    world_pose,
    world_with_cov,
)
from shared.config import from_dict
from shared.errors import ConfigError
from shared.geometry import wrap
from shared.models import CameraModel, MarkerModel

CAM = CameraModel()
MM = MarkerMeasurement(CAM, MarkerModel())
MM_OFF = MarkerMeasurement(CAM, MarkerModel(back_offset_m=0.03))


def random_configs(n, seed=0):
    """(humanoid, karel) world poses in the planner's range: 0.2–0.6 m, bearing and ψ within ±45°."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        karel = np.array([rng.uniform(0, 7), rng.uniform(0, 7), rng.uniform(-math.pi, math.pi)])
        dist, bearing, psi = rng.uniform(0.2, 0.6), rng.uniform(-0.7, 0.7), rng.uniform(-0.78, 0.78)
        d, e = dist * math.cos(bearing), -dist * math.sin(bearing)
        out.append((world_pose([d, e, psi], karel, CAM.offset_m), karel))
    return out


def num_jac(f, x, eps=1e-7):
    x = np.asarray(x, float)
    return np.column_stack([(f(x + dx) - f(x - dx)) / (2 * eps) for dx in np.eye(len(x)) * eps])


@pytest.mark.parametrize("mm", [MM, MM_OFF], ids=["plane-through-centre", "offset-3cm"])
def test_H_and_J_R_against_finite_differences(mm):
    for human, karel in random_configs(200):
        _, H, J_R = mm.predict(human, karel)
        np.testing.assert_allclose(H, num_jac(lambda h, k=karel: mm.predict(h, k)[0], human), rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(J_R, num_jac(lambda k, h=human: mm.predict(h, k)[0], karel), rtol=1e-6, atol=1e-6)


def test_H_has_the_thesis_zero_pattern_and_closed_form():
    f, Dv, a = CAM.focal_px, 0.12, 0.04
    for human, karel in random_configs(20, seed=1):
        d, _, psi = relative_pose(human, karel, CAM.offset_m)
        c, s = math.cos(karel[2]), math.sin(karel[2])
        _, H, _ = MM.predict(human, karel)
        expected = [[-f * Dv * c / d ** 2, -f * Dv * s / d ** 2, 0.0],
                    [s / Dv, -c / Dv, 0.0],
                    [-a * math.sin(psi) * c / (2 * d ** 2), -a * math.sin(psi) * s / (2 * d ** 2),
                     a * math.cos(psi) / (2 * d)]]
        np.testing.assert_allclose(H, expected, rtol=1e-12, atol=1e-15)
        assert H[0, 2] == 0.0 and H[1, 2] == 0.0


def test_measurement_model_is_the_thesis_formulas():
    d, e, psi = 0.4, 0.05, 0.3
    f, Dv, a = CAM.focal_px, 0.12, 0.04
    h, u, l1, l2 = MM.features([d, e, psi])
    assert h == pytest.approx(f * Dv / d)
    assert u / h == pytest.approx(e / Dv)
    assert l1 == pytest.approx(f * a * (d * math.cos(psi) - e * math.sin(psi)) / (d * (d - a * math.sin(psi))))
    assert l2 == pytest.approx(f * a * (d * math.cos(psi) - e * math.sin(psi)) / (d * (d + a * math.sin(psi))))
    np.testing.assert_allclose(MM.z_from_features((h, u, l1, l2)), MM.z_rel([d, e, psi]), rtol=1e-12)
    assert MM.z_rel([d, e, psi])[2] == pytest.approx((d + a * math.sin(psi)) / (2 * d))


@pytest.mark.parametrize("mm,offset", [(MM, 0.0), (MM_OFF, 0.03)])
def test_image_points_agree_with_the_camera_projection(mm, offset):
    """The five points equal CameraModel.project of the 3-D rhombus (frames of shared.models)."""
    marker = MarkerModel(back_offset_m=offset)
    for human, karel in random_configs(30, seed=2):
        d, e, psi = relative_pose(human, karel, CAM.offset_m)
        fwd, right = np.array([math.cos(psi), math.sin(psi), 0]), np.array([math.sin(psi), -math.cos(psi), 0])
        centre = np.array([d + CAM.offset_m, -e, marker.centre_height_m]) - offset * fwd   # in Karel's frame
        a, hv = marker.diag_h_m / 2, marker.diag_v_m / 2
        pts3 = {"top": centre + [0, 0, hv], "bottom": centre - [0, 0, hv], "centre": centre,
                "left": centre - a * right, "right": centre + a * right}
        model = mm.image_points([d, e, psi])
        for name, p in pts3.items():
            uv = CAM.project(p[None])[0] - [CAM.cu_px, CAM.cv_px]
            np.testing.assert_allclose(model[name], uv, atol=1e-9, err_msg=name)


def test_feature_noise_matches_monte_carlo():
    rel = [0.45, -0.08, 0.4]
    pts = MM.image_points(rel)
    rng = np.random.default_rng(4)
    sigma = 1.5
    zs = []
    for _ in range(20000):
        noisy = {k: (u + rng.normal(0, sigma), v + rng.normal(0, sigma)) for k, (u, v) in pts.items()}
        zs.append(MM.z_from_features(MM.features_from_points(noisy)))
    emp = np.cov(np.array(zs).T)
    R = MM.feature_noise(MM.features_from_points(pts), sigma)
    np.testing.assert_allclose(np.sqrt(np.diag(emp)), np.sqrt(np.diag(R)), rtol=0.05)

    def corr(C):
        return C[0, 1] / math.sqrt(C[0, 0] * C[1, 1])
    assert corr(emp) == pytest.approx(corr(R), abs=0.05)


def test_relative_world_roundtrip_and_jacobians():
    for human, karel in random_configs(50, seed=5):
        rel = relative_pose(human, karel, CAM.offset_m)
        back = world_pose(rel, karel, CAM.offset_m)
        np.testing.assert_allclose(back[:2], human[:2], atol=1e-12)
        assert wrap(back[2] - human[2]) == pytest.approx(0, abs=1e-12)
        A_H, A_R = relative_jacobians(human, karel, CAM.offset_m)
        B_rel, B_R = world_jacobians(rel, karel, CAM.offset_m)
        np.testing.assert_allclose(A_H, num_jac(lambda h, k=karel: relative_pose(h, k, CAM.offset_m), human), atol=1e-6)
        np.testing.assert_allclose(A_R, num_jac(lambda k, h=human: relative_pose(h, k, CAM.offset_m), karel), atol=1e-6)
        np.testing.assert_allclose(B_rel, num_jac(lambda r, k=karel: world_pose(r, k, CAM.offset_m), rel), atol=1e-6)
        np.testing.assert_allclose(B_R, num_jac(lambda k, r=rel: world_pose(r, k, CAM.offset_m), karel), atol=1e-6)


def test_world_covariance_includes_karel_and_matches_monte_carlo():
    human, karel = random_configs(1, seed=6)[0]
    rel = relative_pose(human, karel, CAM.offset_m)
    S_rel = np.diag([0.01, 0.005, 0.05]) ** 2
    S_R = np.diag([0.03, 0.02, math.radians(3)]) ** 2
    mu, S = world_with_cov(rel, S_rel, karel, S_R, CAM.offset_m)
    _, S_no = world_with_cov(rel, S_rel, karel, None, CAM.offset_m)
    assert np.all(np.linalg.eigvalsh(S - S_no) > 0)
    rng = np.random.default_rng(7)
    samples = [world_pose(rng.multivariate_normal(rel, S_rel), rng.multivariate_normal(karel, S_R), CAM.offset_m)
               for _ in range(8000)]
    dev = np.array(samples) - mu
    dev[:, 2] = wrap(dev[:, 2])
    np.testing.assert_allclose(np.sqrt(np.diag(np.cov(dev.T))), np.sqrt(np.diag(S)), rtol=0.05)
    r2, S2 = relative_with_cov(mu, S_no, karel, None, CAM.offset_m)
    np.testing.assert_allclose(r2, rel, atol=1e-12)
    np.testing.assert_allclose(S2, S_rel, atol=1e-15)


@pytest.mark.parametrize("mm", [MM, MM_OFF])
def test_geometric_inversion_is_exact_without_noise(mm):
    for human, karel in random_configs(100, seed=8):
        rel = relative_pose(human, karel, CAM.offset_m)
        np.testing.assert_allclose(invert(mm.features(rel), mm), rel, atol=1e-9)
    geo = GeometricHumanoid(HumanoidKFConfig(), CAM, MarkerModel())
    human, karel = random_configs(1, seed=9)[0]
    assert geo.update(1, MM.features(relative_pose(human, karel, CAM.offset_m)), karel, np.eye(3) * 1e-4)
    np.testing.assert_allclose(geo.mu, human, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(geo.Sigma) > 0)


def test_inversion_clips_impossible_ratio():
    h, u, l1, l2 = MM.features([0.4, 0.0, 0.5])
    rel = invert((h, u, l1 + 30.0, l2), MM)          # asks for sin ψ > 1
    assert rel[2] == pytest.approx(math.pi / 2)


def test_config_from_dict_and_validation():
    cfg = from_dict(HumanoidKFConfig, {"pixel_std_px": 2, "noise_mode": "direct", "reacquire_after_n": 3}, "x:")
    assert cfg.pixel_std_px == 2.0 and cfg.noise_mode == "direct"
    for bad in ({"noise_mode": "magic"}, {"gate_prob": 0.0}, {"tau_v_mps": -1.0}, {"reacquire_after_n": 0},
                {"lost_timeout_s": 0.0}):
        with pytest.raises(ConfigError):
            from_dict(HumanoidKFConfig, bad, "x:")
    with pytest.raises(ConfigError):
        from_dict(HumanoidKFConfig, {"reacquire_after_n": 2.5}, "x:")


def test_features_agree_with_the_vision_side_model():
    """services/vision/features.py implements the same §6 model for the image side."""
    vision = pytest.importorskip("services.vision.features")
    marker = MarkerModel(back_offset_m=0.03)
    mm = MarkerMeasurement(CAM, marker)
    for human, karel in random_configs(30, seed=10):
        rel = relative_pose(human, karel, CAM.offset_m)
        theirs = vision.features_from_relative(*rel, CAM, marker)
        np.testing.assert_allclose(mm.features(rel), [theirs.h_I, theirs.u_I, theirs.l1, theirs.l2], rtol=1e-12)
        np.testing.assert_allclose(invert(as_features(theirs), mm), rel, atol=1e-9)
