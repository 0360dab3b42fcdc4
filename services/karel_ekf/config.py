"""Config of Karel's localization (``[services.karel_ekf]``), units in the names.

Wheel radii and separation are not here: they are the shared
:class:`shared.models.KarelModel` (``[model.karel]``), passed to the filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np

from services.karel_ekf.stall import StallConfig
from shared.config import NonNegative, Positive, Probability, Range


@dataclass(frozen=True)
class KarelEKFConfig:
    # odometry noise M (docs/thesis.md §3): std of a wheel increment per unit increment
    alpha_right: NonNegative = 0.05
    alpha_left: NonNegative = 0.05
    wheel_std_floor_rad: NonNegative = 1e-6       # σ₀ added to both wheels (keeps Σ PD at rest)
    wheel_var_per_rad: NonNegative = 0.0          # κ²: slip variance per rad of wheel rotation (rad²/rad), ours
    # floor-line measurement noise R (docs/thesis.md §4.1), the whole R when the caller gives none
    line_rho_std_m: Positive = 0.03
    line_alpha_std_deg: Positive = 2.0
    # with a measured covariance (vision's "covs"), R = cov + floor (docs/estimators.md §2):
    line_min_rho_std_m: NonNegative = 0.002       # σ_ρ0: least noise of any detected line (m)
    line_min_alpha_std_deg: NonNegative = 0.1     # σ_α0: least noise of any detected line (deg)
    calib_pitch_std_deg: NonNegative = 1.0        # σ of the camera's pitch calibration error (deg)
    calib_height_std_m: NonNegative = 0.01        # σ of the camera's height calibration error (m)
    stamp_std_ms: NonNegative = 10.0              # σ of a frame's stamp error (ms), times Karel's motion
    # further camera errors (docs/estimators.md §2), states only when their σ > 0 (0: not modelled)
    calib_yaw_std_deg: NonNegative = 0.0          # σ of the mount's yaw error (deg)
    calib_roll_std_deg: NonNegative = 0.0         # σ of the mount's roll error (deg)
    calib_lateral_std_m: NonNegative = 0.0        # σ of the camera's lateral mount offset error (m)
    calib_principal_std_px: NonNegative = 0.0     # σ of the principal point's error, each of cx and cy (px)
    calib_focal_std_frac: NonNegative = 0.0       # σ of the focal length's error, fraction of focal_px
    # how those three errors (constant over a run) enter (docs/estimators.md §3): "consider" — states
    # b = (δpitch, δheight, δt) held at their prior, their correlation with the pose propagated
    # (Schmidt–Kalman); "estimate" — the same states estimated; "off" — white noise added to each R
    calibration_states: Literal["consider", "estimate", "off"] = "consider"
    # "estimate": random walk of b, as a fraction of the prior σ per √s (a mount that settles slowly)
    calib_random_walk_frac_per_sqrt_s: NonNegative = 1e-3
    gate_prob: Probability = 0.99                 # chi-square gate (2 dof) on the association
    # a match is accepted only if the second-nearest grid line is outside χ²₂(ambiguity_prob)
    ambiguity_prob: Probability = 0.9999
    # a grid line is fused again only from a new viewpoint (docs/estimators.md §3): after Karel moved
    # this far or turned this much since its last fusion, or this long after it (0, 0, 0: every frame)
    refuse_move_m: NonNegative = 0.0
    refuse_turn_deg: NonNegative = 0.0
    refuse_interval_s: NonNegative = 0.0
    # out-of-order handling: how far back a line may be applied
    history_s: Annotated[float, Range(ge=0, le=60)] = 2.0
    # initial state μ₀, Σ₀ = diag(σ_xy², σ_xy², σ_θ²)
    initial_x_m: float = 0.0
    initial_y_m: float = 0.0
    initial_theta_deg: float = 0.0
    initial_std_xy_m: Positive = 0.05
    initial_std_theta_deg: Positive = 5.0
    # geometric baseline (docs/thesis.md §5): a detection matches a grid line only
    # if their angles differ by at most this much
    geometric_angle_gate_deg: Annotated[float, Range(gt=0, le=90)] = 30.0

    def validate(self) -> None:
        if not self.gate_prob <= self.ambiguity_prob:
            raise ValueError("ambiguity_prob must be in [gate_prob, 1)")
        for name in ("initial_x_m", "initial_y_m", "initial_theta_deg"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")

    @property
    def line_R(self) -> np.ndarray:
        """Default R = diag(σ_ρ², σ_α²) in (m², rad²)."""
        return np.diag([self.line_rho_std_m ** 2, math.radians(self.line_alpha_std_deg) ** 2])

    @property
    def calibration_prior_std(self) -> np.ndarray:
        """σ of b = (δpitch rad, δheight m, δt s): the calibration tolerances."""
        return np.array([math.radians(self.calib_pitch_std_deg), self.calib_height_std_m, self.stamp_std_ms * 1e-3])

    def camera_error_std(self, focal_px: float) -> dict[str, float]:
        """σ of the further camera errors with σ > 0, by name (``lines.CAMERA_ERRORS``), in rad, m, px."""
        sd = dict(yaw=math.radians(self.calib_yaw_std_deg), roll=math.radians(self.calib_roll_std_deg),
                  lateral=self.calib_lateral_std_m, cx=self.calib_principal_std_px, cy=self.calib_principal_std_px,
                  focal=self.calib_focal_std_frac * focal_px)
        return {k: v for k, v in sd.items() if v > 0.0}

    @property
    def initial_mu(self) -> np.ndarray:
        return np.array([self.initial_x_m, self.initial_y_m, math.radians(self.initial_theta_deg)])

    @property
    def initial_Sigma(self) -> np.ndarray:
        sxy, sth = self.initial_std_xy_m, math.radians(self.initial_std_theta_deg)
        return np.diag([sxy * sxy, sxy * sxy, sth * sth])


@dataclass(frozen=True)
class EstimatorConfig:
    """The karel_ekf process (``[services.karel_ekf]``); the filter under ``filter``."""
    baselines: bool = True                  # also run odometry-only and geometric correction
    max_step_rad: Positive = 2.0               # a larger encoder jump between samples is dropped
    max_wait_ms: NonNegative = 300.0              # an input waits at most this long for the other stream (see ordering)
    # "latency": wheel samples are published at once, late lines applied by rollback; "stamp": wheel
    # samples also wait for the frame after them (published poses reproducible, but camera-latency old)
    ordering: Literal["latency", "stamp"] = "latency"
    # an input silent this long is reported (the status's state): no lines, "odometry only"; no wheel sample,
    # "no wheels" (a driver swapped, a camera unplugged)
    stale_after_s: Positive = 1.0
    filter: KarelEKFConfig = field(default_factory=KarelEKFConfig)
    # a stalled Karel (its wheels turn, its view of the floor stands still: services/karel_ekf/stall.py)
    stall: StallConfig = field(default_factory=StallConfig)

    def validate(self) -> None:
        if self.ordering not in ("latency", "stamp"):
            raise ValueError(f"ordering must be 'latency' or 'stamp', got {self.ordering!r}")


CONFIG = EstimatorConfig
