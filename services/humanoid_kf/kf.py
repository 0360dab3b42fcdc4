"""The humanoid's Kalman filter (THESIS.md §6), fed directly by marker features.

State μ = (x_H m, y_H m, θ_H rad): the humanoid's centre and heading in the
world frame W (θ CCW from +x, wrapped); Σ its 3×3 covariance. Stamps in
integer nanoseconds; the filter has no clock.

Prediction — unicycle driven by the commanded velocities (v m/s, w rad/s):
    x' = x + v·cos θ·Δt,  y' = y + v·sin θ·Δt,  θ' = θ + w·Δt
    G = [[1, 0, −v sin θ Δt], [0, 1, v cos θ Δt], [0, 0, 1]],  V = [[cos θ Δt, 0], [sin θ Δt, 0], [0, Δt]]
    Σ' = G Σ Gᵀ + V M Vᵀ,  M = diag(τ_v², τ_w²)·T_c/Δt   (``tau_corr_s`` = T_c, see config)
Commands are a zero-order hold: ``predict(t, v, w)`` first integrates from the
state's stamp to t with the command in force, then makes (v, w) the command
from t on (call it when a command changes and on a timer). Steps longer than
``max_step_s`` are split.

Update — z = (h_I, u_I/h_I, l1/l_I) from features (h_I, u_I, l1, l2) and
Karel's pose R with covariance Σ_R (:mod:`.model`):
    ν = z − ẑ(μ, R),  R_eff = R_z + J_R Σ_R J_Rᵀ,  S = H Σ Hᵀ + R_eff,  d² = νᵀ S⁻¹ ν
    accepted if d² ≤ χ²₃(gate_prob); then the Joseph-form update, Σ symmetrized.
R_z is the pixel noise propagated to z at the measured features (``noise_mode =
"pixel"``) or fixed standard deviations (``"direct"``). J_R Σ_R J_Rᵀ treats
Karel's error as independent between detections; Karel's EKF error is in fact
slowly varying, so this is a conservative first-order account of it.

Initialization: the first valid detection of an uninitialized filter is
inverted geometrically (:mod:`.geometric`); Σ₀ from the first-order inversion
covariance with a prior N(0, σ_ψ²) on ψ (and ψ shrunk accordingly), plus
Karel's covariance through the composition Jacobians. The state's stamp is
then max(detection stamp, last command stamp).

Marker lost / re-acquisition: ``lost_for_s`` is the time from the last
accepted detection to the newest stamp seen; ``marker_lost`` is true once it
exceeds ``lost_timeout_s``, and stays true (latched) until
``reacquire_after_n`` detections in a row are accepted — after a long loss the
covariance is wide, so a stray first detection can pass the gate while the
estimate is still off. While lost, if ``reacquire_after_n`` detections in a row
are rejected by the gate and their geometric inversions all lie within
``reacquire_spread_m`` of their mean position, the filter re-initializes from
the newest of them (counted ``reinitialized``; this ends the loss).

Out-of-order detections (vision latency): as in Karel's EKF, inputs of the
last ``history_s`` are kept with the posterior after each; a detection older
than the state is applied at its stamp (rollback, predict to its stamp with
the command then in force, update, replay later inputs). Older than the buffer:
dropped (``dropped_stale``). A late command within the buffer is inserted in
time, older ones take effect now (``late_command``). Counters count first
applications; re-acquisition only happens on in-order detections.
"""

from __future__ import annotations

import logging
import math
from typing import NamedTuple

import numpy as np

from shared.geometry import wrap_scalar
from shared.history import Event, History
from shared.stats import chi2_ppf

from .config import HumanoidKFConfig
from .geometric import as_features, inversion_covariance, invert, measurement_noise, valid_features
from .model import MarkerMeasurement, relative_with_cov, world_pose, world_with_cov

log = logging.getLogger(__name__)
_I3 = np.eye(3)


class UpdateResult(NamedTuple):
    accepted: bool
    reason: str       # "accepted", "initialized", "reinitialized", "gate", "invalid", "depth", "stale"
    d2: float         # squared Mahalanobis distance (nan when not computed)
    replayed: int     # later inputs re-applied after a rollback


def unicycle(mu, v: float, w: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(μ', G, V) of one unicycle step."""
    x, y, th = mu
    c, s = math.cos(th), math.sin(th)
    mu2 = np.array([x + v * c * dt, y + v * s * dt, wrap_scalar(th + w * dt)])
    G = np.array([[1.0, 0.0, -v * s * dt], [0.0, 1.0, v * c * dt], [0.0, 0.0, 1.0]])
    V = np.array([[c * dt, 0.0], [s * dt, 0.0], [0.0, dt]])
    return mu2, G, V


class HumanoidKF:
    def __init__(self, config: HumanoidKFConfig | None = None, camera=None, marker=None):
        self.config = config or HumanoidKFConfig()
        self.config.validate()
        c = self.config
        self.mm = MarkerMeasurement(camera, marker)
        self.gate_d2 = chi2_ppf(c.gate_prob, 3)
        self.M_rate = np.diag([c.tau_v_mps ** 2, c.tau_w_radps ** 2]) * c.tau_corr_s
        self._hist = History(int(round(c.history_s * 1e9)))
        self._mu: np.ndarray | None = None
        self._Sigma: np.ndarray | None = None
        self._t: int | None = None            # stamp of the state (or of the last command, before init)
        self._cmd = (0.0, 0.0)
        self._newest: int | None = None
        self._last_accept: int | None = None
        self._rejected_run: list[np.ndarray] = []
        self._accepted_run = 0
        self._lost_episode = False
        self.counters = dict(predictions=0, updates=0, accepted=0, rejected_gate=0, rejected_invalid=0,
                             rejected_depth=0, dropped_stale=0, late_command=0, out_of_order=0,
                             replayed_events=0, initialized=0, reinitialized=0)

    # ----------------------------------------------------------------- state
    @property
    def initialized(self) -> bool:
        return self._mu is not None

    @property
    def mu(self) -> np.ndarray | None:
        return None if self._mu is None else self._mu.copy()

    @property
    def Sigma(self) -> np.ndarray | None:
        return None if self._Sigma is None else self._Sigma.copy()

    @property
    def command(self) -> tuple[float, float]:
        """The (v m/s, w rad/s) in force from the state's stamp on."""
        return self._cmd

    @property
    def stamp_ns(self) -> int | None:
        return self._t

    def relative(self, karel_pose) -> tuple[np.ndarray, np.ndarray]:
        """(d, e, ψ) and its covariance A_H Σ A_Hᵀ (Σ already holds Karel's share)."""
        if self._mu is None:
            raise RuntimeError("the humanoid filter is not initialized")
        return relative_with_cov(self._mu, self._Sigma, karel_pose, None, self.mm.D_C)

    def reset(self, stamp_ns: int, mu, Sigma) -> None:
        self._mu, self._Sigma = np.array(mu, dtype=float), np.array(Sigma, dtype=float)
        self._t = int(stamp_ns)
        self._newest = self._t if self._newest is None else max(self._newest, self._t)
        self._last_accept = self._t
        self._rejected_run.clear()
        self._accepted_run = 0
        self._lost_episode = False
        self._hist.reset(self._t, self._snapshot())

    def status(self, now_ns: int | None = None) -> dict:
        now = now_ns if now_ns is not None else self._newest
        if self._last_accept is None or now is None:
            lost_for = math.inf
        else:
            lost_for = max(0.0, (now - self._last_accept) * 1e-9)
        st = dict(self.counters)
        st.update(initialized=self.initialized, lost_for_s=lost_for,
                  marker_lost=(not self.initialized) or self._lost_episode
                  or lost_for > self.config.lost_timeout_s,
                  stamp_ns=self._t)
        return st

    # ---------------------------------------------------------------- inputs
    def predict(self, stamp_ns: int, v: float, w: float) -> None:
        """Integrate to ``stamp_ns`` with the command in force, then switch to (v m/s, w rad/s)."""
        if not (math.isfinite(v) and math.isfinite(w)):
            self.counters["rejected_invalid"] += 1
            return
        stamp_ns = int(stamp_ns)
        self._newest = stamp_ns if self._newest is None else max(self._newest, stamp_ns)
        if not self.initialized:
            self._t = stamp_ns if self._t is None else max(self._t, stamp_ns)
            self._cmd = (float(v), float(w))
            return
        self._process(Event(stamp_ns, "cmd", (float(v), float(w))))

    def update(self, stamp_ns: int, features, karel_pose, karel_cov=None) -> UpdateResult:
        """Correct with one detection: features (h_I px, u_I px, l1 px, l2 px) — a sequence or an
        object with those attributes — seen at ``stamp_ns`` from Karel's pose (x, y, θ) with
        covariance ``karel_cov`` (3×3; None: Karel's pose taken as exact)."""
        stamp_ns = int(stamp_ns)
        feat = as_features(features)
        karel = np.asarray(karel_pose, dtype=float)
        cov = None if karel_cov is None else np.asarray(karel_cov, dtype=float)
        if not valid_features(feat) or not np.all(np.isfinite(karel)):
            self.counters["rejected_invalid"] += 1
            return UpdateResult(False, "invalid", math.nan, 0)
        self._newest = stamp_ns if self._newest is None else max(self._newest, stamp_ns)
        if not self.initialized:
            self._initialize(stamp_ns if self._t is None else max(stamp_ns, self._t), feat, karel, cov)
            self.counters["initialized"] += 1
            return UpdateResult(True, "initialized", math.nan, 0)
        return self._process(Event(stamp_ns, "meas", (feat, karel, cov)))

    # -------------------------------------------------------------- internals
    def _snapshot(self):
        return self._mu.copy(), self._Sigma.copy(), self._cmd, self._t

    def _restore(self, snap) -> None:
        self._mu, self._Sigma, self._cmd, self._t = snap[0].copy(), snap[1].copy(), snap[2], snap[3]

    def _initialize(self, stamp_ns: int, feat, karel, karel_cov) -> None:
        mm, c = self.mm, self.config
        rel = invert(feat, mm)
        R_z = measurement_noise(feat, mm, c)
        psi_std = math.radians(c.init_psi_prior_std_deg)
        S_rel = inversion_covariance(rel, R_z, mm, psi_std)
        rel = rel - S_rel[:, 2] * (rel[2] / psi_std ** 2)     # MAP with the N(0, σ_ψ²) prior on ψ
        mu, Sigma = world_with_cov(rel, S_rel, karel, karel_cov if c.use_karel_covariance else None, mm.D_C)
        self.reset(stamp_ns, mu, Sigma)

    def _propagate_to(self, stamp_ns: int) -> None:
        v, w = self._cmd
        remaining = (stamp_ns - self._t) * 1e-9
        n = max(1, math.ceil(remaining / self.config.max_step_s - 1e-9))
        dt = remaining / n
        if dt > 0:
            for _ in range(n):
                self._mu, G, V = unicycle(self._mu, v, w, dt)
                P = G @ self._Sigma @ G.T + V @ (self.M_rate / dt) @ V.T
                self._Sigma = 0.5 * (P + P.T)
        self._t = max(self._t, stamp_ns)

    def _process(self, ev: Event) -> UpdateResult:
        hist = self._hist
        replayed = 0
        if ev.stamp_ns >= self._t:
            res = self._apply(ev, live=True, head=True)
            if res.reason == "reinitialized":
                return res
            ev.snapshot = self._snapshot()
            hist.append(ev)
        elif hist.is_stale(ev.stamp_ns):
            if ev.kind == "meas":
                self.counters["dropped_stale"] += 1
                return UpdateResult(False, "stale", math.nan, 0)
            self.counters["late_command"] += 1
            ev.stamp_ns = self._t
            res = self._apply(ev, live=True, head=True)
            ev.snapshot = self._snapshot()
            hist.append(ev)
        else:
            res, replayed = hist.insert_late(ev, lambda e, live: self._apply(e, live=live, head=False),
                                             self._snapshot, self._restore)
            self.counters["out_of_order"] += 1
            self.counters["replayed_events"] += replayed
        hist.prune()
        return res._replace(replayed=replayed)

    def _apply(self, ev: Event, live: bool, head: bool) -> UpdateResult:
        self._propagate_to(ev.stamp_ns)
        if ev.kind == "cmd":
            self._cmd = ev.payload
            if live:
                self.counters["predictions"] += 1
            return UpdateResult(True, "command", math.nan, 0)
        feat, karel, cov = ev.payload
        if live and (ev.stamp_ns - self._last_accept) * 1e-9 > self.config.lost_timeout_s:
            self._lost_episode = True
        res = self._correct(feat, karel, cov)
        if not live:
            return res
        self.counters["updates"] += 1
        if res.accepted:
            self.counters["accepted"] += 1
            self._last_accept = max(self._last_accept, ev.stamp_ns)
            self._rejected_run.clear()
            self._accepted_run += 1
            if self._accepted_run >= self.config.reacquire_after_n:
                self._lost_episode = False
            return res
        self._accepted_run = 0
        self.counters["rejected_" + res.reason] += 1
        if head:
            return self._maybe_reacquire(ev, feat, karel, cov, res)
        return res

    def _correct(self, feat, karel, karel_cov) -> UpdateResult:
        c = self.config
        depth = (self._mu[0] - karel[0]) * math.cos(karel[2]) + (self._mu[1] - karel[1]) * math.sin(karel[2])
        if depth - self.mm.D_C - abs(self.mm.b) < c.min_depth_m:     # d_m ≥ d − |b|
            return UpdateResult(False, "depth", math.nan, 0)
        z = self.mm.z_from_features(feat)
        z_hat, H, J_R = self.mm.predict(self._mu, karel)
        R = measurement_noise(feat, self.mm, c)
        if c.use_karel_covariance and karel_cov is not None:
            R = R + J_R @ karel_cov @ J_R.T
        Sigma = self._Sigma
        S = H @ Sigma @ H.T + R
        nu = z - z_hat
        d2 = float(nu @ np.linalg.solve(S, nu))
        if not d2 <= self.gate_d2:
            return UpdateResult(False, "gate", d2, 0)
        K = Sigma @ H.T @ np.linalg.inv(S)
        mu = self._mu + K @ nu
        mu[2] = wrap_scalar(mu[2])
        A = _I3 - K @ H
        P = A @ Sigma @ A.T + K @ R @ K.T
        self._mu, self._Sigma = mu, 0.5 * (P + P.T)
        return UpdateResult(True, "accepted", d2, 0)

    def _maybe_reacquire(self, ev: Event, feat, karel, cov, res: UpdateResult) -> UpdateResult:
        c = self.config
        self._rejected_run.append(world_pose(invert(feat, self.mm), karel, self.mm.D_C))
        self._rejected_run = self._rejected_run[-c.reacquire_after_n:]
        if not self._lost_episode or len(self._rejected_run) < c.reacquire_after_n:
            return res
        pts = np.array([p[:2] for p in self._rejected_run])
        spread = float(np.max(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))
        if spread > c.reacquire_spread_m:
            return res
        log.info("humanoid re-acquired after %.2f s: re-initializing from inversion",
                 (ev.stamp_ns - self._last_accept) * 1e-9)
        self._initialize(ev.stamp_ns, feat, karel, cov)
        self.counters["reinitialized"] += 1
        return UpdateResult(True, "reinitialized", res.d2, 0)
