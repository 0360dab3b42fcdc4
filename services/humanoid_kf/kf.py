"""The humanoid's Kalman filter (docs/thesis.md §6), fed directly by marker features.

State x = (x_r m, y_r m, θ_r rad, g_v, g_w), covariance P (5×5):
q = (x_r, y_r, θ_r) is the humanoid's centre and heading in Karel's body frame K
(x forward, y left, origin Karel's centre; q = K⁻¹ ⊕ H), K being Karel's pose
of the last input that carried one (``karel_pose``); g_v, g_w are the
humanoid's speed and turn gains (1 = the nominal gait). Stamps in integer
nanoseconds; the filter has no clock.

Filtering relative to Karel is what keeps it consistent: the marker measures
q alone, so no Karel error enters the update, and Karel's (slowly varying)
error is added once, at the output — never averaged away by many detections.

Prediction, humanoid step (commanded v m/s, w rad/s over Δt; c, s = cos θ_r, sin θ_r):
    x_r' = x_r + g_v v c Δt,  y_r' = y_r + g_v v s Δt,  θ_r' = θ_r + g_w w Δt,  g' = g
    F = I₅ + [∂ above]: F[0,2] = −g_v v s Δt, F[1,2] = g_v v c Δt, F[0,3] = v c Δt, F[1,3] = v s Δt, F[2,4] = w Δt
    V = ∂x'/∂(v̂, ŵ) = [[c Δt, 0], [s Δt, 0], [0, Δt], [0, 0], [0, 0]]
    P' = F P Fᵀ + V M Vᵀ + diag(0, 0, 0, σ_gv², σ_gw²)·Δt,   M = diag(τ_v², τ_w²)·T_c/Δt
    (τ = ``tau_*_stand`` instead while the motion is (0, 0): a standing humanoid's feet stay put;
    (v, w) is the motion in force, i.e. the command after its onset, see below)
Commands are a zero-order hold: ``predict(t, v, w)`` first integrates from the
state's stamp to t with the motion in force, then commands (v, w) from t on.
Steps longer than ``max_step_s`` are split.

Command onset (a toy obeys late): a command change at t keeps the motion in force
(v₀, w₀) until t_off = t + ``stop_delay_s``, stands until t_on = t + ``start_delay_s``
and moves with (v, w) from t_on (a newer change before that replaces the schedule).
Each switch instant t_s is uncertain, t_s + ε with ε ~ N(0, σ_δ²) (``onset_std_s``):
the switch moves x by (f_old − f_new)·ε, f = ẋ = (g_v v c, g_v v s, g_w w, 0, 0), so
    P ← P + σ_δ² b bᵀ,   b = f(v_old, w_old) − f(v_new, w_new)   at the switch.

Prediction, Karel step: an input carrying Karel's pose K_now moves the frame:
ΔK = K⁻¹ ⊕ K_now = (a, b, φ), then q' = ΔK⁻¹ ⊕ q, i.e.
    (x_r', y_r') = R(−φ)·((x_r, y_r) − (a, b)),   θ_r' = θ_r − φ
    F_K = blockdiag([[cos φ, sin φ, 0], [−sin φ, cos φ, 0], [0, 0, 1]], I₂)
    W = ∂x'/∂ΔK = [[−cos φ, −sin φ, y_r'], [sin φ, −cos φ, −x_r'], [0, 0, −1], 0, 0]
    P' = F_K P F_Kᵀ + W Q_K Wᵀ,  Q_K = diag(k_xy²|Δs|, k_xy²|Δs|, k_θθ²|φ| + k_θs²|Δs|),  |Δs| = ‖(a, b)‖
(exact whatever the order of the two steps: H' = H ⊕ u and K' = K ⊕ ΔK give
K'⁻¹ ⊕ H' = ΔK⁻¹ ⊕ q ⊕ u). Then K ← K_now.

Update — z = (h_I, u_I/h_I, l1/l_I) from features (h_I, u_I, l1, l2) (:mod:`.model`):
    ν = z − ẑ(q),  H = [∂z/∂q, 0₃ₓ₂],  S = H P Hᵀ + R_z,  d² = νᵀ S⁻¹ ν
    accepted if d² ≤ χ²₃(gate_prob); then the Joseph-form update, P symmetrized, gains
    clipped to [gain_min, gain_max]. R_z is the feature noise only (:func:`.model.measurement_noise`).

Output — world pose and covariance, with Karel's pose K and covariance Σ_K:
    H = K ⊕ q,  Σ_H = J_K Σ_K J_Kᵀ + J_q (P_qq + T Σ_cal T) J_qᵀ   (:func:`.model.world_from_body`)
and the relative pose (d, e, ψ) = (x_r − D_C, −y_r, θ_r) with T P_qq T + Σ_cal, T = diag(1, −1, 1),
Σ_cal = J_c Σ_c J_cᵀ the camera calibration's error (:meth:`.model.MarkerMeasurement.calibration_jacobian`):
a constant bias of every detection, like Karel's error added once, at the output (P itself,
``Sigma_q`` and the gate carry the feature noise only).

Initialization: the first valid detection of an uninitialized filter is
inverted geometrically with a prior N(0, σ_ψ²) on ψ (:func:`.model.initial_relative`);
gains N(1, σ_g²) (a re-initialization keeps the gains learnt so far). The
state's stamp is then max(detection stamp, last command stamp).

Marker lost / re-acquisition: ``lost_for_s`` is the time from the last
accepted detection to the newest stamp seen; ``marker_lost`` is true once it
exceeds ``lost_timeout_s``, and stays true (latched) until
``reacquire_after_n`` detections in a row are accepted. While lost, if
``reacquire_after_n`` detections in a row are rejected by the gate and their
geometric inversions (in the world, through each detection's Karel pose) all
lie within ``reacquire_spread_m`` of their mean position, the filter
re-initializes from the newest of them (counted ``reinitialized``).

Out-of-order inputs (vision latency): inputs of the last ``history_s`` are kept
with the posterior after each (:class:`shared.history.History`); a detection
older than the state is applied at its stamp (rollback, predict to its stamp,
Karel step to its Karel pose, update, replay later inputs). Older than the
buffer: dropped (``dropped_stale``). A late command within the buffer is
inserted in time, older ones take effect now (``late_command``). Counters count
first applications; re-acquisition only happens on in-order detections.
"""

from __future__ import annotations

import logging
import math
from typing import NamedTuple

import numpy as np

from shared.config import checked
from shared.geometry import relative as pose_between
from shared.geometry import wrap_scalar
from shared.history import Event, History
from shared.kalman import joseph_update
from shared.stats import chi2_ppf

from .config import HumanoidKFConfig
from .model import (
    T_BODY,
    MarkerMeasurement,
    as_features,
    body_from_rel,
    calibration_cov_rel,
    calibration_covariance,
    initial_relative,
    invert,
    measurement_noise,
    rel_from_body,
    valid_features,
    world_from_body,
    world_pose,
)

log = logging.getLogger(__name__)
_I5 = np.eye(5)


class UpdateResult(NamedTuple):
    accepted: bool
    reason: str       # "accepted", "initialized", "reinitialized", "gate", "invalid", "depth", "stale"
    d2: float         # squared Mahalanobis distance (nan when not computed)
    replayed: int     # later inputs re-applied after a rollback


def humanoid_step(x, v: float, w: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x', F, V) of one unicycle step of the humanoid with gains, in Karel's frame."""
    xr, yr, th, gv, gw = x
    c, s = math.cos(th), math.sin(th)
    x2 = np.array([xr + gv * v * c * dt, yr + gv * v * s * dt, wrap_scalar(th + gw * w * dt), gv, gw])
    F = _I5.copy()
    F[0, 2], F[1, 2] = -gv * v * s * dt, gv * v * c * dt
    F[0, 3], F[1, 3], F[2, 4] = v * c * dt, v * s * dt, w * dt
    V = np.array([[c * dt, 0.0], [s * dt, 0.0], [0.0, dt], [0.0, 0.0], [0.0, 0.0]])
    return x2, F, V


def karel_step(x, dK) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x', F_K, W) of moving the frame by Karel's increment ΔK = (a, b, φ): q' = ΔK⁻¹ ⊕ q."""
    a, b, phi = dK
    c, s = math.cos(phi), math.sin(phi)
    dx, dy = x[0] - a, x[1] - b
    xr, yr = c * dx + s * dy, -s * dx + c * dy
    x2 = np.array([xr, yr, wrap_scalar(x[2] - phi), x[3], x[4]])
    F = _I5.copy()
    F[0, 0], F[0, 1], F[1, 0], F[1, 1] = c, s, -s, c
    W = np.zeros((5, 3))
    W[0] = (-c, -s, yr)
    W[1] = (s, -c, -xr)
    W[2, 2] = -1.0
    return x2, F, W


def onset_jacobian(x, old, new) -> np.ndarray:
    """b = ∂x/∂(switch time) of a switch of the motion from ``old`` to ``new`` (v, w): f(old) − f(new)."""
    c, s = math.cos(x[2]), math.sin(x[2])
    dv, dw = old[0] - new[0], old[1] - new[1]
    return np.array([x[3] * dv * c, x[3] * dv * s, x[4] * dw, 0.0, 0.0])


def karel_step_noise(dK, config: HumanoidKFConfig) -> np.ndarray:
    """Q_K (3×3) of Karel's increment (a m, b m, φ rad), variance proportional to its size."""
    ds, dphi = math.hypot(dK[0], dK[1]), abs(dK[2])
    vxy = config.karel_step_xy_std_m_per_sqrt_m ** 2 * ds
    vth = config.karel_step_th_std_rad_per_sqrt_rad ** 2 * dphi + config.karel_step_th_std_rad_per_sqrt_m ** 2 * ds
    return np.diag([vxy, vxy, vth])


class HumanoidKF:
    def __init__(self, config: HumanoidKFConfig | None = None, camera=None, marker=None):
        self.config = config or HumanoidKFConfig()
        checked(self.config)
        c = self.config
        self.mm = MarkerMeasurement(camera, marker)
        self.gate_d2 = chi2_ppf(c.gate_prob, 3)
        self.M_rate = np.diag([c.tau_v_mps ** 2, c.tau_w_radps ** 2]) * c.tau_corr_s
        self.M_stand_rate = np.diag([c.tau_v_stand_mps ** 2, c.tau_w_stand_radps ** 2]) * c.tau_corr_s
        self.Q_gain_rate = np.diag([0.0, 0.0, 0.0, c.gain_v_rw_per_sqrt_s ** 2, c.gain_w_rw_per_sqrt_s ** 2])
        self.Sigma_c = calibration_covariance(c)
        self._calib = bool(np.any(self.Sigma_c > 0))
        self._hist = History(int(round(c.history_s * 1e9)))
        self._x: np.ndarray | None = None
        self._P: np.ndarray | None = None
        self._K: np.ndarray | None = None     # Karel's pose the state is relative to
        self._K_cov: np.ndarray | None = None
        self._t: int | None = None            # stamp of the state (or of the last command, before init)
        self._cmd = (0.0, 0.0)                # the last command given
        self._eff = (0.0, 0.0)                # the motion in force at the state's stamp (after onset)
        self._sched: tuple = ()               # the command's onset: ((t_ns, v, w), ...) to come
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
        return self._x is not None

    def _need(self) -> None:
        if self._x is None:
            raise RuntimeError("the humanoid filter is not initialized")

    @property
    def x(self) -> np.ndarray | None:
        """The full state (x_r, y_r, θ_r, g_v, g_w)."""
        return None if self._x is None else self._x.copy()

    @property
    def P(self) -> np.ndarray | None:
        return None if self._P is None else self._P.copy()

    @property
    def q(self) -> np.ndarray | None:
        """The humanoid's pose (x_r, y_r, θ_r) in Karel's body frame."""
        return None if self._x is None else self._x[:3].copy()

    @property
    def Sigma_q(self) -> np.ndarray | None:
        return None if self._P is None else self._P[:3, :3].copy()

    @property
    def gains(self) -> np.ndarray | None:
        """(g_v, g_w): the humanoid's speed and turn rate over the nominal gait's."""
        return None if self._x is None else self._x[3:].copy()

    @property
    def karel_pose(self) -> np.ndarray | None:
        """Karel's pose the state is relative to (the last one given)."""
        return None if self._K is None else self._K.copy()

    def world(self, karel_pose=None, karel_cov=None) -> tuple[np.ndarray, np.ndarray]:
        """World pose K ⊕ q and Σ_H = J_K Σ_K J_Kᵀ + J_q P_qq J_qᵀ; by default with the last Karel
        pose and covariance given (Σ_K left out if ``use_karel_covariance`` is off)."""
        self._need()
        if karel_pose is None:
            karel_pose, karel_cov = self._K, self._K_cov
        cov = karel_cov if self.config.use_karel_covariance else None
        S_q = self._P[:3, :3] + T_BODY @ self.calibration_cov() @ T_BODY
        return world_from_body(self._x[:3], S_q, np.asarray(karel_pose, float), cov)

    def calibration_cov(self) -> np.ndarray:
        """J_c Σ_c J_cᵀ in (d, e, ψ) at the current estimate: the camera calibration's share of the
        output covariance (zero with the calib_* tolerances at 0)."""
        self._need()
        if not self._calib:
            return np.zeros((3, 3))
        return calibration_cov_rel(rel_from_body(self._x[:3], self.mm.D_C), self.mm, self.Sigma_c)

    @property
    def mu(self) -> np.ndarray | None:
        """World pose (x_H, y_H, θ_H) through the last Karel pose given."""
        return None if self._x is None else self.world()[0]

    @property
    def Sigma(self) -> np.ndarray | None:
        return None if self._x is None else self.world()[1]

    @property
    def command(self) -> tuple[float, float]:
        """The last (v m/s, w rad/s) commanded (what the humanoid does once its onset is over)."""
        return self._cmd

    @property
    def motion(self) -> tuple[float, float]:
        """The (v m/s, w rad/s) the filter takes the humanoid to be doing at the state's stamp."""
        return self._eff

    @property
    def stamp_ns(self) -> int | None:
        return self._t

    def relative(self, karel_pose=None) -> tuple[np.ndarray, np.ndarray]:
        """(d, e, ψ) in Karel's camera frame and its covariance T P_qq Tᵀ + J_c Σ_c J_cᵀ (the camera
        calibration's; no Karel term: the relative estimate does not depend on Karel's world pose;
        the argument is ignored)."""
        self._need()
        S = T_BODY @ self._P[:3, :3] @ T_BODY + self.calibration_cov()
        return rel_from_body(self._x[:3], self.mm.D_C), 0.5 * (S + S.T)

    def reset(self, stamp_ns: int, q, Sigma_q, karel_pose=(0.0, 0.0, 0.0), karel_cov=None,
              gains=(1.0, 1.0), gains_cov=None) -> None:
        """Set the state: q (3) and Σ_q in the frame of ``karel_pose``; gains and their covariance."""
        c = self.config
        x = np.concatenate([np.asarray(q, dtype=float), np.asarray(gains, dtype=float)])
        P = np.zeros((5, 5))
        P[:3, :3] = Sigma_q
        P[3:, 3:] = (np.diag([c.gain_v_init_std ** 2, c.gain_w_init_std ** 2]) if gains_cov is None
                     else gains_cov)
        self._x, self._P = x, P
        self._K = np.array(karel_pose, dtype=float)
        self._K_cov = None if karel_cov is None else np.array(karel_cov, dtype=float)
        self._t = int(stamp_ns)
        while self._sched and self._sched[0][0] <= self._t:      # onsets before the new state: done
            self._eff, self._sched = self._sched[0][1:], self._sched[1:]
        self._newest = self._t if self._newest is None else max(self._newest, self._t)
        self._last_accept = self._t
        self._rejected_run.clear()
        self._accepted_run = 0
        self._lost_episode = False
        self._hist.reset(self._t, self._snapshot())

    def saved(self) -> dict | None:
        """What a restarted filter resumes from (:meth:`resume`): the state and its covariance, Karel's pose
        they are relative to, and the command and motion in force; None before the first fix."""
        if self._x is None:
            return None
        return {"stamp_ns": self._t, "x": self._x.tolist(), "P": self._P.tolist(), "karel": self._K.tolist(),
                "karel_cov": None if self._K_cov is None else self._K_cov.tolist(),
                "command": list(self._cmd), "motion": list(self._eff), "sched": [list(s) for s in self._sched]}

    def resume(self, saved: dict) -> None:
        """Go on from what a previous process's filter :meth:`saved` (the next input predicts across the gap)."""
        x, P = np.asarray(saved["x"], dtype=float), np.asarray(saved["P"], dtype=float)
        self.reset(saved["stamp_ns"], x[:3], P[:3, :3], saved["karel"], saved["karel_cov"], x[3:], P[3:, 3:])
        self._P = P.copy()                                   # with the cross-covariances
        self._cmd, self._eff = tuple(saved["command"]), tuple(saved["motion"])
        self._sched = tuple(tuple(s) for s in saved["sched"])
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
        if self.initialized:
            st.update(gain_v=float(self._x[3]), gain_w=float(self._x[4]))
        return st

    # ---------------------------------------------------------------- inputs
    def predict(self, stamp_ns: int, v: float, w: float, karel_pose=None, karel_cov=None) -> None:
        """Integrate to ``stamp_ns`` with the command in force, then switch to (v m/s, w rad/s).

        With ``karel_pose`` (Karel's pose at ``stamp_ns``, covariance ``karel_cov``) the frame
        also follows Karel's motion since the last pose given."""
        if not (math.isfinite(v) and math.isfinite(w)):
            self.counters["rejected_invalid"] += 1
            return
        karel, cov = self._karel_args(karel_pose, karel_cov)
        if karel_pose is not None and karel is None:
            self.counters["rejected_invalid"] += 1
            return
        stamp_ns = int(stamp_ns)
        self._newest = stamp_ns if self._newest is None else max(self._newest, stamp_ns)
        if not self.initialized:
            self._t = stamp_ns if self._t is None else max(self._t, stamp_ns)
            self._command(stamp_ns, float(v), float(w))
            return
        self._process(Event(stamp_ns, "cmd", (float(v), float(w), karel, cov)))

    def update(self, stamp_ns: int, features, karel_pose, karel_cov=None) -> UpdateResult:
        """Correct with one detection: features (h_I px, u_I px, l1 px, l2 px) — a sequence or an
        object with those attributes — seen at ``stamp_ns`` from Karel's pose (x, y, θ) with
        covariance ``karel_cov`` (3×3; None: Karel's pose taken as exact at the output)."""
        stamp_ns = int(stamp_ns)
        feat = as_features(features)
        karel, cov = self._karel_args(karel_pose, karel_cov)
        if not valid_features(feat) or karel is None:
            self.counters["rejected_invalid"] += 1
            return UpdateResult(False, "invalid", math.nan, 0)
        self._newest = stamp_ns if self._newest is None else max(self._newest, stamp_ns)
        if not self.initialized:
            self._initialize(stamp_ns if self._t is None else max(stamp_ns, self._t), feat, karel, cov)
            self.counters["initialized"] += 1
            return UpdateResult(True, "initialized", math.nan, 0)
        return self._process(Event(stamp_ns, "meas", (feat, karel, cov)))

    # -------------------------------------------------------------- internals
    @staticmethod
    def _karel_args(karel_pose, karel_cov):
        if karel_pose is None:
            return None, None
        karel = np.array(karel_pose, dtype=float).reshape(-1)
        if karel.shape != (3,) or not np.all(np.isfinite(karel)):
            return None, None
        return karel, None if karel_cov is None else np.array(karel_cov, dtype=float)

    def _snapshot(self):
        return self._x.copy(), self._P.copy(), self._cmd, self._t, self._K, self._K_cov, self._eff, self._sched

    def _restore(self, snap) -> None:
        self._x, self._P = snap[0].copy(), snap[1].copy()
        self._cmd, self._t, self._K, self._K_cov, self._eff, self._sched = snap[2:]

    def _initialize(self, stamp_ns: int, feat, karel, karel_cov) -> None:
        rel, S_rel = initial_relative(feat, self.mm, self.config)
        q, S_q = body_from_rel(rel, self.mm.D_C), T_BODY @ S_rel @ T_BODY
        if self._x is None:
            self.reset(stamp_ns, q, S_q, karel, karel_cov)
        else:                                  # re-initialization keeps the gains learnt so far
            self.reset(stamp_ns, q, S_q, karel, karel_cov, self._x[3:].copy(), self._P[3:, 3:].copy())

    def _command(self, stamp_ns: int, v: float, w: float) -> None:
        """A command change at ``stamp_ns``: the motion in force until t_off, standing, (v, w) from t_on."""
        if (v, w) == self._cmd:
            return                                  # a repeat changes nothing
        c = self.config
        t_off = stamp_ns + int(round(c.stop_delay_s * 1e9))
        t_on = stamp_ns + int(round(c.start_delay_s * 1e9))
        self._cmd = (v, w)
        self._sched = ((t_on, v, w),) if t_on == t_off else ((t_off, 0.0, 0.0), (t_on, v, w))

    def _switch(self, new) -> None:
        """The motion switches to ``new`` now, at an instant uncertain by σ_δ: P += σ_δ² b bᵀ."""
        if new != self._eff and self.config.onset_std_s > 0:
            b = onset_jacobian(self._x, self._eff, new)
            self._P = self._P + self.config.onset_std_s ** 2 * np.outer(b, b)
        self._eff = new

    def _propagate_to(self, stamp_ns: int) -> None:
        """Integrate to ``stamp_ns``, switching the motion at the onsets due on the way."""
        while self._sched and self._sched[0][0] <= stamp_ns:
            self._integrate_to(self._sched[0][0])
            self._switch(self._sched[0][1:])
            self._sched = self._sched[1:]
        self._integrate_to(stamp_ns)

    def _integrate_to(self, stamp_ns: int) -> None:
        v, w = self._eff
        remaining = (stamp_ns - self._t) * 1e-9
        n = max(1, math.ceil(remaining / self.config.max_step_s - 1e-9))
        dt = remaining / n
        if dt > 0:
            M = (self.M_rate if (v != 0.0 or w != 0.0) else self.M_stand_rate) / dt
            for _ in range(n):
                self._x, F, V = humanoid_step(self._x, v, w, dt)
                P = F @ self._P @ F.T + V @ M @ V.T + self.Q_gain_rate * dt
                self._P = 0.5 * (P + P.T)
        self._t = max(self._t, stamp_ns)

    def _follow_karel(self, karel, karel_cov) -> None:
        """The Karel step: move the state's frame to Karel's pose ``karel``."""
        if karel is None:
            return
        dK = pose_between(self._K, karel)
        if dK[0] != 0.0 or dK[1] != 0.0 or dK[2] != 0.0:
            self._x, F, W = karel_step(self._x, dK)
            P = F @ self._P @ F.T + W @ karel_step_noise(dK, self.config) @ W.T
            self._P = 0.5 * (P + P.T)
        self._K, self._K_cov = karel, karel_cov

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
            v, w, karel, cov = ev.payload
            self._follow_karel(karel, cov)
            self._command(ev.stamp_ns, v, w)
            self._propagate_to(ev.stamp_ns)     # an onset without delay switches now
            if live:
                self.counters["predictions"] += 1
            return UpdateResult(True, "command", math.nan, 0)
        feat, karel, cov = ev.payload
        self._follow_karel(karel, cov)
        if live and (ev.stamp_ns - self._last_accept) * 1e-9 > self.config.lost_timeout_s:
            self._lost_episode = True
        res = self._correct(feat)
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

    def _correct(self, feat) -> UpdateResult:
        c = self.config
        if self._x[0] - self.mm.D_C - abs(self.mm.b) < c.min_depth_m:     # d_m ≥ d − |b|
            return UpdateResult(False, "depth", math.nan, 0)
        z = self.mm.z_from_features(feat)
        z_hat, H_q = self.mm.predict_body(self._x[:3])
        H = np.zeros((3, 5))
        H[:, :3] = H_q
        R = measurement_noise(feat, self.mm, c)
        P = self._P
        S = H @ P @ H.T + R
        nu = z - z_hat
        d2 = float(nu @ np.linalg.solve(S, nu))
        if not d2 <= self.gate_d2:
            return UpdateResult(False, "gate", d2, 0)
        K = P @ H.T @ np.linalg.inv(S)
        x = self._x + K @ nu
        x[2] = wrap_scalar(x[2])
        x[3] = min(c.gain_max, max(c.gain_min, x[3]))
        x[4] = min(c.gain_max, max(c.gain_min, x[4]))
        self._x, self._P = x, joseph_update(P, K, H, R)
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
