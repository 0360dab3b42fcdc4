"""Config of the humanoid's filter (``[services.humanoid_kf]``), units in the names.

Camera, marker and gait numbers are the shared :mod:`shared.models`
(``[model.camera]``, ``[model.marker]``, ``[model.humanoid]``), passed to the filter.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

from shared.config import NonNegative, Positive, PositiveInt, Probability, Range


@dataclass(frozen=True)
class HumanoidKFConfig:
    # humanoid motion noise (docs/thesis.md §6): v̂ = g_v·v + τ1, ŵ = g_w·w + τ2. The gains g_v, g_w
    # (state) take the humanoid's own speed and turn rate; τ is what is left: the gait's jitter
    # about its mean, ~10 % of the nominal 0.08 m/s and 0.5 rad/s, plus a few °/m of heading drift
    tau_v_mps: Positive = 0.01
    tau_w_radps: Positive = 0.05
    # commanded to stand (v = w = 0) the feet stay put: only balance shuffling, 1/5 of the walking jitter
    tau_v_stand_mps: Positive = 0.002
    tau_w_stand_radps: Positive = 0.01
    # M = diag(τ1², τ2²)·T_c/Δt: the thesis's M for steps of T_c; makes Σ's growth
    # independent of how often predict is called (white velocity noise of density τ²·T_c)
    tau_corr_s: Positive = 0.5
    max_step_s: Positive = 0.1            # long predictions are integrated in steps no longer than this
    # command onset: a toy biped does not obey a code at once. After a command change at t the motion
    # in force goes on until t + stop_delay_s (its fade, as a step), the new one starts at
    # t + start_delay_s; each switch instant is uncertain by onset_std_s (N(0, σ²)), which adds
    # σ²·b bᵀ to P at the switch, b = ∂x/∂(switch time). 0 (the default): instant obedience
    start_delay_s: Annotated[float, Range(ge=0, le=5)] = 0.0
    stop_delay_s: NonNegative = 0.0
    onset_std_s: NonNegative = 0.0
    # gait gains (dimensionless, 1 = the nominal [model.humanoid] gait): prior N(1, σ²) and a
    # random walk (σ after 1 s; a real Robosapien is ±15 % off in speed, ±20 % in turn rate)
    gain_v_init_std: Positive = 0.2
    gain_w_init_std: Positive = 0.2
    gain_v_rw_per_sqrt_s: NonNegative = 0.005
    gain_w_rw_per_sqrt_s: NonNegative = 0.005
    gain_min: Annotated[float, Range(gt=0, lt=1)] = 0.3              # the gains are clipped to [gain_min, gain_max]
    gain_max: Annotated[float, Range(gt=1)] = 2.0
    # Karel's motion between two inputs, ΔK = K_prev⁻¹ ⊕ K_now from the karel/pose stream:
    # independent noise in ΔK's frame with variance proportional to the increment
    # (σ_xy² = k_xy²·|Δs|, σ_θ² = k_θθ²·|Δθ| + k_θs²·|Δs|): about twice Karel's wheel model at its
    # defaults (its odometry error plus the EKF's corrections, which in steady state are as large)
    karel_step_xy_std_m_per_sqrt_m: NonNegative = 0.005
    karel_step_th_std_rad_per_sqrt_rad: NonNegative = 0.02
    karel_step_th_std_rad_per_sqrt_m: NonNegative = 0.01
    # measurement noise R: "pixel" propagates pixel_std_px on the five marker points,
    # "direct" uses the three standard deviations of z below
    noise_mode: str = "pixel"
    pixel_std_px: Positive = 1.0
    z_std_h_px: Positive = 1.5
    z_std_u_ratio: Positive = 0.03
    z_std_l_ratio: Positive = 0.03
    # camera calibration error (a constant bias of every detection, never averaged away by the
    # filter): added at the output, Σ_rel + J_c Σ_c J_cᵀ (and so to the world pose). Uniform
    # tolerances as half-widths (σ = w/√3) of focal length (fraction), principal point c_u (px),
    # mount yaw (deg) and lateral mount (m); the lens calibration's residual (px RMS per point).
    # 0 (the default): the assumed camera is exact, as in the thesis
    calib_focal_halfwidth_frac: NonNegative = 0.0
    calib_principal_halfwidth_px: NonNegative = 0.0
    calib_yaw_halfwidth_deg: NonNegative = 0.0
    calib_lateral_halfwidth_m: NonNegative = 0.0
    calib_distortion_residual_px: NonNegative = 0.0
    # the world pose's covariance adds Karel's: Σ_H = J_K Σ_K J_Kᵀ + J_q Σ_q J_qᵀ (beyond the thesis)
    use_karel_covariance: bool = True
    gate_prob: Probability = 0.99            # chi-square gate, 3 dof
    min_depth_m: Positive = 0.05          # reject when the prediction puts the marker this close or behind
    # initialization from geometric inversion: prior N(0, σ²) on ψ (the planner keeps |ψ| ≤ 45°)
    init_psi_prior_std_deg: Annotated[float, Range(gt=0, le=360)] = 45.0
    # marker lost / re-acquisition
    lost_timeout_s: Positive = 1.0
    reacquire_after_n: PositiveInt = 5         # rejected detections in a row, all within reacquire_spread_m
    reacquire_spread_m: Positive = 0.10
    # out-of-order detections (vision latency) up to this old are applied at their stamp
    history_s: Annotated[float, Range(ge=0, le=60)] = 1.0

    def validate(self) -> None:
        if not self.stop_delay_s <= self.start_delay_s:
            raise ValueError("need stop_delay_s <= start_delay_s")
        if self.noise_mode not in ("pixel", "direct"):
            raise ValueError("noise_mode must be 'pixel' or 'direct'")


@dataclass(frozen=True)
class HumanoidServiceConfig:
    """The humanoid_kf process (``[services.humanoid_kf]``); the filter under ``filter``."""
    karel_max_age_ms: Positive = 100.0       # Karel's pose may be at most this older than a frame
    max_wait_ms: NonNegative = 300.0            # a frame waits at most this long for Karel's pose at its stamp
    geometric_baseline: bool = True
    # Karel's motion between inputs: its wheel odometry (karel/pose/odometry: smooth, what Karel
    # really did) or its EKF pose (jumps at every floor-line correction, which are not motion)
    karel_motion: Literal["odometry", "ekf"] = "odometry"
    filter: HumanoidKFConfig = field(default_factory=HumanoidKFConfig)


CONFIG = HumanoidServiceConfig
