"""The two comparison systems of docs/thesis.md §5, with the EKF's interface.

Both take the same inputs as :class:`~services.karel_ekf.ekf.KarelEKF` —
``predict(stamp_ns, dtheta_r, dtheta_l, noise_scale=1.0)`` and
``update_lines(stamp_ns, lines, R=None) -> LineUpdateResult`` — so a service
can feed all three from one stream. State ``mu`` = (x m, y m, θ rad) in W.

- :class:`OdometryOnly`: the same arc model, no correction. It also propagates
  Σ with the same G, V, M (the covariance odometry alone would claim).
- :class:`GeometricCorrection`: each identified line sets the pose directly by
  trigonometry, no covariance (``Sigma`` is None). The detection z = (ρ, α) is
  associated to the grid line nearest in plain distance |ρ_z − ρ̂| among the
  lines whose angle is within ``geometric_angle_gate_deg`` of α_z; with the
  matching representation sign s (ρ̂ = s·ρ_raw, see :mod:`.lines`):

      θ = wrap(β + (1 − s)·π/2 − α_z)            (from α = β − θ)
      n·p = c − s·ρ_z  →  p ← p + (c − s·ρ_z − n·p)·n   (the perpendicular coordinate)

  i.e. for a line x = c: x = c − s·ρ, for y = c: y = c − s·ρ; the coordinate
  along the line is left to odometry. With no line, odometry carries the pose.
  It has no time model: lines are applied at the current pose unless older than
  ``history_s`` (then dropped, as for the EKF).
"""

from __future__ import annotations

import math

import numpy as np

from shared.config import checked
from shared.geometry import wrap_scalar
from shared.models import FloorGrid, KarelModel

from .config import KarelEKFConfig
from .ekf import LineUpdateResult, as_line_array
from .lines import LineMap
from .odometry import ArcOdometry


class OdometryOnly:
    """Dead reckoning with the arc model; ``update_lines`` counts and ignores lines."""

    def __init__(self, config: KarelEKFConfig | None = None, grid=None, karel: KarelModel | None = None):
        self.config = config or KarelEKFConfig()
        checked(self.config)
        c = self.config
        self.odo = ArcOdometry.from_model(karel or KarelModel(), c.alpha_right, c.alpha_left,
                                          c.wheel_std_floor_rad, c.wheel_var_per_rad)
        self._mu = c.initial_mu.copy()
        self._Sigma = c.initial_Sigma.copy()
        self.stamp_ns: int | None = None
        self.counters = dict(predictions=0, updates=0, accepted=0, rejected_gate=0, dropped_stale=0)

    @property
    def mu(self) -> np.ndarray:
        return self._mu.copy()

    @property
    def Sigma(self) -> np.ndarray | None:
        return self._Sigma.copy()

    def reset(self, stamp_ns: int, mu, Sigma=None) -> None:
        self._mu = np.array(mu, dtype=float)
        if Sigma is not None:
            self._Sigma = np.array(Sigma, dtype=float)
        self.stamp_ns = int(stamp_ns)

    def status(self) -> dict:
        return dict(self.counters, stamp_ns=self.stamp_ns)

    def predict(self, stamp_ns: int, dtheta_r: float, dtheta_l: float, noise_scale: float = 1.0) -> None:
        if not (math.isfinite(dtheta_r) and math.isfinite(dtheta_l)):
            return
        self._mu, self._Sigma = self.odo.propagate(self._mu, self._Sigma, dtheta_r, dtheta_l, noise_scale)
        self.stamp_ns = int(stamp_ns) if self.stamp_ns is None else max(self.stamp_ns, int(stamp_ns))
        self.counters["predictions"] += 1

    def update_lines(self, stamp_ns: int, lines, R=None) -> LineUpdateResult:
        self.counters["updates"] += 1
        return LineUpdateResult(0, 0, 0, 0)


class GeometricCorrection(OdometryOnly):
    """Odometry plus direct trigonometric pose fixes from each identified line."""

    def __init__(self, config: KarelEKFConfig | None = None, grid=None, karel: KarelModel | None = None):
        super().__init__(config, grid, karel)
        self.map = LineMap(grid if grid is not None else FloorGrid())
        self.max_angle = math.radians(self.config.geometric_angle_gate_deg)
        self.history_ns = int(round(self.config.history_s * 1e9))

    @property
    def Sigma(self) -> None:
        return None

    def predict(self, stamp_ns: int, dtheta_r: float, dtheta_l: float, noise_scale: float = 1.0) -> None:
        if not (math.isfinite(dtheta_r) and math.isfinite(dtheta_l)):
            return
        self._mu = self.odo.g(self._mu, dtheta_r, dtheta_l)
        self.stamp_ns = int(stamp_ns) if self.stamp_ns is None else max(self.stamp_ns, int(stamp_ns))
        self.counters["predictions"] += 1

    def update_lines(self, stamp_ns: int, lines, R=None) -> LineUpdateResult:
        z = as_line_array(lines)
        if self.stamp_ns is not None and stamp_ns < self.stamp_ns - self.history_ns:
            self.counters["dropped_stale"] += len(z)
            return LineUpdateResult(0, 0, len(z), 0)
        self.counters["updates"] += 1
        acc = rej = 0
        for rho, alpha in z:
            i = self.map.nearest_plain((rho, alpha), self._mu, self.max_angle)
            if i is None or not math.isfinite(rho + alpha):
                rej += 1
                continue
            beta, c = self.map.beta[i], self.map.c[i]
            x, y, th = self._mu
            cb, sb = self.map.cos_b[i], self.map.sin_b[i]
            s = 1.0 if math.cos(alpha - (beta - th)) >= 0.0 else -1.0
            th = wrap_scalar(beta + (0.0 if s > 0 else math.pi) - alpha)
            shift = c - s * rho - (x * cb + y * sb)
            self._mu = np.array([x + shift * cb, y + shift * sb, th])
            acc += 1
        self.counters["accepted"] += acc
        self.counters["rejected_gate"] += rej
        return LineUpdateResult(acc, rej, 0, 0)
