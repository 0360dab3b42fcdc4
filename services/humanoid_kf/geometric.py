"""Geometric inversion of the marker features (docs/thesis.md §6 baseline).

From one detection (h_I, u_I, l1, l2), l_I = l1 + l2, a = Dh/2:

    d_m = f·Dv / h_I        e_m = Dv·u_I / h_I
    sin ψ = clip((2·l1/l_I − 1)·d_m / a, −1, 1)      (inverting l1/l_I = (d_m + a sin ψ)/(2 d_m))

then (d, e, ψ) of the humanoid's centre (marker offset b: d = d_m + b cos ψ,
e = e_m − b sin ψ) and its world pose by composing with Karel's pose
(:func:`~services.humanoid_kf.model.world_pose`). The inversion, its covariance
and the feature noise live with the measurement model (:mod:`.model`); this
module is the frame-by-frame baseline built on them.

Covariance (first order): Σ_rel = (Jᵀ R_z⁻¹ J + P⁻¹)⁻¹ with J = ∂z/∂(d, e, ψ)
and an optional prior information P⁻¹ = diag(0, 0, 1/σ_ψ²) on ψ (without it
Σ_rel = J⁻¹ R_z J⁻ᵀ, which is huge for ψ: l1/l_I changes by only a/(2d) per
radian); the world covariance adds Karel's through the composition Jacobians.
"""

from __future__ import annotations

import numpy as np

from shared.config import checked

from .config import HumanoidKFConfig
from .model import (  # noqa: F401  (re-exported: the inversion lives with the measurement model)
    MarkerMeasurement,
    as_features,
    inversion_covariance,
    invert,
    measurement_noise,
    valid_features,
    world_with_cov,
)


class GeometricHumanoid:
    """The baseline with the filter's interface: each detection sets the pose; no motion model.

    ``mu`` is the last inverted world pose, ``Sigma`` its first-order covariance
    (pixel noise, plus Karel's covariance when given; no ψ prior).
    """

    def __init__(self, config: HumanoidKFConfig | None = None, camera=None, marker=None):
        self.config = config or HumanoidKFConfig()
        checked(self.config)
        self.mm = MarkerMeasurement(camera, marker)
        self.mu: np.ndarray | None = None
        self.Sigma: np.ndarray | None = None
        self.stamp_ns: int | None = None
        self.counters = dict(predictions=0, accepted=0, rejected_invalid=0)

    @property
    def initialized(self) -> bool:
        return self.mu is not None

    def predict(self, stamp_ns: int, v: float, w: float) -> None:
        self.counters["predictions"] += 1

    def update(self, stamp_ns: int, features, karel_pose, karel_cov=None) -> bool:
        feat = as_features(features)
        if not valid_features(feat):
            self.counters["rejected_invalid"] += 1
            return False
        rel = invert(feat, self.mm)
        S_rel = inversion_covariance(rel, measurement_noise(feat, self.mm, self.config), self.mm)
        self.mu, self.Sigma = world_with_cov(rel, S_rel, karel_pose, karel_cov, self.mm.D_C)
        self.stamp_ns = int(stamp_ns)
        self.counters["accepted"] += 1
        return True

    def status(self) -> dict:
        return dict(self.counters, stamp_ns=self.stamp_ns, initialized=self.initialized)
