"""The detectors' batched helpers agree with their one-at-a-time forms; the profile centre on a drawn stripe."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.vision.line_profiles import line_covariances, predicted_width, profile_centres
from services.vision.lines import line_from_floor_points, lines_from_floor_points
from services.vision.subpixel import fit_line, fit_lines, intersect, rising_crossing, sample, sample_remap
from shared.geometry import wrap_scalar
from shared.models import CameraModel

CAM = CameraModel()


def point_sets(rng, k):
    """k noisy straight point sets, some with an outlier or a NaN point."""
    sets = []
    for _ in range(k):
        n = int(rng.integers(1, 50))
        t = rng.uniform(-60, 60, n)
        pts = np.column_stack([t, rng.uniform(-3, 3) * t + rng.normal(0, rng.uniform(0.01, 2.0), n)])
        pts += rng.uniform(0, 600, 2)
        if rng.random() < 0.4:
            pts[rng.integers(0, n)] += rng.normal(0, 25, 2)
        if rng.random() < 0.3:
            pts[rng.integers(0, n)] = np.nan
        sets.append(pts)
    return sets


@pytest.mark.parametrize("reject_sigma, min_tol, min_points", [(3.0, 0.15, 3), (3.0, 0.5, 3), (10.0, 50.0, 2)])
def test_fit_lines_is_fit_line_per_set(reject_sigma, min_tol, min_points):
    rng = np.random.default_rng(1)
    for _ in range(100):
        sets = point_sets(rng, int(rng.integers(1, 12)))
        labels = np.repeat(np.arange(len(sets)), [len(s) for s in sets])
        c, d, rms, ok, mask = fit_lines(np.concatenate(sets), labels, len(sets), reject_sigma, min_tol, min_points)
        for k, pts in enumerate(sets):
            one = fit_line(pts, reject_sigma, min_tol, min_points)
            assert ok[k] == (one is not None)
            if one is None:
                continue
            sign = 1.0 if one[1] @ d[k] > 0 else -1.0
            np.testing.assert_allclose(c[k], one[0], atol=1e-9)
            np.testing.assert_allclose(sign * d[k], one[1], atol=1e-9)
            assert rms[k] == pytest.approx(one[2], abs=1e-9)
            assert np.array_equal(mask[labels == k], one[3])


def test_lines_from_floor_points_is_line_from_floor_points():
    rng = np.random.default_rng(2)
    p, q = rng.uniform(-3, 3, (200, 2)), rng.uniform(-3, 3, (200, 2))
    q[:5] = p[:5]                       # coincident: not a line
    p[5:8, 0] = np.nan                  # above the horizon
    rho, alpha, valid = lines_from_floor_points(p, q)
    assert not valid[:8].any() and valid[8:].all()
    for i in range(8, 200):
        r1, a1 = line_from_floor_points(p[i], q[i])
        assert rho[i] == pytest.approx(r1, abs=1e-12) and abs(wrap_scalar(alpha[i] - a1)) < 1e-12


def reference_covariance(a, b, line, sigma_px, n):
    """The covariance of one line, step by step (shift by 0.5 px, rotate by 0.5 px at the ends)."""
    length = float(np.hypot(*(b - a)))
    normal = np.array([-(b - a)[1], (b - a)[0]]) / length
    sig = np.array([sigma_px / math.sqrt(n), sigma_px * math.sqrt(12.0 / n) / length])
    jac = np.empty((2, 2))
    for k, (da, db, h) in enumerate(((normal, normal, 0.5), (-0.5 * length * normal, 0.5 * length * normal,
                                                              0.5 / length))):
        fl = CAM.pixels_to_floor(np.array([a + h * da, b + h * db]))
        r2, a2 = line_from_floor_points(fl[0], fl[1])
        if abs(wrap_scalar(a2 - line[1])) > math.pi / 2:
            r2, a2 = -r2, a2 + math.pi
        jac[:, k] = [(r2 - line[0]) / h, wrap_scalar(a2 - line[1]) / h]
    return jac @ np.diag(sig ** 2) @ jac.T


def test_line_covariances_match_the_step_by_step_propagation():
    rng = np.random.default_rng(3)
    a = np.column_stack([rng.uniform(20, 620, 30), rng.uniform(250, 470, 30)])
    b = np.column_stack([rng.uniform(20, 620, 30), rng.uniform(250, 470, 30)])
    fl = CAM.pixels_to_floor(np.concatenate([a, b]))
    rho, alpha, _ = lines_from_floor_points(fl[:30], fl[30:])
    sigma, n = rng.uniform(0.1, 0.4, 30), rng.integers(10, 150, 30)
    cov, ok = line_covariances(CAM, a, b, rho, alpha, sigma, n, lines_from_floor_points)
    assert ok.all()
    for i in range(30):
        ref = reference_covariance(a[i], b[i], (rho[i], alpha[i]), sigma[i], int(n[i]))
        np.testing.assert_allclose(cov[i], ref, rtol=1e-9, atol=1e-18)
    # an end point pushed above the horizon: no covariance
    _, ok = line_covariances(CAM, np.array([[300.0, 240.05]]), np.array([[340.0, 400.0]]), rho[:1], alpha[:1],
                             sigma[:1], n[:1], lines_from_floor_points)
    assert not ok[0]


def test_sample_is_bilinear_and_float32():
    img = (np.arange(40 * 30).reshape(30, 40) % 251).astype(np.uint8)
    u, v = np.array([3.25, 10.5, 0.0, 38.99]), np.array([4.75, 2.0, 0.0, 28.5])
    out = sample(img, u, v)
    assert out.dtype == np.float32
    for k in range(4):
        u0, v0 = int(u[k]), int(v[k])
        fu, fv = u[k] - u0, v[k] - v0
        p = img[v0:v0 + 2, u0:u0 + 2].astype(float)
        ref = (p[0, 0] * (1 - fu) + p[0, 1] * fu) * (1 - fv) + (p[1, 0] * (1 - fu) + p[1, 1] * fu) * fv
        assert out[k] == pytest.approx(ref, abs=1e-3)


def test_sample_remap_gives_the_exact_bilinear_values():
    v, u = np.mgrid[0:120, 0:160]
    img = np.clip(128 + 100 * np.sin(u / 7.0) * np.cos(v / 5.0), 0, 255).astype(np.uint8)
    rng = np.random.default_rng(4)
    pu, pv = rng.uniform(-3, 162, (50, 20)), rng.uniform(-3, 122, (50, 20))    # some off the image
    exact, fast = sample(img, pu, pv), sample_remap(img, pu, pv)
    assert fast.dtype == np.float32 and fast.shape == exact.shape
    inside = (pu >= 0) & (pu <= 158.999) & (pv >= 0) & (pv <= 118.999)
    assert np.max(np.abs(fast - exact)[inside]) < 1e-3
    assert np.max(np.abs(fast - exact)) < 0.05      # off the image sample() clamps 0.001 px inside the border
    assert np.array_equal(sample_remap(img.astype(np.float32), pu, pv), fast)
    # one-dimensional and long inputs are laid out for remap and come back in their shape
    flat = sample_remap(img, pu.ravel(), pv.ravel())
    assert flat.shape == (1000,) and np.array_equal(flat, fast.ravel())
    long_u, long_v = np.tile(pu.ravel(), 40), np.tile(pv.ravel(), 40)
    assert np.array_equal(sample_remap(img, long_u, long_v), np.tile(fast.ravel(), 40))


def test_rising_crossing_and_intersect():
    s = np.arange(-3.0, 3.01, 0.5, dtype=np.float32)
    prof = np.stack([np.clip(10 * (s - 0.3), -20, 20), np.full_like(s, 5.0), np.clip(-10 * s, -20, 20)])
    out = rising_crossing(prof.astype(np.float32), s, 0.0)
    assert out[0] == pytest.approx(0.3, abs=1e-5) and np.isnan(out[1]) and np.isnan(out[2])
    x = intersect(np.array([0.0, 1.0]), np.array([1.0, 0.0]), np.array([2.0, 0.0]), np.array([0.0, 3.0]))
    np.testing.assert_allclose(x, [2.0, 1.0])
    assert intersect(np.zeros(2), np.array([1.0, 0.0]), np.ones(2), np.array([2.0, 0.0])) is None


def test_profile_centre_of_a_drawn_stripe_and_rejection_of_an_edge():
    """A dark stripe 6 px wide centred at u = 200.3 in a light floor, and a dark half-plane from u = 400."""
    u = np.arange(640, dtype=float)
    row = 180.0 - 110.0 * np.clip(np.minimum(u - 197.3 + 0.5, 203.3 - u + 0.5), 0.0, 1.0)
    row[400:] = 70.0
    img = np.tile(np.round(row).astype(np.uint8), (480, 1))
    base = np.array([[198.0, 300.0], [202.5, 350.0], [398.0, 300.0]])
    normals = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    width = np.array([6.0, 6.0, 6.0])
    off = profile_centres(img, base, normals, width, 15.0, 4.0)
    assert base[0, 0] + off[0] == pytest.approx(200.3, abs=0.1)
    assert base[1, 0] + off[1] == pytest.approx(200.3, abs=0.1)
    assert np.isnan(off[2])                        # an edge is not a line
    assert np.isnan(profile_centres(img, base[:1], normals[:1], np.array([20.0]), 15.0, 4.0)[0])  # too thin
    # the predicted width of a 2 cm strip straight ahead at 0.5 m: f·w/d (level camera)
    v = CAM.cv_px + CAM.focal_px * CAM.height_m / 0.5
    w = predicted_width(CAM, np.array([[CAM.cu_px, v]]), np.array([[1.0, 0.0]]), 0.02)[0]
    assert w == pytest.approx(CAM.focal_px * 0.02 / 0.5, rel=0.01)
