"""HumanoidKF in Karel's frame: consistency with a biased Karel, Karel's motion, gait gains, Jacobians."""

import math

import numpy as np

from services.humanoid_kf.config import HumanoidKFConfig
from services.humanoid_kf.kf import HumanoidKF, humanoid_step, karel_step
from services.humanoid_kf.model import MarkerMeasurement, body_from_rel, relative_pose, world_from_body
from shared.geometry import compose, wrap, wrap_scalar
from shared.models import CameraModel, MarkerModel
from shared.stats import chi2_ppf

from .test_humanoid_kf_filter import command_at, simulate

CAM, MARKER = CameraModel(), MarkerModel()
MM = MarkerMeasurement(CAM, MARKER)
CFG = HumanoidKFConfig()
FRAME_NS = 66_666_667          # 15 Hz


def num_jac(f, x, eps=1e-7):
    x = np.asarray(x, float)
    return np.column_stack([(f(x + dx) - f(x - dx)) / (2 * eps) for dx in np.eye(len(x)) * eps])


def noisy_features(rng, human, karel, pixel_std=1.0):
    pts = MM.image_points(relative_pose(human, karel, CAM.offset_m))
    noisy = {n: (u + rng.normal(0, pixel_std), v + rng.normal(0, pixel_std)) for n, (u, v) in pts.items()}
    return MM.features_from_points(noisy)


def nees(err, S):
    err = np.array(err, float)
    err[2] = wrap_scalar(err[2])
    return float(err @ np.linalg.solve(S, err))


# ------------------------------------------------------------------ Jacobians
def test_prediction_jacobians_against_finite_differences():
    rng = np.random.default_rng(0)
    for _ in range(100):
        x = np.array([rng.uniform(0.2, 0.8), rng.uniform(-0.3, 0.3), rng.uniform(-1, 1),
                      rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5)])
        v, w, dt = rng.uniform(-0.1, 0.1), rng.uniform(-0.6, 0.6), rng.uniform(0.01, 0.1)
        _, F, V = humanoid_step(x, v, w, dt)
        np.testing.assert_allclose(F, num_jac(lambda y, v=v, w=w, dt=dt: humanoid_step(y, v, w, dt)[0], x), atol=1e-7)
        # V: the step with the noisy velocities v̂ = g_v v + n_v, ŵ = g_w w + n_w, w.r.t. (n_v, n_w)
        def noisy(n, x=x, v=v, w=w, dt=dt):
            y = x.copy()
            y[3:] = 1.0
            return humanoid_step(y, x[3] * v + n[0], x[4] * w + n[1], dt)[0]
        np.testing.assert_allclose(V, num_jac(noisy, [0.0, 0.0]), atol=1e-7)
        dK = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(-0.3, 0.3)])
        x2, FK, W = karel_step(x, dK)
        np.testing.assert_allclose(FK, num_jac(lambda y, dK=dK: karel_step(y, dK)[0], x), atol=1e-7)
        np.testing.assert_allclose(W, num_jac(lambda k, x=x: karel_step(x, k)[0], dK), atol=1e-7)
        karel = np.array([rng.uniform(0, 5), rng.uniform(0, 5), rng.uniform(-3, 3)])
        # the frame step is the exact change of frame: K ⊕ q = (K ⊕ ΔK) ⊕ q'
        np.testing.assert_allclose(compose(compose(karel, dK), x2[:3]), compose(karel, x[:3]), atol=1e-12)
        J = num_jac(lambda kq: world_from_body(kq[3:], np.eye(3), kq[:3], None)[0], np.r_[karel, x[:3]])
        S_K, S_q = np.diag([4e-4, 1e-4, 1e-3]), np.diag([1e-5, 2e-5, 1e-2])
        _, S = world_from_body(x[:3], S_q, karel, S_K)
        np.testing.assert_allclose(S, J[:, :3] @ S_K @ J[:, :3].T + J[:, 3:] @ S_q @ J[:, 3:].T, atol=1e-10)


# ------------------------------------------- Karel biased: world NEES consistent
KAREL_SIGMA = np.diag([0.02 ** 2, 0.02 ** 2, math.radians(2.0) ** 2])


def standing_run(seed, bias, n=150):
    """A standing humanoid 0.45 m ahead, Karel still; Karel's pose reported with a constant ``bias``
    and covariance KAREL_SIGMA. Returns (world NEES, relative error (d, e, ψ), relative NEES) at the end."""
    rng = np.random.default_rng(seed)
    karel = np.array([2.0, 1.5, 0.4])
    human = compose(karel, (0.45 + CAM.offset_m, 0.03, 0.2))
    reported = karel + bias
    kf = HumanoidKF(CFG, CAM, MARKER)
    kf.predict(0, 0.0, 0.0)
    for k in range(n + 1):         # the first detection initializes, then n updates
        kf.update(k * FRAME_NS, noisy_features(rng, human, karel), reported, KAREL_SIGMA)
    assert kf.counters["accepted"] >= 0.95 * n           # the 99 % gate passes nearly all
    mu, S = kf.world()
    rel, S_rel = kf.relative()
    e_rel = rel - relative_pose(human, karel, CAM.offset_m)
    return nees(mu - human, S), e_rel, nees(e_rel, S_rel)


def test_world_nees_consistent_with_biased_karel():
    """Karel's pose off by a constant error (σ 2 cm, 2°) for 150 updates of a standing humanoid.

    Per run the bias is drawn from N(0, Σ_K) and held; over N = 30 runs the average world NEES must
    lie in the 95 % two-sided χ² interval χ²_{3N}(0.025, 0.975)/N = [2.19, 3.94] (3 dof). (Over 150
    runs it averages 2.6: the relative part is slightly conservative, its NEES ≈ 2.4.)
    The fixed 2 cm bias (x) of the brief must give a single-run NEES inside χ²₃ [0.216, 9.35]."""
    N = 30
    rng = np.random.default_rng(0)
    runs = [standing_run(s, rng.multivariate_normal(np.zeros(3), KAREL_SIGMA)) for s in range(N)]
    world = np.array([r[0] for r in runs])
    lo, hi = chi2_ppf(0.025, 3 * N) / N, chi2_ppf(0.975, 3 * N) / N
    assert lo < world.mean() < hi, (world.mean(), lo, hi)
    # the relative estimate converged, independently of Karel's bias
    e_rel = np.array([r[1] for r in runs])
    assert np.sqrt(np.mean(e_rel[:, 0] ** 2 + e_rel[:, 1] ** 2)) < 0.002
    rel_nees = np.array([r[2] for r in runs])
    assert rel_nees.mean() < hi
    # the brief's case: 2 cm off with σ = 2 cm (3 seeds)
    fixed = [standing_run(s, np.array([0.02, 0.0, 0.0])) for s in range(3)]
    for w, e, _ in fixed:
        assert chi2_ppf(0.025, 3) < w < chi2_ppf(0.975, 3), w
        assert math.hypot(e[0], e[1]) < 0.002


# ---------------------------------------------- Karel drives, humanoid stands
def karel_path(t):
    """(humanoid, Karel) world poses: the humanoid stands; Karel drives back and forth (the humanoid
    0.33–0.57 m ahead of the camera) and turns (yaw 0.3 ± 0.4 rad), keeping it within ±0.3 rad of its axis."""
    human = np.array([2.0, 1.0, 0.3])
    d = 0.45 + 0.12 * math.sin(0.5 * t) + CAM.offset_m
    bearing = 0.3 * math.sin(0.35 * t)
    yaw = 0.3 + 0.4 * math.sin(0.3 * t)
    c, s = math.cos(yaw), math.sin(yaw)
    lx, ly = d * math.cos(bearing), d * math.sin(bearing)
    return human, np.array([human[0] - (c * lx - s * ly), human[1] - (s * lx + c * ly), yaw])


def test_karel_motion_between_frames_is_followed():
    """Humanoid standing, Karel driving (±12 cm, ±0.5 rad): the relative estimate tracks, also over a
    1 s gap without detections during which only Karel's pose stream moves the estimate."""
    rng = np.random.default_rng(3)
    kf = HumanoidKF(CFG, CAM, MARKER)
    kf.predict(0, 0.0, 0.0)
    errs, gap_errs, nees_rel, travelled = [], [], [], 0.0
    prev = None
    for k in range(int(20e9 / FRAME_NS)):
        t = k * FRAME_NS * 1e-9
        human, karel = karel_path(t)
        if prev is not None:
            travelled += math.hypot(*(karel[:2] - prev[:2]))
        prev = karel
        truth = relative_pose(human, karel, CAM.offset_m)
        if 12.0 <= t < 13.0:
            kf.predict(k * FRAME_NS, 0.0, 0.0, karel, KAREL_SIGMA)
        else:
            kf.update(k * FRAME_NS, noisy_features(rng, human, karel), karel, KAREL_SIGMA)
        if t < 2.0:
            continue
        rel, S_rel = kf.relative()
        e = rel - truth
        (gap_errs if 12.0 <= t < 13.0 else errs).append(math.hypot(e[0], e[1]))
        nees_rel.append(nees(e, S_rel))
    assert travelled > 1.0
    assert kf.counters["accepted"] > 0.97 * kf.counters["updates"]
    assert np.sqrt(np.mean(np.square(errs))) < 0.003
    assert max(gap_errs) < 0.015
    assert np.mean(nees_rel) < 4.0


# ------------------------------------------------------------------ gait gains
GAIT_SCHEDULE = [(0.0, 0.08, 0.0), (4.0, 0.0, 0.5), (5.5, 0.08, 0.0), (9.5, 0.0, -0.5), (11.0, 0.08, 0.0),
                 (15.0, 0.0, 0.5), (16.5, 0.08, 0.0), (20.5, 0.0, -0.5), (22.0, 0.08, 0.0), (26.0, 0.0, 0.5),
                 (27.5, 0.08, 0.0), (31.5, 0.0, -0.5), (33.0, 0.08, 0.0), (37.0, 0.0, 0.5), (38.5, 0.08, 0.0)]


def test_gait_gains_estimated_online():
    """A humanoid at 0.85× the nominal speed and 1.2× the turn rate (5 % gait jitter): after 40 s of
    walking with detections the gains are within 5 % and the prediction follows this humanoid."""
    out = []
    for seed in (0, 1):
        kf = HumanoidKF(CFG, CAM, MARKER)
        for ev in simulate(seed, duration_s=42.0, schedule=GAIT_SCHEDULE, true_gains=(0.85, 1.2), jitter=0.05):
            if ev[0] == "cmd":
                kf.predict(ev[1], ev[2], ev[3])
            else:
                kf.update(ev[1], ev[2], ev[3], ev[4])
        g = kf.gains
        out.append(g)
        assert abs(g[0] / 0.85 - 1) < 0.05 and abs(g[1] / 1.2 - 1) < 0.05, (seed, g)
        assert kf.counters["accepted"] > 0.97 * kf.counters["updates"]
        assert np.all(np.sqrt(np.diag(kf.P)[3:]) < 0.05)
    assert command_at(41.0, GAIT_SCHEDULE)[1] > 0            # walking at the end


def test_gains_clipped():
    cfg = HumanoidKFConfig()
    kf = HumanoidKF(cfg, CAM, MARKER)
    karel = np.zeros(3)
    q = body_from_rel([0.45, 0.0, 0.0], CAM.offset_m)
    kf.reset(0, q, np.diag([1e-6, 1e-6, 1e-4]), karel, None, gains=(1.0, 1.0), gains_cov=np.diag([4.0, 4.0]))
    kf.predict(0, 0.08, 0.0)
    # the humanoid is seen far ahead of the prediction: the speed gain would go far above gain_max
    human = compose(karel, (q[0] + 0.3, 0.0, 0.0))
    assert kf.update(1_000_000_000, MM.features(relative_pose(human, karel, CAM.offset_m)), karel).accepted
    assert cfg.gain_min <= kf.gains[0] <= cfg.gain_max
    assert wrap(kf.x[2]) == kf.x[2]
