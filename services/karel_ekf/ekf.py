"""Karel's EKF (docs/thesis.md §4): wheel-odometry prediction, floor-line updates.

State μ = (x m, y m, θ rad) of Karel's centre in the world frame W (θ CCW from
+x, wrapped to [−π, π)), covariance Σ (3×3, m², m·rad, rad²); with
calibration states, b (n_b) after it and P over (μ, b). Stamps are
integer nanoseconds from the messages; the filter has no clock.

Prediction (per wheel sample, :mod:`.odometry`):
    μ̄ = g(μ, Δθ_d, Δθ_e),  Σ̄ = G Σ Gᵀ + V (s·M) Vᵀ      (s = ``noise_scale``)
Update (per detected line z = (ρ, α) in Karel's frame, :mod:`.lines`):
    associate z to the grid line with the smallest d² = νᵀ S⁻¹ ν, gate d² ≤ χ²₂(p),
    K = Σ̄ Hᵀ S⁻¹,  μ = μ̄ + K ν,  Σ = (I − K H) Σ̄ (I − K H)ᵀ + K R Kᵀ  (Joseph),
    then Σ ← (Σ + Σᵀ)/2. Several lines in one call are applied one after the
    other, each associated against the state left by the previous one; a grid
    line matched twice in one call is used once (the repeat counts as
    ``rejected_duplicate``).

Time and out-of-order policy. A wheel sample stamped t carries the motion
over (t_prev, t]; the state's stamp is the stamp of the newest input applied.
Every input is kept for ``history_s`` (newest stamp minus history_s) with the
posterior after it (:class:`~shared.history.History`):

- an input stamped at or after the state's stamp is applied at once;
- lines stamped older than the state are applied at the last state at or
  before their stamp — the filter rolls back to it, applies the update and
  re-applies every later input (odometry and other line updates, with fresh
  association). The result equals an in-order run on the same stamps;
- lines stamped between two wheel samples t_k < t < t_k+1 are applied at the
  pose at t: once wheel samples flow (one was applied since the last reset),
  they wait (``pending``, part of the state) until the sample
  stamped t_k+1 arrives, whose increments u are split at f = (t − t_k)/(t_k+1 − t_k):
  the part f·u (noise f·M(u)), the line update, then (1 − f)·u (noise
  (1 − f)·M(u)). In order or late, the same events meet the same state, so
  the answer is the same bit for bit; a line stamped at a sample's stamp is
  applied at that sample's state;
- lines older than the buffer are dropped and counted (``dropped_stale``);
- a wheel sample older than the buffer is applied at the current state (the
  motion really happened; counted ``late_odometry``), a late one within the
  buffer is inserted in time and the later inputs replayed.

Measurement noise and the calibration states. With R given per line
(vision's covariance of the fit, ``measured``) the camera's calibration enters
by ``calibration_states`` (docs/estimators.md §2–3):

- "consider" / "estimate": the state is augmented with the calibration errors
  b = (δpitch rad, δheight m, δt s) (assumed − true pitch, assumed − true
  height, true capture time − stamp), constant over a run, prior N(0,
  diag(σ_θ², σ_h², σ_t²)) from ``calib_pitch_std_deg``, ``calib_height_std_m``,
  ``stamp_std_ms``; then the further camera errors whose σ > 0 (yaw, roll,
  lateral offset, principal point cx and cy, focal length: ``calib_*_std_*``,
  ``calibration_names``). A line is z = h(pose) + C b + v, C = [J_θ J_h J_t …]
  (:func:`~.lines.camera_jacobians`), R = R_vision + diag(σ_ρ0², σ_α0²);
  H_f = [H C], S = H_f P H_fᵀ + R (association, gate and ambiguity test).
  The prediction carries Σ_pb ← G Σ_pb. "consider" (Schmidt–Kalman) zeroes
  the gain's rows of b: b stays 0 with its prior covariance, the pose's
  covariance stays honest; "estimate" corrects b too (with a random walk of
  ``calib_random_walk_frac_per_sqrt_s`` of its prior σ per √s);
- "off": the three errors as white noise, the floor of
  :func:`~.lines.calibration_noise` added to each R.

``mu``/``Sigma`` are the pose's part; ``calibration`` gives (b, Σ_bb). With
R None the configured diag(σ_ρ², σ_α²) is the whole R (no calibration term).
Association rejects a detection
whose nearest grid line is gated out (``rejected_gate``) or whose
second-nearest lies inside χ²₂(``ambiguity_prob``) (``rejected_ambiguous``):
a biased far line is never pulled onto the neighbouring grid line.

Counters count first applications; replays re-run association silently.
Non-finite inputs are dropped and counted (``rejected_invalid``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from shared.config import checked
from shared.geometry import wrap_scalar
from shared.history import Event, History
from shared.kalman import joseph_update
from shared.models import CameraModel, FloorGrid, KarelModel
from shared.stats import chi2_ppf

from .config import KarelEKFConfig
from .lines import CAMERA_ERRORS, CameraGeometry, LineMap, camera_jacobians, normalize_line
from .odometry import ArcOdometry

log = logging.getLogger(__name__)

class LineUpdateResult(NamedTuple):
    accepted: int   # detections used to correct the pose
    rejected: int   # outside the gate, ambiguous or duplicate matches
    dropped: int    # too old for the history buffer, or invalid
    replayed: int   # later inputs re-applied after a rollback
    pending: int = 0  # stamped after the newest wheel sample: applied when the sample spanning it arrives


@dataclass(eq=False)
class _Lines:
    """One line message: detections (N, 2), their R (N, 2, 2), whether R was measured (add the floor)."""
    z: np.ndarray
    R: np.ndarray
    measured: bool
    counted: bool = False                       # its first application has been counted
    result: LineUpdateResult | None = None      # outcome of its latest application


def as_line_array(lines) -> np.ndarray:
    """(N, 2) array of detections (ρ, α), normalized to ρ ≥ 0."""
    arr = np.asarray(lines, dtype=float).reshape(-1, 2)
    out = np.empty_like(arr)
    for i, (rho, alpha) in enumerate(arr):
        out[i] = normalize_line(rho, alpha)
    return out


def as_noise_array(R, n: int, default: np.ndarray) -> np.ndarray:
    """R given as None (config default), one 2×2, or (N, 2, 2) -> (N, 2, 2)."""
    if R is None:
        R = default
    R = np.asarray(R, dtype=float)
    if R.shape == (2, 2):
        return np.broadcast_to(R, (n, 2, 2))
    if R.shape != (n, 2, 2):
        raise ValueError(f"R must be 2x2 or ({n}, 2, 2), got {R.shape}")
    return R


def _covariances(R) -> bool:
    """Whether ``R`` (2×2 or N×2×2) holds covariances: finite, symmetric, positive definite."""
    R = np.asarray(R, float).reshape(-1, 2, 2)
    if not np.all(np.isfinite(R)):
        return False
    a, b, c, d = R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1]
    with np.errstate(over="ignore", invalid="ignore"):
        return bool(np.all((a > 0) & (d > 0) & (np.abs(b - c) <= 1e-9 * (np.abs(a) + np.abs(d)))
                           & (a * d - b * c > 0)))


class KarelEKF:
    """EKF on Karel's pose.

    ``grid``: a :class:`shared.models.FloorGrid` (default: the default grid) or a
    list of world lines (β rad, c m); ``karel``: wheel geometry (default model).
    """

    def __init__(self, config: KarelEKFConfig | None = None, grid=None, karel: KarelModel | None = None,
                 camera: CameraModel | None = None):
        self.config = config or KarelEKFConfig()
        checked(self.config)
        karel = karel or KarelModel()
        self.camera = camera or CameraModel()
        c = self.config
        self.odo = ArcOdometry.from_model(karel, c.alpha_right, c.alpha_left, c.wheel_std_floor_rad,
                                          c.wheel_var_per_rad)
        self.map = LineMap(grid if grid is not None else FloorGrid())
        self.R_default = c.line_R
        self.gate_d2 = chi2_ppf(c.gate_prob, 2)
        self.ambiguity_d2 = chi2_ppf(c.ambiguity_prob, 2)
        self.mode = c.calibration_states
        # calibration errors b: pitch, height, stamp, then the further camera errors whose σ > 0
        self._geom = CameraGeometry.from_camera(self.camera)
        extra = c.camera_error_std(self.camera.focal_px)
        self._extra = tuple(k for k in CAMERA_ERRORS if k in extra)
        self._geo_names = ("pitch", "height") + self._extra
        self.calibration_names = ("pitch", "height", "stamp") + self._extra
        prior = np.concatenate([c.calibration_prior_std, [extra[k] for k in self._extra]])
        self._prior = prior
        self._nb = 0 if self.mode == "off" else len(prior)   # calibration states b after the pose
        self._Pbb0 = np.diag(prior ** 2)
        self._q_b = (c.calib_random_walk_frac_per_sqrt_s * prior) ** 2 if self.mode == "estimate" else None
        self._mu = c.initial_mu.copy()
        self._b = np.zeros(self._nb)
        self._P = self._full(c.initial_Sigma.copy())
        self._t_ns: int | None = None          # stamp of the kinematic state (last wheel sample or reset)
        self._rate: tuple[float, float] | None = None   # (v m/s, ω rad/s) of the last wheel sample; None: none yet
        self._pending: tuple[tuple[int, _Lines], ...] = ()
        self._travel = (0.0, 0.0)              # wheel odometry's distance and turn so far (m, rad, both unsigned)
        self._fused: dict[int, tuple[float, float, int]] = {}   # grid line -> travel and stamp at its last fusion
        self._hist = History(int(round(c.history_s * 1e9)))
        self.counters = dict(predictions=0, updates=0, accepted=0, rejected_gate=0, rejected_ambiguous=0,
                             rejected_duplicate=0, dropped_stale=0, late_odometry=0, out_of_order=0,
                             replayed_events=0, rejected_invalid=0, skipped_same_view=0)

    # ----------------------------------------------------------------- state
    @property
    def mu(self) -> np.ndarray:
        return self._mu.copy()

    @property
    def Sigma(self) -> np.ndarray:
        """Covariance of the pose (3×3; the calibration states' part excluded)."""
        return self._P[:3, :3].copy()

    @property
    def calibration(self) -> tuple[np.ndarray, np.ndarray]:
        """(b, Σ_bb): the calibration errors (δpitch rad, δheight m, δt s, then the further ones of
        ``calibration_names``: yaw, roll rad, lateral m, cx, cy, focal px) and their covariance.

        b = (assumed − true pitch, assumed − true height, true capture time − stamp);
        zeros and the prior in "consider" mode (not estimated), empty with "off".
        """
        return self._b.copy(), self._P[3:, 3:].copy()

    @property
    def stamp_ns(self) -> int | None:
        return self._hist.newest_stamp_ns

    def reset(self, stamp_ns: int, mu, Sigma) -> None:
        """Set the state at ``stamp_ns`` and forget the history."""
        self._mu = np.array(mu, dtype=float)
        self._mu[2] = wrap_scalar(self._mu[2])
        # the calibration states keep what was learnt; the new pose is uncorrelated with them
        Pbb = self._P[3:, 3:].copy()
        self._P = self._full(np.array(Sigma, dtype=float))
        self._P[3:, 3:] = Pbb
        self._t_ns, self._rate, self._pending = int(stamp_ns), None, ()
        self._fused = {}
        self._hist.reset(int(stamp_ns), self._snapshot())

    def status(self) -> dict:
        st = dict(self.counters)
        st.update(stamp_ns=self.stamp_ns, pending_lines=sum(len(p[1].z) for p in self._pending),
                  trace_xy_m2=float(self._P[0, 0] + self._P[1, 1]),
                  std_theta_deg=math.degrees(math.sqrt(max(self._P[2, 2], 0.0))))
        if self._nb:
            sd = np.sqrt(np.maximum(np.diag(self._P)[3:], 0.0))
            st.update(calib_pitch_deg=math.degrees(self._b[0]), calib_pitch_std_deg=math.degrees(sd[0]),
                      calib_height_m=float(self._b[1]), calib_height_std_m=float(sd[1]),
                      calib_dt_ms=float(self._b[2] * 1e3), calib_dt_std_ms=float(sd[2] * 1e3))
            for i, name in enumerate(self._extra, start=3):
                unit, key = ((math.degrees, f"calib_{name}_deg") if name in ("yaw", "roll") else
                             (float, f"calib_{name}_m") if name == "lateral" else (float, f"calib_{name}_px"))
                st.update({key: unit(self._b[i]), key.replace("calib_", "calib_std_"): unit(sd[i])})
        return st

    # ---------------------------------------------------------------- inputs
    def predict(self, stamp_ns: int, dtheta_r: float, dtheta_l: float, noise_scale: float = 1.0) -> None:
        """Apply one wheel sample: increments (rad) over the interval ending at ``stamp_ns``."""
        if not (math.isfinite(dtheta_r) and math.isfinite(dtheta_l) and noise_scale > 0):
            self.counters["rejected_invalid"] += 1
            log.warning("dropping invalid wheel sample (%r, %r, scale %r)", dtheta_r, dtheta_l, noise_scale)
            return
        self._process(Event(int(stamp_ns), "odom", (float(dtheta_r), float(dtheta_l), float(noise_scale))))

    def update_lines(self, stamp_ns: int, lines, R=None) -> LineUpdateResult:
        """Correct with detected lines [(ρ m, α rad)] in Karel's frame, seen at ``stamp_ns``.

        ``R``: None (config default, the whole R), or the measured covariance —
        one 2×2 for all or one 2×2 per line (m², rad²) — to which the
        calibration floor is added. A message stamped after the newest wheel
        sample waits for the sample spanning its stamp (``pending`` in the result).
        """
        z = as_line_array(lines)
        if not np.all(np.isfinite(z)) or (R is not None and not _covariances(R)):
            self.counters["rejected_invalid"] += len(z)
            log.warning("dropping %d line detections with non-finite values or a covariance that is not one",
                        len(z))
            return LineUpdateResult(0, 0, len(z), 0)
        payload = _Lines(z, as_noise_array(R, len(z), self.R_default), R is not None)
        res = self._process(Event(int(stamp_ns), "lines", payload))
        if payload.result is not None and res.dropped == 0:   # applied (maybe during the replay)
            return payload.result._replace(replayed=res.replayed)
        return res

    def calibration_floor(self, z) -> np.ndarray:
        """R_floor (2×2) of detection z = (ρ, α) at the current motion, the calibration errors taken
        as white noise (docs/estimators.md §2; the R of ``calibration_states = "off"``)."""
        c = self.config
        C = self.calibration_columns(z)
        return (np.diag([c.line_min_rho_std_m ** 2, math.radians(c.line_min_alpha_std_deg) ** 2])
                + (C * self._prior ** 2) @ C.T)

    # -------------------------------------------------------------- internals
    def calibration_columns(self, z) -> np.ndarray:
        """C (2×n_b) = [J_θ J_h J_t J_extra…] of detection z at the current motion: z ≈ h(pose) + C b
        (columns in the order of ``calibration_names``; :func:`~.lines.camera_jacobians`)."""
        v, w = self._rate or (0.0, 0.0)
        G = camera_jacobians(z, self._geom, self._geo_names)
        C = np.empty((2, G.shape[1] + 1))
        C[:, :2] = G[:, :2]
        C[:, 2] = (-v * math.cos(z[1]), -w)
        C[:, 3:] = G[:, 2:]
        return C

    def _full(self, Sigma: np.ndarray) -> np.ndarray:
        """The (3 + n_b)² covariance with pose block ``Sigma``, the calibration prior and no correlation."""
        if not self._nb:
            return Sigma
        P = np.zeros((3 + self._nb, 3 + self._nb))
        P[:3, :3] = Sigma
        P[3:, 3:] = self._Pbb0
        return P

    def _snapshot(self):
        return (self._mu.copy(), self._P.copy(), self._t_ns, self._rate, self._pending, self._b.copy(),
                self._travel, dict(self._fused))

    def _restore(self, snap) -> None:
        self._mu, self._P = snap[0].copy(), snap[1].copy()
        self._t_ns, self._rate, self._pending = snap[2], snap[3], snap[4]
        self._b = snap[5].copy()
        self._travel, self._fused = snap[6], dict(snap[7])

    def _propagate(self, dr: float, dl: float, scale: float, fraction: float, span_ns: int) -> None:
        """The part ``fraction`` of a wheel sample over ``span_ns``: pose as :meth:`ArcOdometry.propagate`,
        cross-covariance Σ_pb ← G Σ_pb, Σ_bb + random walk ("estimate")."""
        dL, dth = self.odo.body(dr, dl)
        self._travel = (self._travel[0] + abs(dL) * fraction, self._travel[1] + abs(dth) * fraction)
        if not self._nb:
            self._mu, self._P = self.odo.propagate(self._mu, self._P, dr, dl, scale, fraction)
            return
        odo, P = self.odo, self._P
        G, V = odo.jacobians(self._mu, dr * fraction, dl * fraction)
        M = odo.noise(dr, dl, scale) * fraction
        Spp = G @ P[:3, :3] @ G.T + V @ M @ V.T
        out = np.empty_like(P)
        out[:3, :3] = 0.5 * (Spp + Spp.T)
        out[:3, 3:] = G @ P[:3, 3:]
        out[3:, :3] = out[:3, 3:].T
        out[3:, 3:] = P[3:, 3:]
        if self._q_b is not None and span_ns > 0:
            out[3:, 3:] += np.diag(self._q_b * (span_ns * 1e-9 * fraction))
        self._mu, self._P = odo.g(self._mu, dr * fraction, dl * fraction), out

    def _process(self, ev: Event) -> LineUpdateResult:
        hist = self._hist
        if hist.base_stamp_ns is None:
            self._t_ns = ev.stamp_ns
            hist.reset(ev.stamp_ns, self._snapshot())
        replayed = 0
        if ev.stamp_ns >= hist.newest_stamp_ns:
            res = self._apply(ev, live=True)
            ev.snapshot = self._snapshot()
            hist.append(ev)
        elif hist.is_stale(ev.stamp_ns):
            if ev.kind == "lines":
                n = len(ev.payload.z)
                self.counters["dropped_stale"] += n
                log.info("dropping %d lines %.3f s older than the state", n,
                         (hist.newest_stamp_ns - ev.stamp_ns) * 1e-9)
                return LineUpdateResult(0, 0, n, 0)
            self.counters["late_odometry"] += 1
            ev.stamp_ns = hist.newest_stamp_ns           # apply the motion now
            res = self._apply(ev, live=True)
            ev.snapshot = self._snapshot()
            hist.append(ev)
        else:
            res, replayed = hist.insert_late(ev, lambda e, live: self._apply(e, live=live), self._snapshot,
                                             self._restore)
            self.counters["out_of_order"] += 1
            self.counters["replayed_events"] += replayed
        hist.prune()
        return res._replace(replayed=replayed)

    def _apply(self, ev: Event, live: bool) -> LineUpdateResult:
        if ev.kind == "odom":
            self._apply_odometry(ev.stamp_ns, *ev.payload)
            if live:
                self.counters["predictions"] += 1
            return LineUpdateResult(0, 0, 0, 0)
        lines: _Lines = ev.payload
        if self._rate is not None and ev.stamp_ns > self._t_ns:     # ahead of running wheels: wait for them
            self._pending = self._pending + ((ev.stamp_ns, lines),)
            return LineUpdateResult(0, 0, 0, 0, len(lines.z))
        return self._apply_lines(lines)

    def _apply_odometry(self, stamp_ns: int, dr: float, dl: float, scale: float) -> None:
        """One wheel sample over (t_state, stamp]; pending lines inside it at the interpolated pose."""
        t0 = self._t_ns if self._t_ns is not None else stamp_ns
        span = stamp_ns - t0
        if span > 0:
            dL, dth = self.odo.body(dr, dl)
            self._rate = (dL / (span * 1e-9), dth / (span * 1e-9))
        elif self._rate is None:
            self._rate = (0.0, 0.0)
        done, waiting = 0.0, []
        for t_line, lines in self._pending:
            if t_line > stamp_ns:
                waiting.append((t_line, lines))
                continue
            f = (t_line - t0) / span if span > 0 else 1.0
            if f > done:
                self._propagate(dr, dl, scale, f - done, span)
                done = f
            self._t_ns = t_line
            self._apply_lines(lines)
        if done < 1.0:
            self._propagate(dr, dl, scale, 1.0 - done, span)
        self._t_ns = max(stamp_ns, t0)
        self._pending = tuple(waiting)

    def _apply_lines(self, lines: _Lines) -> LineUpdateResult:
        acc, gated, ambiguous, dup, same = self._correct(lines)
        if not lines.counted:
            lines.counted = True
            self.counters["updates"] += 1
            self.counters["accepted"] += acc
            self.counters["rejected_gate"] += gated
            self.counters["rejected_ambiguous"] += ambiguous
            self.counters["rejected_duplicate"] += dup
            self.counters["skipped_same_view"] += same
        lines.result = LineUpdateResult(acc, gated + ambiguous + dup, 0, 0)
        return lines.result

    def _associate(self, lines: _Lines, zi: np.ndarray, R: np.ndarray):
        """The map line nearest to detection ``zi``: (Association, the R to update with, C or None)."""
        C = None
        if lines.measured and self._nb:      # the calibration errors as states: z ≈ h(pose) + C b
            c = self.config
            R = R + np.diag([c.line_min_rho_std_m ** 2, math.radians(c.line_min_alpha_std_deg) ** 2])
            C = self.calibration_columns(zi)
            if self.mode == "estimate":      # C at the line corrected by b̂ (≈ the predicted line)
                C = self.calibration_columns(zi - C @ self._b)
            P = self._P
            X = P[:3, 3:] @ C.T                       # Σ_pb Cᵀ
            return self.map.associate(zi - C @ self._b, self._mu, P[:3, :3], R + C @ P[3:, 3:] @ C.T, X), R, C
        if lines.measured:
            R = R + self.calibration_floor(zi)
        return self.map.associate(zi, self._mu, self._P[:3, :3], R), R, C

    def _contested(self, lines: _Lines) -> set[int]:
        """Map lines that two detections of this frame claim while disagreeing with each other.

        One map line seen twice (a line split by the humanoid in front of it)
        gives two detections that agree; two that differ by more than their
        noise (a shadow edge or the humanoid's base near a grid line) mean at
        least one is not that line, and which one is unknown: neither is used.
        """
        if len(lines.z) < 2:                 # nothing to contest: no second association pass
            return set()
        claims: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        for zi, R in zip(lines.z, lines.R, strict=True):
            a, R_used, _ = self._associate(lines, zi, R)
            if a.d2 <= self.gate_d2 and a.d2_second > self.ambiguity_d2:
                claims.setdefault(a.index, []).append((zi, R_used))
        contested = set()
        for index, seen in claims.items():
            for (z1, R1), (z2, R2) in zip(seen, seen[1:]):
                d = z1 - z2
                d[1] = wrap_scalar(d[1])
                if d @ np.linalg.solve(R1 + R2, d) > self.gate_d2:
                    contested.add(index)
        return contested

    def _correct(self, lines: _Lines) -> tuple[int, int, int, int, int]:
        """Sequential EKF updates, one per detection; returns (accepted, gated, ambiguous, duplicate,
        same view)."""
        acc = gated = ambiguous = dup = same = 0
        contested = self._contested(lines)
        used: set[int] = set()
        for zi, R in zip(lines.z, lines.R, strict=True):
            a, R, C = self._associate(lines, zi, R)
            if not a.d2 <= self.gate_d2:         # NaN too (an overflowing innovation): outside the gate
                gated += 1
                continue
            if a.d2_second <= self.ambiguity_d2:
                ambiguous += 1
                continue
            if a.index in used or a.index in contested:
                dup += 1
                continue
            used.add(a.index)
            if self._same_view(a.index):
                same += 1
                continue
            self._kalman_update(a.nu, a.H, a.S, R, C)
            self._fused[a.index] = (*self._travel, self._t_ns or 0)
            acc += 1
        return acc, gated, ambiguous, dup, same

    def _same_view(self, index: int) -> bool:
        """Was grid line ``index`` last fused from (nearly) this viewpoint?

        A standing Karel sees a line on the same pixels frame after frame: the
        detection's error (a lens residual, a worn edge, a shadow) repeats
        instead of averaging out, and fusing it at 10 Hz makes the filter
        believe a bias to the millimetre. From a new viewpoint (Karel moved
        ``refuse_move_m`` or turned ``refuse_turn_deg``) or ``refuse_interval_s``
        later the line is fused again (moves measured by the wheels, not by the
        estimate a fusion itself moves).
        """
        c = self.config
        last = self._fused.get(index)
        if last is None or not (c.refuse_move_m or c.refuse_turn_deg or c.refuse_interval_s):
            return False
        dist, turn, t = last
        return (self._travel[0] - dist < c.refuse_move_m
                and self._travel[1] - turn < math.radians(c.refuse_turn_deg)
                and ((self._t_ns or 0) - t) * 1e-9 < c.refuse_interval_s)

    def _kalman_update(self, nu: np.ndarray, H: np.ndarray, S: np.ndarray, R: np.ndarray,
                       C: np.ndarray | None = None) -> None:
        """Update with ν, pose Jacobian H, full S and white R; C: the calibration columns (None: not involved).

        K = P H_fᵀ S⁻¹ with H_f = [H C]; "consider" zeroes the calibration rows of K
        (Schmidt–Kalman). Joseph form, valid for that gain too.
        """
        P, n = self._P, len(self._P)
        Hf = H
        if n > 3:
            Hf = np.zeros((2, n))
            Hf[:, :3] = H
            if C is not None:
                Hf[:, 3:] = C
        K = P @ Hf.T @ np.linalg.inv(S)
        if n > 3:
            if self.mode == "consider":
                K[3:] = 0.0
            else:
                self._b = self._b + K[3:] @ nu
        mu = self._mu + K[:3] @ nu
        mu[2] = wrap_scalar(mu[2])
        self._mu, self._P = mu, joseph_update(P, K, Hf, R)
