"""Config of the humanoid's filter (``[services.humanoid_kf]``), units in the names.

Camera, marker and gait numbers are the shared :mod:`shared.models`
(``[model.camera]``, ``[model.marker]``, ``[model.humanoid]``), passed to the filter.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class HumanoidKFConfig:
    # motion noise (THESIS.md §6): v̂ = v + τ1, ŵ = w + τ2
    tau_v_mps: float = 0.03
    tau_w_radps: float = 0.2
    # M = diag(τ1², τ2²)·T_c/Δt: the thesis's M for steps of T_c; makes Σ's growth
    # independent of how often predict is called (white velocity noise of density τ²·T_c)
    tau_corr_s: float = 0.5
    max_step_s: float = 0.1            # long predictions are integrated in steps no longer than this
    # measurement noise R: "pixel" propagates pixel_std_px on the five marker points,
    # "direct" uses the three standard deviations of z below
    noise_mode: str = "pixel"
    pixel_std_px: float = 1.0
    z_std_h_px: float = 1.5
    z_std_u_ratio: float = 0.03
    z_std_l_ratio: float = 0.03
    use_karel_covariance: bool = True  # R_eff = R + J_R Σ_R J_Rᵀ (beyond the thesis)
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
        if not (self.tau_v_mps > 0 and self.tau_w_radps > 0 and self.tau_corr_s > 0):
            raise ValueError("tau_v_mps, tau_w_radps and tau_corr_s must be > 0")
        if not self.max_step_s > 0:
            raise ValueError("max_step_s must be > 0")
        if self.noise_mode not in ("pixel", "direct"):
            raise ValueError("noise_mode must be 'pixel' or 'direct'")
        if not (self.pixel_std_px > 0 and self.z_std_h_px > 0 and self.z_std_u_ratio > 0
                and self.z_std_l_ratio > 0):
            raise ValueError("measurement standard deviations must be > 0")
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
    rate_hz: float = 50.0                 # how often the inboxes are drained
    karel_max_age_ms: float = 100.0       # Karel's pose may be at most this older than a frame
    max_wait_ms: float = 300.0            # a frame waits at most this long for Karel's pose at its stamp
    geometric_baseline: bool = True
    filter: HumanoidKFConfig = field(default_factory=HumanoidKFConfig)

    def validate(self) -> None:
        if self.rate_hz <= 0 or self.karel_max_age_ms <= 0 or self.max_wait_ms < 0:
            raise ValueError("rate_hz and karel_max_age_ms must be positive, max_wait_ms >= 0")


CONFIG = HumanoidServiceConfig
