"""Config of the humanoid's filter (``[services.humanoid_kf]``), units in the names.

Camera, marker and gait numbers are the shared :mod:`shared.models`
(``[model.camera]``, ``[model.marker]``, ``[model.humanoid]``), passed to the filter.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal


@dataclass(frozen=True)
class HumanoidKFConfig:
    # humanoid motion noise (docs/thesis.md §6): v̂ = g_v·v + τ1, ŵ = g_w·w + τ2. The gains g_v, g_w
    # (state) take the humanoid's own speed and turn rate; τ is what is left: the gait's jitter
    # about its mean, ~10 % of the nominal 0.08 m/s and 0.5 rad/s, plus a few °/m of heading drift
    tau_v_mps: float = 0.01
    tau_w_radps: float = 0.05
    # commanded to stand (v = w = 0) the feet stay put: only balance shuffling, 1/5 of the walking jitter
    tau_v_stand_mps: float = 0.002
    tau_w_stand_radps: float = 0.01
    # M = diag(τ1², τ2²)·T_c/Δt: the thesis's M for steps of T_c; makes Σ's growth
    # independent of how often predict is called (white velocity noise of density τ²·T_c)
    tau_corr_s: float = 0.5
    max_step_s: float = 0.1            # long predictions are integrated in steps no longer than this
    # command onset: a toy biped does not obey a code at once. After a command change at t the motion
    # in force goes on until t + stop_delay_s (its fade, as a step), the new one starts at
    # t + start_delay_s; each switch instant is uncertain by onset_std_s (N(0, σ²)), which adds
    # σ²·b bᵀ to P at the switch, b = ∂x/∂(switch time). 0 (the default): instant obedience
    start_delay_s: float = 0.0
    stop_delay_s: float = 0.0
    onset_std_s: float = 0.0
    # gait gains (dimensionless, 1 = the nominal [model.humanoid] gait): prior N(1, σ²) and a
    # random walk (σ after 1 s; a real Robosapien is ±15 % off in speed, ±20 % in turn rate)
    gain_v_init_std: float = 0.2
    gain_w_init_std: float = 0.2
    gain_v_rw_per_sqrt_s: float = 0.005
    gain_w_rw_per_sqrt_s: float = 0.005
    gain_min: float = 0.3              # the gains are clipped to [gain_min, gain_max]
    gain_max: float = 2.0
    # Karel's motion between two inputs, ΔK = K_prev⁻¹ ⊕ K_now from the karel/pose stream:
    # independent noise in ΔK's frame with variance proportional to the increment
    # (σ_xy² = k_xy²·|Δs|, σ_θ² = k_θθ²·|Δθ| + k_θs²·|Δs|): about twice Karel's wheel model at its
    # defaults (its odometry error plus the EKF's corrections, which in steady state are as large)
    karel_step_xy_std_m_per_sqrt_m: float = 0.005
    karel_step_th_std_rad_per_sqrt_rad: float = 0.02
    karel_step_th_std_rad_per_sqrt_m: float = 0.01
    # measurement noise R: "pixel" propagates pixel_std_px on the five marker points,
    # "direct" uses the three standard deviations of z below
    noise_mode: str = "pixel"
    pixel_std_px: float = 1.0
    z_std_h_px: float = 1.5
    z_std_u_ratio: float = 0.03
    z_std_l_ratio: float = 0.03
    # camera calibration error (a constant bias of every detection, never averaged away by the
    # filter): added at the output, Σ_rel + J_c Σ_c J_cᵀ (and so to the world pose). Uniform
    # tolerances as half-widths (σ = w/√3) of focal length (fraction), principal point c_u (px),
    # mount yaw (deg) and lateral mount (m); the lens calibration's residual (px RMS per point).
    # 0 (the default): the assumed camera is exact, as in the thesis
    calib_focal_halfwidth_frac: float = 0.0
    calib_principal_halfwidth_px: float = 0.0
    calib_yaw_halfwidth_deg: float = 0.0
    calib_lateral_halfwidth_m: float = 0.0
    calib_distortion_residual_px: float = 0.0
    # the world pose's covariance adds Karel's: Σ_H = J_K Σ_K J_Kᵀ + J_q Σ_q J_qᵀ (beyond the thesis)
    use_karel_covariance: bool = True
    gate_prob: float = 0.99            # chi-square gate, 3 dof
    min_depth_m: float = 0.05          # reject when the prediction puts the marker this close or behind
    # initialization from geometric inversion: prior N(0, σ²) on ψ (the planner keeps |ψ| ≤ 45°)
    init_psi_prior_std_deg: float = 45.0
    # marker lost / re-acquisition
    lost_timeout_s: float = 1.0
    reacquire_after_n: int = 5         # rejected detections in a row, all within reacquire_spread_m
    reacquire_spread_m: float = 0.10
    # out-of-order detections (vision latency) up to this old are applied at their stamp
    history_s: float = 1.0

    def validate(self) -> None:
        if not (self.tau_v_mps > 0 and self.tau_w_radps > 0 and self.tau_corr_s > 0
                and self.tau_v_stand_mps > 0 and self.tau_w_stand_radps > 0):
            raise ValueError("tau_v_mps, tau_w_radps, tau_*_stand and tau_corr_s must be > 0")
        if not (self.gain_v_init_std > 0 and self.gain_w_init_std > 0):
            raise ValueError("gain_v_init_std and gain_w_init_std must be > 0")
        if not (self.gain_v_rw_per_sqrt_s >= 0 and self.gain_w_rw_per_sqrt_s >= 0):
            raise ValueError("gain random walks must be >= 0")
        if not 0.0 < self.gain_min < 1.0 < self.gain_max:
            raise ValueError("need 0 < gain_min < 1 < gain_max")
        if not (self.karel_step_xy_std_m_per_sqrt_m >= 0 and self.karel_step_th_std_rad_per_sqrt_rad >= 0
                and self.karel_step_th_std_rad_per_sqrt_m >= 0):
            raise ValueError("karel_step_* noise must be >= 0")
        if not self.max_step_s > 0:
            raise ValueError("max_step_s must be > 0")
        if not (0.0 <= self.stop_delay_s <= self.start_delay_s <= 5.0 and self.onset_std_s >= 0.0):
            raise ValueError("need 0 <= stop_delay_s <= start_delay_s <= 5 and onset_std_s >= 0")
        if self.noise_mode not in ("pixel", "direct"):
            raise ValueError("noise_mode must be 'pixel' or 'direct'")
        if not (self.pixel_std_px > 0 and self.z_std_h_px > 0 and self.z_std_u_ratio > 0
                and self.z_std_l_ratio > 0):
            raise ValueError("measurement standard deviations must be > 0")
        if min(self.calib_focal_halfwidth_frac, self.calib_principal_halfwidth_px, self.calib_yaw_halfwidth_deg,
               self.calib_lateral_halfwidth_m, self.calib_distortion_residual_px) < 0:
            raise ValueError("calib_* tolerances must be >= 0")
        if not 0.0 < self.gate_prob < 1.0:
            raise ValueError("gate_prob must be in (0, 1)")
        if not self.min_depth_m > 0:
            raise ValueError("min_depth_m must be > 0")
        if not 0.0 < self.init_psi_prior_std_deg <= 360.0:
            raise ValueError("init_psi_prior_std_deg must be in (0, 360]")
        if not self.lost_timeout_s > 0:
            raise ValueError("lost_timeout_s must be > 0")
        if self.reacquire_after_n < 1 or not self.reacquire_spread_m > 0:
            raise ValueError("reacquire_after_n must be >= 1 and reacquire_spread_m > 0")
        if not 0.0 <= self.history_s <= 60.0:
            raise ValueError("history_s must be in [0, 60]")


@dataclass(frozen=True)
class HumanoidServiceConfig:
    """The humanoid_kf process (``[services.humanoid_kf]``); the filter under ``filter``."""
    karel_max_age_ms: float = 100.0       # Karel's pose may be at most this older than a frame
    max_wait_ms: float = 300.0            # a frame waits at most this long for Karel's pose at its stamp
    geometric_baseline: bool = True
    # Karel's motion between inputs: its wheel odometry (karel/pose/odometry: smooth, what Karel
    # really did) or its EKF pose (jumps at every floor-line correction, which are not motion)
    karel_motion: Literal["odometry", "ekf"] = "odometry"
    filter: HumanoidKFConfig = field(default_factory=HumanoidKFConfig)

    def validate(self) -> None:
        if self.karel_max_age_ms <= 0 or self.max_wait_ms < 0:
            raise ValueError("karel_max_age_ms must be positive, max_wait_ms >= 0")


CONFIG = HumanoidServiceConfig
