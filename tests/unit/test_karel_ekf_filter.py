"""KarelEKF and the §5 baselines on a synthetic run (truth + noisy encoders + noisy lines)."""

import math

import numpy as np
import pytest

from services.karel_ekf.baselines import GeometricCorrection, OdometryOnly
from services.karel_ekf.config import EstimatorConfig, KarelEKFConfig
from services.karel_ekf.ekf import KarelEKF
from services.karel_ekf.lines import LineMap, normalize_line
from services.karel_ekf.odometry import ArcOdometry
from shared.config import from_dict
from shared.errors import ConfigError
from shared.geometry import wrap_scalar
from shared.models import FloorGrid, KarelModel
from shared.stats import chi2_ppf

KAREL = KarelModel()
GRID = FloorGrid()
CFG = KarelEKFConfig(alpha_right=0.05, alpha_left=0.05, line_rho_std_m=0.02, line_alpha_std_deg=1.0)
DT_NS = 20_000_000                    # 50 Hz wheel samples


def visible_lines(pose, lm, x_range=(0.3, 2.0), y_half=1.0):
    """Raw (ρ, α) in K of the grid lines crossing the camera's floor patch."""
    out = []
    corners = [(x, y) for x in x_range for y in (-y_half, y_half)]
    for beta, c in zip(lm.beta, lm.c, strict=True):
        rho = c - pose[0] * math.cos(beta) - pose[1] * math.sin(beta)
        alpha = beta - pose[2]
        f = [x * math.cos(alpha) + y * math.sin(alpha) - rho for x, y in corners]
        if min(f) < 0 < max(f):
            out.append((rho, alpha))
    return out


def simulate(seed, duration_s=30.0, line_every=5, disturb=None):
    """Truth on a wobbly circle; yields (stamp, measured dθ_r, dθ_l, lines or None, truth, noise scale).

    ``disturb = (t0, t1)``: wheel noise variance ×10 in that window (docs/thesis.md §5 robustness test).
    """
    rng = np.random.default_rng(seed)
    odo = ArcOdometry.from_model(KAREL)
    lm = LineMap(GRID)
    R_ = 1.8
    truth = np.array([5.0, 1.7, 0.0])
    r, b = KAREL.wheel_radius_right_m, KAREL.wheel_separation_m
    steps = int(duration_s / (DT_NS * 1e-9))
    for k in range(1, steps + 1):
        t = k * DT_NS * 1e-9
        v, w = 0.3, 0.3 / R_ + 0.3 * math.sin(0.5 * t)
        scale = 10.0 if disturb is not None and disturb[0] <= t < disturb[1] else 1.0
        mr, ml = (v + w * b / 2) / r * DT_NS * 1e-9, (v - w * b / 2) / r * DT_NS * 1e-9
        tr = mr + rng.normal(0, math.sqrt(scale) * CFG.alpha_right * abs(mr))
        tl = ml + rng.normal(0, math.sqrt(scale) * CFG.alpha_left * abs(ml))
        truth = odo.g(truth, tr, tl)
        lines = None
        if k % line_every == 0:
            lines = [normalize_line(rho + rng.normal(0, CFG.line_rho_std_m),
                                    alpha + rng.normal(0, math.radians(CFG.line_alpha_std_deg)))
                     for rho, alpha in visible_lines(truth, lm)]
        yield k * DT_NS, mr, ml, lines, truth.copy(), scale


def err(mu, truth):
    e = np.asarray(mu) - truth
    e[2] = wrap_scalar(e[2])
    return e


def start(filters, seed):
    rng = np.random.default_rng(seed + 1000)
    mu0 = np.array([5.0, 1.7, 0.0]) + rng.multivariate_normal(np.zeros(3), CFG.initial_Sigma)
    for f in filters:
        f.reset(0, mu0, CFG.initial_Sigma)


def run_all(seed, **kw):
    ekf, odo, geo = KarelEKF(CFG, GRID, KAREL), OdometryOnly(CFG, GRID, KAREL), GeometricCorrection(CFG, GRID, KAREL)
    start([ekf, odo, geo], seed)
    errs = {"ekf": [], "odo": [], "geo": []}
    nees = []
    for stamp, dr, dl, lines, truth, scale in simulate(seed, **kw):
        for f in (ekf, odo, geo):
            f.predict(stamp, dr, dl, noise_scale=scale)
            if lines:
                f.update_lines(stamp, lines)
        for name, f in (("ekf", ekf), ("odo", odo), ("geo", geo)):
            errs[name].append(err(f.mu, truth))
        e = err(ekf.mu, truth)
        nees.append(e @ np.linalg.solve(ekf.Sigma, e))
    return ekf, {k: np.array(v) for k, v in errs.items()}, np.array(nees)


def pos_rms(e):
    return float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)))


def test_ekf_beats_odometry_and_geometric():
    ekf, errs, _ = run_all(seed=1, duration_s=40.0)
    e_ekf, e_odo, e_geo = pos_rms(errs["ekf"]), pos_rms(errs["odo"]), pos_rms(errs["geo"])
    assert e_ekf < 0.03, e_ekf
    assert e_ekf < 0.25 * e_odo, (e_ekf, e_odo)
    assert e_ekf < e_geo, (e_ekf, e_geo)
    assert ekf.counters["accepted"] > 500 and ekf.counters["rejected_gate"] < 0.02 * ekf.counters["accepted"]


def test_ekf_is_consistent_average_nees():
    runs = 12
    nees = np.array([run_all(seed=10 + i, duration_s=24.0)[2] for i in range(runs)])
    avg = nees.mean(axis=0)[50:]                      # MC-averaged NEES per step, after the start
    lo, hi = chi2_ppf(0.025, 3 * runs) / runs, chi2_ppf(0.975, 3 * runs) / runs
    inside = np.mean((avg >= lo) & (avg <= hi))
    assert inside > 0.85, (inside, avg.mean())
    assert 2.5 < avg.mean() < 3.6, avg.mean()


def test_outlier_line_is_gated_out_and_counted():
    ekf = KarelEKF(CFG, GRID, KAREL)
    ekf.reset(0, [2.3, 1.5, 0.0], np.diag([1e-4, 1e-4, 1e-4]))
    before = ekf.mu
    # the line x = 3 should be at ρ = 0.7 ahead; report it at 1.05 m (between grid lines)
    res = ekf.update_lines(1, [(1.05, 0.0)])
    assert (res.accepted, res.rejected) == (0, 1)
    assert ekf.counters["rejected_gate"] == 1
    np.testing.assert_array_equal(ekf.mu, before)
    res = ekf.update_lines(2, [(0.71, 0.0)])
    assert res.accepted == 1 and ekf.counters["accepted"] == 1
    assert ekf.mu[0] == pytest.approx(2.3 - 0.01 * 1e-4 / (1e-4 + 0.02 ** 2), abs=1e-9)


def test_duplicate_detection_of_one_line_used_once():
    ekf = KarelEKF(CFG, GRID, KAREL)
    ekf.reset(0, [2.3, 1.5, 0.0], np.diag([1e-3, 1e-3, 1e-3]))
    res = ekf.update_lines(1, [(0.70, 0.0), (0.705, 0.001)])
    assert (res.accepted, res.rejected) == (1, 1) and ekf.counters["rejected_duplicate"] == 1


def test_two_disagreeing_detections_of_one_map_line_are_both_left_out():
    """A shadow edge 6 cm before the line ahead: both in the gate of x = 3 (σ 4.5 cm), 6 cm apart with
    σ 1 cm each: one of them is not that line, so neither moves the pose (in either order)."""
    cfg = KarelEKFConfig(line_rho_std_m=0.01, line_alpha_std_deg=1.0)
    for lines in ([(0.70, 0.0), (0.64, 0.01)], [(0.64, 0.01), (0.70, 0.0)]):
        ekf = KarelEKF(cfg, GRID, KAREL)
        ekf.reset(0, [2.3, 1.5, 0.0], np.diag([2e-3, 2e-3, 1e-4]))
        res = ekf.update_lines(1, lines)
        assert (res.accepted, res.rejected) == (0, 2) and ekf.counters["rejected_duplicate"] == 2
        np.testing.assert_array_equal(ekf.mu, [2.3, 1.5, 0.0])


def test_a_standing_karel_fuses_a_line_again_only_from_a_new_viewpoint_or_after_the_interval():
    """The line ahead at 10 Hz for 2 s standing: fused at 0, 1 and 2 s (interval 1 s), the other frames
    skipped; after 6 cm of driving (> 5 cm) at once again. Without the rule every frame is fused."""
    fused = {}
    for refuse in (True, False):
        cfg = KarelEKFConfig(refuse_move_m=0.05 if refuse else 0.0, refuse_turn_deg=3.0 if refuse else 0.0,
                             refuse_interval_s=1.0 if refuse else 0.0)
        ekf = KarelEKF(cfg, GRID, KAREL)
        ekf.reset(0, [2.3, 1.5, 0.0], np.diag([1e-4, 1e-4, 1e-4]))
        for k in range(21):                                  # frames at 0, 0.1, ..., 2.0 s
            ekf.predict(k * 100_000_000, 0.0, 0.0)
            ekf.update_lines(k * 100_000_000, [(0.70, 0.0)])
        standing = ekf.counters["accepted"]
        per_rad = 1.0 / KAREL.wheel_radius_right_m
        ekf.predict(2_100_000_000, 0.06 * per_rad, 0.06 * per_rad)       # 6 cm forward
        ekf.update_lines(2_100_000_000, [(0.64, 0.0)])
        fused[refuse] = (standing, ekf.counters["accepted"] - standing, ekf.counters["skipped_same_view"])
    assert fused == {True: (3, 1, 18), False: (21, 1, 0)}


def test_no_lines_for_20_s_keeps_odometry_and_grows_covariance():
    ekf, odo = KarelEKF(CFG, GRID, KAREL), OdometryOnly(CFG, GRID, KAREL)
    start([ekf, odo], 5)
    dets, pos_var = [], []
    for stamp, dr, dl, _lines, _truth, _ in simulate(5, duration_s=20.0):
        ekf.predict(stamp, dr, dl)
        odo.predict(stamp, dr, dl)
        S = ekf.Sigma
        dets.append(np.linalg.det(S))
        pos_var.append(S[0, 0] + S[1, 1])
    np.testing.assert_allclose(ekf.mu, odo.mu, atol=1e-12)
    np.testing.assert_allclose(ekf.Sigma, odo.Sigma, atol=1e-15)
    # det G = 1, so det Σ grows by exactly the V M Vᵀ added each step
    assert np.all(np.diff(dets) > 0)
    assert pos_var[-1] > 4 * pos_var[0]
    assert ekf.counters["predictions"] == 1000 and ekf.counters["updates"] == 0


def test_covariance_stays_symmetric_positive_definite_random_run():
    rng = np.random.default_rng(7)
    ekf = KarelEKF(KarelEKFConfig(wheel_std_floor_rad=0.0), GRID, KAREL)
    ekf.reset(0, [5.0, 3.0, 0.3], np.diag([1e-2, 1e-2, 1e-2]))
    lm = LineMap(GRID)
    for k in range(1, 4000):
        still = rng.random() < 0.3
        dr, dl = (0.0, 0.0) if still else tuple(rng.normal(0, 0.2, 2))
        ekf.predict(k * DT_NS, dr, dl, noise_scale=10.0 if rng.random() < 0.05 else 1.0)
        if k % 3 == 0:
            truth = ekf.mu + rng.normal(0, 0.005, 3)
            lines = [normalize_line(rho + rng.normal(0, 0.01), a + rng.normal(0, 0.01))
                     for rho, a in visible_lines(truth, lm)]
            ekf.update_lines(k * DT_NS, lines, R=np.diag([1e-6, 1e-6]))   # very precise lines
        S = ekf.Sigma
        assert np.array_equal(S, S.T)
        assert np.linalg.eigvalsh(S)[0] > 0, (k, np.linalg.eigvalsh(S))
        mu = ekf.mu
        if not (1.0 < mu[0] < 9.0 and 1.0 < mu[1] < 6.0):
            ekf.reset(k * DT_NS, [5.0, 3.0, mu[2]], S)


def test_out_of_order_line_applied_at_its_stamp():
    events = list(simulate(3, duration_s=6.0))
    delay_ns = 7 * DT_NS + 3_000_000     # lines arrive 143 ms late, stamped between wheel samples
    inorder, late = KarelEKF(CFG, GRID, KAREL), KarelEKF(CFG, GRID, KAREL)
    start([inorder, late], 3)
    stream = []
    for stamp, dr, dl, lines, _, _ in events:
        stream.append((stamp, 0, ("odom", dr, dl)))
        if lines:
            stream.append((stamp + 3_000_000, 1, ("lines", lines)))
    # in order: sort by stamp; late: sort by arrival time (stamp + delay for lines)
    for f, key in ((inorder, lambda s: (s[0], s[1])), (late, lambda s: (s[0] + (delay_ns if s[1] else 0), s[1]))):
        for stamp, kind, item in sorted(stream, key=key):
            if kind == 0:
                f.predict(stamp, item[1], item[2])
            else:
                f.update_lines(stamp, item[1])
    assert late.counters["out_of_order"] > 20 and late.counters["replayed_events"] > 100
    assert inorder.counters["out_of_order"] == 0
    assert late.counters["accepted"] == inorder.counters["accepted"] > 0
    np.testing.assert_allclose(late.mu, inorder.mu, atol=1e-12)
    np.testing.assert_allclose(late.Sigma, inorder.Sigma, atol=1e-15)
    # applying the late lines at arrival instead (no rollback) would give a different answer
    naive = KarelEKF(CFG, GRID, KAREL)
    start([naive], 3)
    for stamp, kind, item in sorted(stream, key=lambda s: (s[0] + (delay_ns if s[1] else 0), s[1])):
        if kind == 0:
            naive.predict(stamp, item[1], item[2])
        else:
            naive.update_lines(naive.stamp_ns, item[1])
    assert np.abs(naive.mu - inorder.mu).max() > 1e-4


def test_line_older_than_history_is_dropped_and_counted():
    ekf = KarelEKF(KarelEKFConfig(history_s=1.0), GRID, KAREL)
    ekf.reset(0, [2.3, 1.5, 0.0], np.diag([1e-3, 1e-3, 1e-3]))
    for k in range(1, 101):
        ekf.predict(k * DT_NS, 0.01, 0.01)                      # 2 s of motion
    before = ekf.mu
    res = ekf.update_lines(int(0.5e9), [(0.7, 0.0)])             # 1.5 s old
    assert res.dropped == 1 and ekf.counters["dropped_stale"] == 1
    np.testing.assert_array_equal(ekf.mu, before)
    res = ekf.update_lines(int(1.5e9), [(0.68, 0.0)])            # 0.5 s old: within the buffer
    assert res.accepted == 1 and res.replayed == 25


def test_geometric_correction_sets_perpendicular_coordinate_and_heading():
    geo = GeometricCorrection(CFG, GRID, KAREL)
    geo.reset(0, [2.25, 1.45, 0.05])
    # truth (2.3, 1.5, 0): x = 3 at ρ = 0.7, α = 0; y = 1 at ρ = 0.5 behind-right -> α = π/2 − 0 flipped
    geo.update_lines(1, [(0.7, 0.0)])
    np.testing.assert_allclose(geo.mu, [2.3, 1.45, 0.0], atol=1e-12)
    geo.update_lines(2, [normalize_line(1.0 - 1.5, math.pi / 2)])
    np.testing.assert_allclose(geo.mu, [2.3, 1.5, 0.0], atol=1e-12)
    assert geo.Sigma is None and geo.counters["accepted"] == 2


def test_disturbance_ekf_recovers_and_stays_best():
    """Thesis §5 robustness: 10× wheel-noise variance for 6 s; the EKF (told by noise_scale) keeps
    tracking and returns to the truth; odometry is left with the error."""
    _, errs, nees = run_all(seed=21, duration_s=30.0, disturb=(8.0, 14.0))
    during, after = slice(400, 700), slice(-250, None)
    assert pos_rms(errs["ekf"][during]) < 0.015
    assert pos_rms(errs["ekf"][after]) < 0.01
    assert pos_rms(errs["odo"][after]) > 10 * pos_rms(errs["ekf"][after])
    assert pos_rms(errs["geo"][after]) > 2 * pos_rms(errs["ekf"][after])
    assert nees.mean() < 5.0


def test_invalid_inputs_are_counted_not_raised():
    ekf = KarelEKF(CFG, GRID, KAREL)
    ekf.predict(1, float("nan"), 0.0)
    res = ekf.update_lines(2, [(float("inf"), 0.0)])
    assert ekf.counters["rejected_invalid"] == 2 and res.dropped == 1
    np.testing.assert_array_equal(ekf.mu, CFG.initial_mu)


def test_config_from_dict_and_validation():
    cfg = from_dict(KarelEKFConfig, {"alpha_right": 0.1, "gate_prob": 0.95, "history_s": 1}, "t.toml:")
    assert cfg.alpha_right == 0.1 and cfg.history_s == 1.0
    for bad in ({"gate_prob": 1.5}, {"alpha_left": -0.1}, {"line_rho_std_m": 0.0}, {"history_s": -1.0}):
        with pytest.raises(ConfigError):
            from_dict(KarelEKFConfig, bad, "t.toml:")
    with pytest.raises(ConfigError):
        from_dict(KarelEKFConfig, {"alpha": 0.1}, "t.toml:")
    assert KarelEKF(cfg, GRID).gate_d2 == pytest.approx(5.991, abs=1e-3)


def test_service_config_nests_the_filter_config():
    cfg = from_dict(EstimatorConfig, {"baselines": False, "filter": {"initial_x_m": 1.5}}, "t.toml:")
    assert cfg.baselines is False and cfg.filter.initial_x_m == 1.5
    with pytest.raises(ConfigError):
        from_dict(EstimatorConfig, {"filter": {"gate_prob": 2.0}}, "t.toml:")
    with pytest.raises(ConfigError):
        from_dict(EstimatorConfig, {"max_step_rad": 0.0}, "t.toml:")
    assert cfg.ordering == "latency"                    # the default: wheel samples are published at once
    assert from_dict(EstimatorConfig, {"ordering": "stamp"}, "t.toml:").ordering == "stamp"
    with pytest.raises(ConfigError):
        from_dict(EstimatorConfig, {"ordering": "arrival"}, "t.toml:")
