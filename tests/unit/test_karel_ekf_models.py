"""Karel's odometry and floor-line models against finite differences (docs/thesis.md §3, §4.1)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.karel_ekf.lines import LineMap, innovation, normalize_line, predict_line
from services.karel_ekf.odometry import ArcOdometry, dsinc, sinc
from shared.geometry import wrap
from shared.models import FloorGrid, KarelModel

ODO = ArcOdometry.from_model(KarelModel(wheel_radius_right_m=0.051, wheel_radius_left_m=0.049),
                             alpha_r=0.05, alpha_l=0.07)


def num_jac(f, x, eps):
    x = np.asarray(x, float)
    cols = []
    for i in range(len(x)):
        dx = np.zeros_like(x)
        dx[i] = eps
        d = np.asarray(f(x + dx)) - np.asarray(f(x - dx))
        if len(d) == 3:
            d[2] = wrap(d[2])
        cols.append(d / (2 * eps))
    return np.column_stack(cols)


def test_sinc_and_derivative_series_match_closed_form():
    for u in [1e-12, 1e-9, 1e-5, 1e-3, 9.99e-3, 1.0001e-2, 0.1, 1.0, 3.0]:
        for v in (u, -u):
            assert sinc(v) == pytest.approx(math.sin(v) / v, rel=1e-14, abs=1e-15)
            h = 1e-6 * max(1.0, abs(v))
            assert dsinc(v) == pytest.approx((sinc(v + h) - sinc(v - h)) / (2 * h), rel=1e-6, abs=1e-10)
    assert sinc(0.0) == 1.0 and dsinc(0.0) == 0.0


def test_arc_model_matches_branch_form_and_straight_limit():
    mu = np.array([1.0, 2.0, 0.7])
    for dr, dl in [(0.3, 0.1), (-0.2, 0.5), (1.0, -1.0), (0.4, 0.4)]:
        dL, dth = ODO.body(dr, dl)
        out = ODO.g(mu, dr, dl)
        if abs(dth) > 1e-9:
            ref = [mu[0] + dL / dth * (math.sin(mu[2] + dth) - math.sin(mu[2])),
                   mu[1] - dL / dth * (math.cos(mu[2] + dth) - math.cos(mu[2])), mu[2] + dth]
        else:
            ref = [mu[0] + dL * math.cos(mu[2]), mu[1] + dL * math.sin(mu[2]), mu[2]]
        np.testing.assert_allclose(out[:2], ref[:2], atol=1e-12)
        assert wrap(out[2] - ref[2]) == pytest.approx(0.0, abs=1e-12)


def straight_increments(dth_body):
    """Wheel increments producing a body rotation of exactly dth_body (plus 0.2 rad forward)."""
    r_r, r_l, b = ODO.r_r, ODO.r_l, ODO.b
    dr = 0.2 + 0.5 * dth_body * b / r_r
    dl = (0.2 * r_r - 0.5 * dth_body * b) / r_l
    return dr, dl


@pytest.mark.parametrize("dth", [0.0, 1e-12, 1e-9, -1e-9, 1e-5, -1e-5, 1e-2, 0.3, -1.2, 2.5])
def test_G_and_V_against_central_differences(dth):
    dr, dl = straight_increments(dth)
    assert ODO.body(dr, dl)[1] == pytest.approx(dth, abs=1e-15)
    for th in (0.0, 0.8, -2.9, math.pi - 1e-3):
        mu = np.array([0.3, -1.2, th])
        G, V = ODO.jacobians(mu, dr, dl)
        Gn = num_jac(lambda m: ODO.g(m, dr, dl), mu, 1e-6)
        Vn = num_jac(lambda u, mu=mu: ODO.g(mu, u[0], u[1]), [dr, dl], 1e-6)
        np.testing.assert_allclose(G, Gn, atol=1e-8)
        np.testing.assert_allclose(V, Vn, atol=1e-8)


def test_straight_line_jacobians_equal_thesis_G_star_V_star():
    th = 0.9
    mu = np.array([0.0, 0.0, th])
    G, V = ODO.jacobians(mu, 0.4, 0.4 * ODO.r_r / ODO.r_l)      # Δθ = 0 exactly
    dL = 0.5 * (0.4 * ODO.r_r * 2)
    r_d, r_e, b = ODO.r_r, ODO.r_l, ODO.b
    G_star = [[1, 0, -dL * math.sin(th)], [0, 1, dL * math.cos(th)], [0, 0, 1]]
    V_star_body = np.array([[math.cos(th) * r_d / 2, math.cos(th) * r_e / 2],
                            [math.sin(th) * r_d / 2, math.sin(th) * r_e / 2], [r_d / b, -r_e / b]])
    np.testing.assert_allclose(G, G_star, atol=1e-15)
    # at Δθ = 0 the arc bends the path: ∂x/∂Δθ = −ΔL/2·sin θ adds to the thesis's V*
    bend = np.outer([-0.5 * dL * math.sin(th), 0.5 * dL * math.cos(th), 0], [r_d / b, -r_e / b])
    np.testing.assert_allclose(V, V_star_body + bend, atol=1e-15)


@settings(max_examples=150, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-math.pi, math.pi))
def test_G_V_random_increments(dr, dl, th):
    mu = np.array([2.0, 1.0, th])
    G, V = ODO.jacobians(mu, dr, dl)
    np.testing.assert_allclose(G, num_jac(lambda m: ODO.g(m, dr, dl), mu, 1e-6), atol=1e-7)
    np.testing.assert_allclose(V, num_jac(lambda u: ODO.g(mu, u[0], u[1]), [dr, dl], 1e-6), atol=1e-7)


def test_noise_is_proportional_with_floor():
    odo = ArcOdometry(0.05, 0.05, 0.3, alpha_r=0.1, alpha_l=0.2, floor_rad=1e-3)
    np.testing.assert_allclose(odo.noise(0.5, -1.0), np.diag([0.05 ** 2 + 1e-6, 0.2 ** 2 + 1e-6]))
    M0 = odo.noise(0.0, 0.0)
    assert np.all(np.diag(M0) == 1e-6)
    _, S = odo.propagate(np.zeros(3), np.zeros((3, 3)), 0.0, 0.0)
    # at rest V spans only (x, θ): the floor makes those directions positive
    assert S[0, 0] > 0 and S[2, 2] > 0
    np.testing.assert_allclose(odo.noise(0.5, -1.0, scale=10.0), 10 * odo.noise(0.5, -1.0))


# ----------------------------------------------------------------- lines
def test_normalize_line():
    assert normalize_line(0.5, 0.2) == pytest.approx((0.5, 0.2))
    rho, a = normalize_line(-0.5, 0.2)
    assert rho == pytest.approx(0.5) and a == pytest.approx(0.2 - math.pi)


def test_line_prediction_geometry():
    # Karel at (2.3, 1.0) heading +y; the line x = 3 lies 0.7 m to its right
    z, _ = predict_line([2.3, 1.0, math.pi / 2], 0.0, 3.0)
    # in K (x forward = +y_W, y left = −x_W): the line is y_K = −0.7 -> normal (0, −1), ρ = 0.7
    assert z[0] == pytest.approx(0.7)
    assert wrap(z[1] + math.pi / 2) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("rho_raw", [0.8, -0.8, 1e-3, -1e-3])   # both signs, and either side of the flip
@pytest.mark.parametrize("beta", [0.0, math.pi / 2, 2.0, -2.8])
def test_line_H_against_central_differences(rho_raw, beta):
    pose = np.array([2.2, 1.3, 0.4])
    c = pose[0] * math.cos(beta) + pose[1] * math.sin(beta) + rho_raw
    z, H = predict_line(pose, beta, c)
    assert z[0] == pytest.approx(abs(rho_raw))
    eps = 1e-7
    Hn = np.column_stack([
        [(predict_line(pose + d, beta, c)[0][0] - predict_line(pose - d, beta, c)[0][0]) / (2 * eps),
         wrap(predict_line(pose + d, beta, c)[0][1] - predict_line(pose - d, beta, c)[0][1]) / (2 * eps)]
        for d in np.eye(3) * eps])
    np.testing.assert_allclose(H, Hn, atol=1e-6)
    assert H[0, 0] == pytest.approx(-math.copysign(1, rho_raw) * math.cos(beta))
    # innovation Jacobian equals H in the representation the (normalized) measurement picks
    nu, Hi = innovation(z, pose, beta, c)
    np.testing.assert_allclose(nu, 0.0, atol=1e-12)
    np.testing.assert_allclose(Hi, H)


def test_innovation_continuous_across_flip():
    """Standing on a line: measurement ρ = 0.01 on one side, prediction 0.01 on the other."""
    pose = np.array([3.01, 1.0, 0.0])          # ρ_raw = −0.01 for x = 3
    z = normalize_line(0.01, 0.0)              # detector says the line is 1 cm ahead
    nu, H = innovation(z, pose, 0.0, 3.0)
    np.testing.assert_allclose(nu, [0.02, 0.0], atol=1e-12)
    np.testing.assert_allclose(H[0], [-1.0, 0.0, 0.0])


def test_association_picks_nearest_and_vectorized_matches_scalar():
    lm = LineMap(FloorGrid())
    rng = np.random.default_rng(3)
    Sigma = np.diag([0.01, 0.02, 0.003])
    R = np.diag([0.03 ** 2, 0.03 ** 2])
    for _ in range(50):
        pose = np.array([rng.uniform(0.5, 9.5), rng.uniform(0.5, 6.5), rng.uniform(-math.pi, math.pi)])
        j = rng.integers(len(lm))
        ztrue, _ = predict_line(pose, lm.beta[j], lm.c[j])
        z = normalize_line(ztrue[0] + rng.normal(0, 0.02), ztrue[1] + rng.normal(0, 0.01))
        a = lm.associate(z, pose, Sigma, R)
        assert a.index == j
        nu, H = innovation(z, pose, lm.beta[j], lm.c[j])
        S = H @ Sigma @ H.T + R
        np.testing.assert_allclose(a.S, S, atol=1e-15)
        assert a.d2 == pytest.approx(nu @ np.linalg.solve(S, nu))
