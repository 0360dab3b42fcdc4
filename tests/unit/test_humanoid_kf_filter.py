"""HumanoidKF on a synthetic walk: features from the exact §6 model plus pixel noise."""

import dataclasses
import math

import numpy as np
import pytest

from services.humanoid_kf.config import HumanoidKFConfig
from services.humanoid_kf.geometric import GeometricHumanoid
from services.humanoid_kf.kf import HumanoidKF
from services.humanoid_kf.model import MarkerMeasurement, relative_pose
from shared.geometry import compose, wrap_scalar
from shared.models import CameraModel, MarkerModel

CAM, MARKER = CameraModel(), MarkerModel()
MM = MarkerMeasurement(CAM, MARKER)
CFG = HumanoidKFConfig()
V_WALK, W_TURN = 0.08, 0.5
# (start s, v, w): forward, turn left, forward, turn right, forward, stop, forward
SCHEDULE = [(0.0, V_WALK, 0.0), (6.0, 0.0, W_TURN), (8.0, V_WALK, 0.0), (13.0, 0.0, -W_TURN),
            (16.0, V_WALK, 0.0), (21.0, 0.0, 0.0), (23.0, V_WALK, 0.0)]
SIM_DT_NS = 10_000_000


def command_at(t, schedule):
    return [c for c in schedule if c[0] <= t][-1]


def simulate(seed, duration_s=28.0, pixel_std=1.0, cam_rate_hz=15.0, karel_std=None, drop=None,
             cmd_override=None, schedule=SCHEDULE, true_gains=None, jitter=0.1):
    """Yields ("cmd", stamp, v, w) and ("feat", stamp, features, karel_pose, karel_cov, truth).

    The true gait differs from the command: a gain error drawn per command plus per-step jitter.
    Karel keeps ~0.45 m behind with a slow sway. ``karel_std`` = (σ_xy, σ_θ): Karel's pose is given
    with that white error and covariance. ``drop`` = (t0, t1): no detections in that window.
    ``cmd_override(t, cmd)`` may change what the filter is told. ``true_gains`` = (g_v, g_w):
    the humanoid's fixed gains instead of a draw per command; ``jitter``: relative per-step noise.
    """
    rng = np.random.default_rng(seed)
    human = np.array([1.0, 1.0, 0.3])
    gains = {}
    cam_every = round(1e9 / cam_rate_hz / SIM_DT_NS)
    last_cmd = None
    for k in range(int(duration_s * 1e9 / SIM_DT_NS)):
        t, stamp = k * SIM_DT_NS * 1e-9, k * SIM_DT_NS
        cmd = command_at(t, schedule)
        told = cmd_override(t, cmd) if cmd_override else cmd
        if told != last_cmd or k % 5 == 0:
            yield ("cmd", stamp, told[1], told[2])
            last_cmd = told
        if k % cam_every == 0 and not (drop and drop[0] <= t < drop[1]):
            karel = compose(human, (-(0.45 + CAM.offset_m + 0.08 * math.sin(0.3 * t)),
                                    0.06 * math.sin(0.2 * t), 0.25 * math.sin(0.25 * t)))
            pts = MM.image_points(relative_pose(human, karel, CAM.offset_m))
            noisy = {n: (u + rng.normal(0, pixel_std), v + rng.normal(0, pixel_std)) for n, (u, v) in pts.items()}
            given, cov = karel, None
            if karel_std is not None:
                cov = np.diag([karel_std[0] ** 2, karel_std[0] ** 2, karel_std[1] ** 2])
                given = karel + rng.multivariate_normal(np.zeros(3), cov)
            yield ("feat", stamp, MM.features_from_points(noisy), given, cov, human.copy())
        g = true_gains or gains.setdefault(cmd[0], (1 + rng.normal(0, 0.05), 1 + rng.normal(0, 0.05)))
        v = cmd[1] * g[0] * (1 + rng.normal(0, jitter))
        w = cmd[2] * g[1] * (1 + rng.normal(0, jitter))
        dt = SIM_DT_NS * 1e-9
        human = np.array([human[0] + v * math.cos(human[2]) * dt, human[1] + v * math.sin(human[2]) * dt,
                          wrap_scalar(human[2] + w * dt)])


def run(seed, cfg=CFG, skip_s=2.0, **kw):
    kf, geo = HumanoidKF(cfg, CAM, MARKER), GeometricHumanoid(cfg, CAM, MARKER)
    rows = []
    for ev in simulate(seed, **kw):
        if ev[0] == "cmd":
            kf.predict(ev[1], ev[2], ev[3])
            continue
        _, stamp, feat, karel, cov, truth = ev
        res = kf.update(stamp, feat, karel, cov)
        geo.update(stamp, feat, karel, cov)
        if stamp * 1e-9 >= skip_s:
            e_kf, e_geo = kf.mu - truth, geo.mu - truth
            e_kf[2], e_geo[2] = wrap_scalar(e_kf[2]), wrap_scalar(e_geo[2])
            rows.append((e_kf, e_geo, float(e_kf @ np.linalg.solve(kf.Sigma, e_kf)), res.accepted))
    e_kf = np.array([r[0] for r in rows])
    e_geo = np.array([r[1] for r in rows])
    return kf, e_kf, e_geo, np.array([r[2] for r in rows]), np.array([r[3] for r in rows])


def rms_pos(e):
    return float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)))


def rms_th(e):
    return float(np.sqrt(np.mean(e[:, 2] ** 2)))


def test_kf_tracks_walk_better_than_geometric_inversion():
    kf, e_kf, e_geo, nees, accepted = run(seed=0)
    assert rms_pos(e_kf) < 0.6 * rms_pos(e_geo), (rms_pos(e_kf), rms_pos(e_geo))
    assert rms_th(e_kf) < 0.2 * rms_th(e_geo), (rms_th(e_kf), rms_th(e_geo))
    assert rms_pos(e_kf) < 0.01 and math.degrees(rms_th(e_kf)) < 6.0
    assert accepted.mean() > 0.97 and kf.counters["initialized"] == 1
    assert 0.8 < nees.mean() < 4.0          # not over-confident
    assert kf.status()["marker_lost"] is False


def test_marker_lost_status_grows_and_reacquires():
    """Detections stop for 4 s; meanwhile the filter is told 'stop' but the humanoid keeps walking.
    Afterwards the gate rejects the (consistent) detections until re-initialization."""
    def override(t, cmd):
        return (cmd[0], 0.0, 0.0) if 8.0 <= t < 12.0 else cmd

    kf = HumanoidKF(CFG, CAM, MARKER)
    lost_seen, after = [], []
    for ev in simulate(3, duration_s=16.0, drop=(8.0, 12.0), cmd_override=override,
                       schedule=[(0.0, V_WALK, 0.0)]):
        if ev[0] == "cmd":
            kf.predict(ev[1], ev[2], ev[3])
            st = kf.status()
            if 8.0 <= ev[1] * 1e-9 < 12.0:
                lost_seen.append((ev[1] * 1e-9, st["lost_for_s"], st["marker_lost"]))
            continue
        _, stamp, feat, karel, cov, truth = ev
        lost_before = kf.status(stamp)["marker_lost"]
        res = kf.update(stamp, feat, karel, cov)
        if stamp * 1e-9 >= 12.0:
            after.append((res.reason, np.hypot(*(kf.mu - truth)[:2]), lost_before))
    ts, lost_for, lost = map(np.array, zip(*lost_seen, strict=True))
    assert np.all(np.diff(lost_for) >= 0) and lost_for[-1] > 3.9
    assert not lost[ts < 8.9].any() and lost[ts > 9.1].all()
    reasons = [r for r, _, _ in after]
    n = CFG.reacquire_after_n
    assert after[0][1] > 0.2                         # the estimate is far off when the marker returns
    i = reasons.index("reinitialized")
    assert n <= i + 1 <= 2 * n and reasons[i - n + 1:i] == ["gate"] * (n - 1)
    assert all(lost for _, _, lost in after[:i + 1])  # a stray accepted detection does not end the loss
    assert all(r == "accepted" for r in reasons[i + 1:])
    assert kf.counters["reinitialized"] == 1
    assert after[i][1] < 0.03 and after[-1][1] < 0.02
    st = kf.status()
    assert st["marker_lost"] is False and st["lost_for_s"] < 0.1


def test_gate_rejects_outlier_but_not_while_recently_seen():
    kf = HumanoidKF(CFG, CAM, MARKER)
    karel = np.array([0.0, 0.0, 0.0])
    human = np.array([0.5, 0.0, 0.0])
    feat = MM.features(relative_pose(human, karel, CAM.offset_m))
    assert kf.update(0, feat, karel).reason == "initialized"
    for k in range(1, 20):
        assert kf.update(k * 50_000_000, feat, karel).accepted
    mu = kf.mu
    wrong = MM.features(relative_pose([0.8, 0.2, 0.0], karel, CAM.offset_m))
    for k in range(20, 30):
        res = kf.update(k * 50_000_000, wrong, karel)
        assert (res.accepted, res.reason) == (False, "gate") and res.d2 > kf.gate_d2
    np.testing.assert_allclose(kf.mu, mu, atol=1e-12)
    assert kf.counters["rejected_gate"] == 10 and kf.counters["reinitialized"] == 0   # not lost yet
    assert kf.update(31 * 50_000_000, (0.0, 1.0, 1.0, 1.0), karel).reason == "invalid"
    assert kf.update(32 * 50_000_000, (np.nan, 1.0, 1.0, 1.0), karel).reason == "invalid"
    assert kf.counters["rejected_invalid"] == 2


def test_out_of_order_detection_applied_at_its_stamp():
    events = list(simulate(5, duration_s=8.0))
    delay = 120_000_000
    a, b = HumanoidKF(CFG, CAM, MARKER), HumanoidKF(CFG, CAM, MARKER)
    def feed(kf, evs):
        for ev in evs:
            if ev[0] == "cmd":
                kf.predict(ev[1], ev[2], ev[3])
            else:
                kf.update(ev[1], ev[2], ev[3], ev[4])
    feed(a, events)
    first_feat = next(i for i, ev in enumerate(events) if ev[0] == "feat")

    def arrival(iev):
        return iev[1][1] + (delay if iev[1][0] == "feat" and iev[0] > first_feat else 0)

    feed(b, [ev for _, ev in sorted(enumerate(events), key=lambda iev: (arrival(iev), iev[0]))])
    assert b.counters["out_of_order"] > 50 and a.counters["out_of_order"] == 0
    assert b.counters["accepted"] == a.counters["accepted"]
    last = max(ev[1] for ev in events)
    a.predict(last, 0.0, 0.0)
    b.predict(last, 0.0, 0.0)
    np.testing.assert_array_equal(b.x, a.x)                # bit for bit
    np.testing.assert_array_equal(b.P, a.P)
    np.testing.assert_array_equal(b.Sigma, a.Sigma)
    stale = b.update(last - 2_000_000_000, events[first_feat][2], events[first_feat][3])
    assert stale.reason == "stale" and b.counters["dropped_stale"] == 1


def test_prediction_independent_of_call_rate():
    a, b = HumanoidKF(CFG, CAM, MARKER), HumanoidKF(CFG, CAM, MARKER)
    for kf in (a, b):
        kf.reset(0, [1.0, 1.0, 0.2], np.diag([1e-4, 1e-4, 1e-3]))     # Karel at the origin: q = world
        kf.predict(0, V_WALK, 0.0)
    a.predict(2_000_000_000, 0.0, 0.0)                          # one call: split into max_step_s steps
    for k in range(1, 201):
        b.predict(k * 10_000_000, V_WALK, 0.0)                   # 100 Hz
    np.testing.assert_allclose(a.mu, b.mu, atol=1e-12)
    np.testing.assert_allclose(a.Sigma, b.Sigma, rtol=0.06)         # O(Δt) discretization only
    c = HumanoidKF(dataclasses.replace(CFG, max_step_s=0.01), CAM, MARKER)
    c.reset(0, [1.0, 1.0, 0.2], np.diag([1e-4, 1e-4, 1e-3]))
    c.predict(0, V_WALK, 0.0)
    assert c.karel_pose.tolist() == [0.0, 0.0, 0.0]
    c.predict(2_000_000_000, 0.0, 0.0)
    np.testing.assert_allclose(c.Sigma, b.Sigma, rtol=1e-9)
    assert a.Sigma[0, 0] > 1e-4 + 0.9 * CFG.tau_v_mps ** 2 * CFG.tau_corr_s * 2.0
    assert a.mu[0] == pytest.approx(1.0 + V_WALK * 2.0 * math.cos(0.2))


def test_status_before_any_detection():
    kf = HumanoidKF(CFG, CAM, MARKER)
    kf.predict(5, V_WALK, 0.0)
    st = kf.status()
    assert st["initialized"] is False and st["marker_lost"] is True and st["lost_for_s"] == math.inf
    assert kf.mu is None


def delayed(schedule, start_s, stop_s):
    """The schedule a late toy walks: each command's predecessor goes on ``stop_s``, then it stands,
    and the command starts ``start_s`` after it was given."""
    out = []
    for t, v, w in schedule:
        out += [(t + stop_s, 0.0, 0.0), (t + start_s, v, w)] if t > 0 else [(0.0, 0.0, 0.0), (start_s, v, w)]
    return out


def test_delayed_onset_modelled_keeps_heading_and_consistency():
    """The toy starts each command 0.33 s late (its predecessor goes on 0.175 s): told at once,
    the filter without an onset model leads every turn; with it (and σ_δ) it stays consistent."""
    truth = delayed(SCHEDULE, 0.33, 0.175)

    def told(t, cmd):
        return command_at(t, SCHEDULE)

    onset = dataclasses.replace(CFG, start_delay_s=0.33, stop_delay_s=0.175, onset_std_s=0.05)
    results = {}
    for name, cfg in (("instant", CFG), ("onset", onset)):
        nees_all, th_all = [], []
        for seed in (0, 1):
            kf, e_kf, e_geo, nees, accepted = run(seed, cfg=cfg, schedule=truth, cmd_override=told)
            nees_all.append(nees.mean())
            th_all.append(math.degrees(rms_th(e_kf)))
            if name == "onset":
                assert accepted.mean() > 0.97 and kf.counters["reinitialized"] == 0
                assert rms_pos(e_kf) < 0.6 * rms_pos(e_geo) and rms_pos(e_kf) < 0.01
        results[name] = (max(nees_all), max(th_all))
    assert results["onset"][0] < 4.0, results                     # consistent with the late toy
    assert results["onset"][1] < 0.7 * results["instant"][1], results
    assert results["instant"][0] > 1.5 * results["onset"][0], results


def test_onset_schedule_and_its_noise():
    """A command change switches the motion at t + stop_delay (to standing) and t + start_delay, and
    each switch adds σ_δ² b bᵀ; a newer command replaces a pending onset; default: instant."""
    cfg = dataclasses.replace(CFG, start_delay_s=0.3, stop_delay_s=0.1, onset_std_s=0.1)
    kf = HumanoidKF(cfg, CAM, MARKER)
    kf.reset(0, (0.5, 0.0, 0.0), np.diag([1e-4, 1e-4, 1e-3]))
    kf.predict(0, V_WALK, 0.0)
    assert kf.command == (V_WALK, 0.0) and kf.motion == (0.0, 0.0)
    kf.predict(int(0.29e9), V_WALK, 0.0)
    assert kf.motion == (0.0, 0.0) and kf.x[0] == pytest.approx(0.5)
    P0 = kf.P
    kf.predict(int(0.31e9), V_WALK, 0.0)
    assert kf.motion == (V_WALK, 0.0)
    assert kf.x[0] == pytest.approx(0.5 + V_WALK * 0.01)
    assert kf.P[0, 0] - P0[0, 0] == pytest.approx(0.1 ** 2 * V_WALK ** 2, rel=0.05)
    kf.predict(int(1.0e9), 0.0, W_TURN)           # walk goes on until 1.1 s, stands, turns from 1.3 s
    kf.predict(int(1.05e9), 0.0, -W_TURN)         # ... replaced: still walking until 1.15 s
    kf.predict(int(1.12e9), 0.0, -W_TURN)
    assert kf.motion == (V_WALK, 0.0)
    kf.predict(int(1.2e9), 0.0, -W_TURN)
    assert kf.motion == (0.0, 0.0)
    kf.predict(int(1.4e9), 0.0, -W_TURN)
    assert kf.motion == (0.0, -W_TURN) and kf.x[2] == pytest.approx(-W_TURN * 0.05)
    instant = HumanoidKF(CFG, CAM, MARKER)
    instant.reset(0, (0.5, 0.0, 0.0), np.diag([1e-4, 1e-4, 1e-3]))
    instant.predict(0, V_WALK, 0.0)
    assert instant.motion == (V_WALK, 0.0)


def test_a_filter_resumed_from_what_it_saved_goes_on_as_the_original_did():
    """A restart: a new filter resumed from ``saved()`` (through JSON, as the state file) gives the original's
    estimates on the rest of the walk, after a gap of 1.5 s without inputs (the restart)."""
    import json
    events = list(simulate(seed=3))
    cut = next(i for i, ev in enumerate(events) if ev[1] >= 9e9)        # while walking, after a turn
    gap_end = next(i for i, ev in enumerate(events) if ev[1] >= 10.5e9)
    original = HumanoidKF(CFG, CAM, MARKER)
    for ev in events[:cut]:
        (original.predict(ev[1], ev[2], ev[3]) if ev[0] == "cmd" else original.update(ev[1], ev[2], ev[3], ev[4]))
    resumed = HumanoidKF(CFG, CAM, MARKER)
    resumed.resume(json.loads(json.dumps(original.saved())))
    assert HumanoidKF(CFG, CAM, MARKER).saved() is None                 # nothing to keep before the first fix
    errors = []
    for ev in events[gap_end:]:                                        # both miss the gap's inputs
        for kf in (original, resumed):
            (kf.predict(ev[1], ev[2], ev[3]) if ev[0] == "cmd" else kf.update(ev[1], ev[2], ev[3], ev[4]))
        if ev[0] == "feat":
            np.testing.assert_allclose(resumed.mu, original.mu, atol=1e-9)
            np.testing.assert_allclose(resumed.Sigma, original.Sigma, atol=1e-12)
            errors.append(math.hypot(*(resumed.mu[:2] - ev[5][:2])))
    assert resumed.counters["initialized"] == 0 and resumed.counters["reinitialized"] == 0
    assert max(errors) < 0.05, max(errors)
