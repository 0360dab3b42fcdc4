"""Karel's EKF (THESIS.md §4): wheel-odometry prediction, floor-line updates.

State μ = (x m, y m, θ rad) of Karel's centre in the world frame W (θ CCW from
+x, wrapped to [−π, π)), covariance Σ (3×3, m², m·rad, rad²). Stamps are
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
- lines stamped between two wheel samples are applied at the earlier sample's
  state, whether they arrive in order or late (no interpolation: the position
  error is at most one sample's motion, ~6 mm at 0.3 m/s and 50 Hz, well below
  σ_ρ, and it keeps in-order and out-of-order runs identical);
- lines older than the buffer are dropped and counted (``dropped_stale``);
- a wheel sample older than the buffer is applied at the current state (the
  motion really happened; counted ``late_odometry``), a late one within the
  buffer is inserted in time and the later inputs replayed.

Counters count first applications; replays re-run association silently.
Non-finite inputs are dropped and counted (``rejected_invalid``).
"""

from __future__ import annotations

import logging
import math
from typing import NamedTuple

import numpy as np

from shared.geometry import wrap_scalar
from shared.history import Event, History
from shared.models import FloorGrid, KarelModel
from shared.stats import chi2_ppf

from .config import KarelEKFConfig
from .lines import LineMap, normalize_line
from .odometry import ArcOdometry

log = logging.getLogger(__name__)

_I3 = np.eye(3)


class LineUpdateResult(NamedTuple):
    accepted: int   # detections used to correct the pose
    rejected: int   # outside the gate or duplicate matches
    dropped: int    # too old for the history buffer, or invalid
    replayed: int   # later inputs re-applied after a rollback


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


class KarelEKF:
    """EKF on Karel's pose.

    ``grid``: a :class:`shared.models.FloorGrid` (default: the default grid) or a
    list of world lines (β rad, c m); ``karel``: wheel geometry (default model).
    """

    def __init__(self, config: KarelEKFConfig | None = None, grid=None, karel: KarelModel | None = None):
        self.config = config or KarelEKFConfig()
        self.config.validate()
        karel = karel or KarelModel()
        c = self.config
        self.odo = ArcOdometry.from_model(karel, c.alpha_right, c.alpha_left, c.wheel_std_floor_rad)
        self.map = LineMap(grid if grid is not None else FloorGrid())
        self.R_default = c.line_R
        self.gate_d2 = chi2_ppf(c.gate_prob, 2)
        self._mu = c.initial_mu.copy()
        self._Sigma = c.initial_Sigma.copy()
        self._hist = History(int(round(c.history_s * 1e9)))
        self.counters = dict(predictions=0, updates=0, accepted=0, rejected_gate=0, rejected_duplicate=0,
                             dropped_stale=0, late_odometry=0, out_of_order=0, replayed_events=0,
                             rejected_invalid=0)

    # ----------------------------------------------------------------- state
    @property
    def mu(self) -> np.ndarray:
        return self._mu.copy()

    @property
    def Sigma(self) -> np.ndarray:
        return self._Sigma.copy()

    @property
    def stamp_ns(self) -> int | None:
        return self._hist.newest_stamp_ns

    def reset(self, stamp_ns: int, mu, Sigma) -> None:
        """Set the state at ``stamp_ns`` and forget the history."""
        self._mu = np.array(mu, dtype=float)
        self._mu[2] = wrap_scalar(self._mu[2])
        self._Sigma = np.array(Sigma, dtype=float)
        self._hist.reset(int(stamp_ns), self._snapshot())

    def status(self) -> dict:
        st = dict(self.counters)
        st.update(stamp_ns=self.stamp_ns, trace_xy_m2=float(self._Sigma[0, 0] + self._Sigma[1, 1]),
                  std_theta_deg=math.degrees(math.sqrt(max(self._Sigma[2, 2], 0.0))))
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

        ``R``: None (config default), one 2×2 for all, or one 2×2 per line (m², rad²).
        """
        z = as_line_array(lines)
        if not np.all(np.isfinite(z)):
            self.counters["rejected_invalid"] += len(z)
            log.warning("dropping %d line detections with non-finite values", len(z))
            return LineUpdateResult(0, 0, len(z), 0)
        Rs = as_noise_array(R, len(z), self.R_default)
        return self._process(Event(int(stamp_ns), "lines", (z, Rs)))

    # -------------------------------------------------------------- internals
    def _snapshot(self):
        return self._mu.copy(), self._Sigma.copy()

    def _restore(self, snap) -> None:
        self._mu, self._Sigma = snap[0].copy(), snap[1].copy()

    def _process(self, ev: Event) -> LineUpdateResult:
        hist = self._hist
        if hist.base_stamp_ns is None:
            hist.reset(ev.stamp_ns, self._snapshot())
        replayed = 0
        if ev.stamp_ns >= hist.newest_stamp_ns:
            res = self._apply(ev, live=True)
            ev.snapshot = self._snapshot()
            hist.append(ev)
        elif hist.is_stale(ev.stamp_ns):
            if ev.kind == "lines":
                n = len(ev.payload[0])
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
            dr, dl, scale = ev.payload
            self._mu, self._Sigma = self.odo.propagate(self._mu, self._Sigma, dr, dl, scale)
            if live:
                self.counters["predictions"] += 1
            return LineUpdateResult(0, 0, 0, 0)
        z, Rs = ev.payload
        acc, gated, dup = self._correct(z, Rs)
        if live:
            self.counters["updates"] += 1
            self.counters["accepted"] += acc
            self.counters["rejected_gate"] += gated
            self.counters["rejected_duplicate"] += dup
        return LineUpdateResult(acc, gated + dup, 0, 0)

    def _correct(self, z: np.ndarray, Rs: np.ndarray) -> tuple[int, int, int]:
        """Sequential EKF updates, one per detection; returns (accepted, gated, duplicate)."""
        acc = gated = dup = 0
        used: set[int] = set()
        for zi, R in zip(z, Rs, strict=True):
            a = self.map.associate(zi, self._mu, self._Sigma, R)
            if a.d2 > self.gate_d2:
                gated += 1
                continue
            if a.index in used:
                dup += 1
                continue
            used.add(a.index)
            self._kalman_update(a.nu, a.H, a.S, R)
            acc += 1
        return acc, gated, dup

    def _kalman_update(self, nu: np.ndarray, H: np.ndarray, S: np.ndarray, R: np.ndarray) -> None:
        Sigma = self._Sigma
        K = Sigma @ H.T @ np.linalg.inv(S)
        mu = self._mu + K @ nu
        mu[2] = wrap_scalar(mu[2])
        A = _I3 - K @ H
        P = A @ Sigma @ A.T + K @ R @ K.T
        self._mu, self._Sigma = mu, 0.5 * (P + P.T)
