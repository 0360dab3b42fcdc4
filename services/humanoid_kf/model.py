"""Marker measurement model (docs/thesis.md §6) and relative/world pose conversions.

Poses: humanoid H = (x_H, y_H, θ_H) and Karel R = (x_R, y_R, θ_R) in the world
frame W (m, rad). Relative pose rel = (d, e, ψ) of the humanoid's centre seen
from the camera (D_C ahead of Karel's centre, level, along θ_R): depth d (m),
lateral e (m, positive to Karel's right), relative heading ψ (rad):

    d = (x_H − x_R)·cos θ_R + (y_H − y_R)·sin θ_R − D_C
    e = (x_H − x_R)·sin θ_R − (y_H − y_R)·cos θ_R
    ψ = wrap(θ_H − θ_R)

Marker centre (plane ``back_offset_m`` = b behind the humanoid's centre, 0 in
§6): d_m = d − b·cos ψ, e_m = e + b·sin ψ. With a = Dh/2 and focal f (px):

    z = (h_I, u_I/h_I, l1/l_I) = (f·Dv/d_m,  e_m/Dv,  (d_m + a·sin ψ)/(2·d_m))

Jacobians (c = cos θ_R, s = sin θ_R):

    D = ∂z/∂(d_m, e_m, ψ) = [[−f·Dv/d_m², 0, 0], [0, 1/Dv, 0], [−a·sin ψ/(2d_m²), 0, a·cos ψ/(2d_m)]]
    C = ∂(d_m, e_m, ψ)/∂(d, e, ψ) = [[1, 0, b·sin ψ], [0, 1, b·cos ψ], [0, 0, 1]]
    A_H = ∂(d, e, ψ)/∂H = [[c, s, 0], [s, −c, 0], [0, 0, 1]]
    A_R = ∂(d, e, ψ)/∂R = [[−c, −s, −e], [−s, c, d + D_C], [0, 0, −1]]
    H = D·C·A_H (3×3; with b = 0 it has the §6 pattern [[h11, h12, 0], [h21, h22, 0], [h31, h32, h33]])
    J_R = D·C·A_R

Measurement noise. ``feature_noise`` propagates pixel noise σ_px on the five
image points (top, bottom: v; centre, left, right vertices: u — each an
independent N(0, σ_px²)) to z to first order: h_I = v_b − v_t, u_I = u_c,
l1 = u_c − u_l, l2 = u_r − u_c, then R_z = J σ_px² Jᵀ with J = ∂z/∂points.
:func:`measurement_noise` picks it or fixed standard deviations (``noise_mode``).

The filter's state is the humanoid's pose in Karel's body frame K (x forward,
y left, origin Karel's centre): q = (x_r, y_r, θ_r) = K⁻¹ ⊕ H, so that

    d = x_r − D_C,   e = −y_r,   ψ = θ_r          (rel = T·q − (D_C, 0, 0), T = diag(1, −1, 1))

and ∂z/∂q = (D·C)·T. World pose H = K ⊕ q (:func:`world_from_body`).

Initialization (:func:`initial_relative`): the geometric inversion of one
detection (d_m = f·Dv/h_I, e_m = Dv·u_I/h_I, sin ψ = clip((2 l1/l_I − 1)·d_m/a)),
with Σ_rel = (Jᵀ R_z⁻¹ J + diag(0, 0, σ_ψ⁻²))⁻¹ (J = ∂z/∂(d, e, ψ)) and ψ shrunk
to the MAP value under the prior N(0, σ_ψ²).
"""

from __future__ import annotations

import math

import numpy as np

from shared.geometry import compose, compose_jacobians, wrap_scalar
from shared.models import CameraModel, MarkerModel

from .config import HumanoidKFConfig

T_BODY = np.diag([1.0, -1.0, 1.0])      # ∂(d, e, ψ)/∂(x_r, y_r, θ_r)


# ------------------------------------------------- body frame <-> (d, e, ψ)
def rel_from_body(q, D_C: float) -> np.ndarray:
    """(d, e, ψ) from the pose q = (x_r, y_r, θ_r) in Karel's body frame."""
    return np.array([q[0] - D_C, -q[1], q[2]])


def body_from_rel(rel, D_C: float) -> np.ndarray:
    """q = (x_r, y_r, θ_r) in Karel's body frame from (d, e, ψ)."""
    return np.array([rel[0] + D_C, -rel[1], rel[2]])


def world_from_body(q, Sigma_q, karel, Sigma_K) -> tuple[np.ndarray, np.ndarray]:
    """H = K ⊕ q and Σ_H = J_K Σ_K J_Kᵀ + J_q Σ_q J_qᵀ (q and K independent; ``Sigma_K`` None: K exact)."""
    J_K, J_q = compose_jacobians(karel, q)
    S = J_q @ np.asarray(Sigma_q) @ J_q.T
    if Sigma_K is not None:
        S = S + J_K @ np.asarray(Sigma_K) @ J_K.T
    return compose(karel, q), 0.5 * (S + S.T)


# ------------------------------------------------------------ relative pose
def relative_pose(human, karel, D_C: float) -> np.ndarray:
    """(d, e, ψ) of the humanoid seen from Karel's camera."""
    dx, dy = human[0] - karel[0], human[1] - karel[1]
    c, s = math.cos(karel[2]), math.sin(karel[2])
    return np.array([dx * c + dy * s - D_C, dx * s - dy * c, wrap_scalar(human[2] - karel[2])])


def relative_jacobians(human, karel, D_C: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_H, A_R) = ∂(d, e, ψ)/∂H and ∂(d, e, ψ)/∂R."""
    d, e, _ = relative_pose(human, karel, D_C)
    c, s = math.cos(karel[2]), math.sin(karel[2])
    A_H = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, 1.0]])
    A_R = np.array([[-c, -s, -e], [-s, c, d + D_C], [0.0, 0.0, -1.0]])
    return A_H, A_R


def world_pose(rel, karel, D_C: float) -> np.ndarray:
    """Humanoid world pose from (d, e, ψ) and Karel's pose (inverse of :func:`relative_pose`)."""
    d, e, psi = rel
    c, s = math.cos(karel[2]), math.sin(karel[2])
    return np.array([karel[0] + (d + D_C) * c + e * s, karel[1] + (d + D_C) * s - e * c,
                     wrap_scalar(karel[2] + psi)])


def world_jacobians(rel, karel, D_C: float) -> tuple[np.ndarray, np.ndarray]:
    """(B_rel, B_R) = ∂H/∂(d, e, ψ) and ∂H/∂R of :func:`world_pose`."""
    d, e, _ = rel
    c, s = math.cos(karel[2]), math.sin(karel[2])
    B_rel = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, 1.0]])
    B_R = np.array([[1.0, 0.0, -(d + D_C) * s + e * c], [0.0, 1.0, (d + D_C) * c + e * s], [0.0, 0.0, 1.0]])
    return B_rel, B_R


def world_with_cov(rel, Sigma_rel, karel, Sigma_R, D_C: float) -> tuple[np.ndarray, np.ndarray]:
    """World pose and Σ_H = B_rel Σ_rel B_relᵀ + B_R Σ_R B_Rᵀ (rel and Karel independent).

    ``Sigma_R`` None ignores Karel's uncertainty (what the thesis does).
    """
    B_rel, B_R = world_jacobians(rel, karel, D_C)
    S = B_rel @ np.asarray(Sigma_rel) @ B_rel.T
    if Sigma_R is not None:
        S = S + B_R @ np.asarray(Sigma_R) @ B_R.T
    return world_pose(rel, karel, D_C), 0.5 * (S + S.T)


def relative_with_cov(human, Sigma_H, karel, Sigma_R, D_C: float) -> tuple[np.ndarray, np.ndarray]:
    """(d, e, ψ) and Σ_rel = A_H Σ_H A_Hᵀ (+ A_R Σ_R A_Rᵀ if ``Sigma_R`` is given).

    For a KF estimate whose Σ_H already contains Karel's uncertainty (through
    R_eff), pass ``Sigma_R=None``: the errors of H and R are then correlated
    and adding Karel's term again would count it twice.
    """
    A_H, A_R = relative_jacobians(human, karel, D_C)
    S = A_H @ np.asarray(Sigma_H) @ A_H.T
    if Sigma_R is not None:
        S = S + A_R @ np.asarray(Sigma_R) @ A_R.T
    return relative_pose(human, karel, D_C), 0.5 * (S + S.T)


# ------------------------------------------------------- measurement model
class MarkerMeasurement:
    """z = (h_I px, u_I/h_I, l1/l_I) of the rhombus marker for a level camera (pitch 0)."""

    def __init__(self, camera: CameraModel | None = None, marker: MarkerModel | None = None):
        camera = camera or CameraModel()
        marker = marker or MarkerModel()
        self.f = float(camera.focal_px)
        self.D_C = float(camera.offset_m)
        self.cam_height = float(camera.height_m)
        self.Dv = float(marker.diag_v_m)
        self.a = 0.5 * float(marker.diag_h_m)
        self.b = float(marker.back_offset_m)
        self.marker_height = float(marker.centre_height_m)

    # relative pose -> marker centre
    def centre(self, rel) -> tuple[float, float, float]:
        d, e, psi = rel
        return d - self.b * math.cos(psi), e + self.b * math.sin(psi), psi

    def from_centre(self, dm: float, em: float, psi: float) -> np.ndarray:
        """Relative pose of the humanoid's centre from the marker centre's (d_m, e_m, ψ)."""
        return np.array([dm + self.b * math.cos(psi), em - self.b * math.sin(psi), wrap_scalar(psi)])

    def z_rel(self, rel) -> np.ndarray:
        dm, em, psi = self.centre(rel)
        return np.array([self.f * self.Dv / dm, em / self.Dv, 0.5 + self.a * math.sin(psi) / (2.0 * dm)])

    def jac_rel(self, rel) -> np.ndarray:
        """∂z/∂(d, e, ψ) = D·C."""
        dm, _, psi = self.centre(rel)
        sp, cp = math.sin(psi), math.cos(psi)
        D = np.array([[-self.f * self.Dv / dm ** 2, 0.0, 0.0],
                      [0.0, 1.0 / self.Dv, 0.0],
                      [-self.a * sp / (2.0 * dm ** 2), 0.0, self.a * cp / (2.0 * dm)]])
        if self.b == 0.0:
            return D
        C = np.array([[1.0, 0.0, self.b * sp], [0.0, 1.0, self.b * cp], [0.0, 0.0, 1.0]])
        return D @ C

    def predict_body(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(ẑ, ∂z/∂q) at the pose q = (x_r, y_r, θ_r) in Karel's body frame."""
        rel = rel_from_body(q, self.D_C)
        return self.z_rel(rel), self.jac_rel(rel) @ T_BODY

    def predict(self, human, karel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ẑ, H = ∂z/∂H, J_R = ∂z/∂R) at the humanoid's and Karel's world poses."""
        rel = relative_pose(human, karel, self.D_C)
        A_H, A_R = relative_jacobians(human, karel, self.D_C)
        Dz = self.jac_rel(rel)
        return self.z_rel(rel), Dz @ A_H, Dz @ A_R

    def calibration_jacobian(self, rel) -> np.ndarray:
        """J_c = ∂(d̂, ê, ψ̂)/∂c (3×6): how the camera's calibration error c moves the geometric
        inversion of the features it produces, at the relative pose ``rel`` (first order).

        c = (δf (fraction of f), δc_u (px), δyaw (rad, left +), δlateral (m, left +),
        ε_u (px on u_I), ε_h (px on h_I)); at the marker centre (d_m, e_m, ψ), h_I = f·Dv/d_m:

            δf:   (−d_m, 0, −tan ψ)     δc_u, ε_u: (0, d_m/f, 0)     δyaw: (−e_m, d_m, −1)
            δlateral: (0, 1, 0)         ε_h: (−d_m/h_I, −e_m/h_I, −tan ψ/h_I)

        then through ∂(d, e, ψ)/∂(d_m, e_m, ψ) = C⁻¹. Pitch, roll, height and c_v move no feature
        to first order while the marker centre is at the camera's height (checked numerically).
        """
        dm, em, psi = self.centre(rel)
        h = self.f * self.Dv / dm
        tp = math.tan(max(-1.4, min(1.4, psi)))          # |ψ| ≤ 80°: the inversion's sin ψ is clipped
        J = np.array([[-dm, 0.0, -em, 0.0, 0.0, -dm / h],
                      [0.0, dm / self.f, dm, 1.0, dm / self.f, -em / h],
                      [-tp, 0.0, -1.0, 0.0, 0.0, -tp / h]])
        if self.b == 0.0:
            return J
        sp, cp = math.sin(psi), math.cos(psi)
        C_inv = np.array([[1.0, 0.0, -self.b * sp], [0.0, 1.0, -self.b * cp], [0.0, 0.0, 1.0]])
        return C_inv @ J

    # features
    def image_points(self, rel) -> dict[str, tuple[float, float]]:
        """The five marker points (u − c_u, v − c_v) in pixels: top, bottom, centre, left, right."""
        dm, em, psi = self.centre(rel)
        f, a = self.f, self.a
        vc = f * (self.cam_height - self.marker_height) / dm
        half_h = 0.5 * f * self.Dv / dm
        uc = f * em / dm
        ul = f * (em - a * math.cos(psi)) / (dm - a * math.sin(psi))
        ur = f * (em + a * math.cos(psi)) / (dm + a * math.sin(psi))
        return {"top": (uc, vc - half_h), "bottom": (uc, vc + half_h), "centre": (uc, vc),
                "left": (ul, vc), "right": (ur, vc)}

    @staticmethod
    def features_from_points(pts) -> np.ndarray:
        """(h_I, u_I, l1, l2) from the five points (see :meth:`image_points`)."""
        uc = pts["centre"][0]
        return np.array([pts["bottom"][1] - pts["top"][1], uc, uc - pts["left"][0], pts["right"][0] - uc])

    def features(self, rel) -> np.ndarray:
        """Exact (h_I, u_I, l1, l2) of §6 for a relative pose."""
        return self.features_from_points(self.image_points(rel))

    @staticmethod
    def z_from_features(feat) -> np.ndarray:
        h, u, l1, l2 = feat
        return np.array([h, u / h, l1 / (l1 + l2)])

    @staticmethod
    def feature_noise(feat, pixel_std_px: float) -> np.ndarray:
        """R_z (3×3) from independent pixel noise σ on the five points, first order."""
        h, u, l1, l2 = feat
        L = l1 + l2
        # z w.r.t. (v_top, v_bottom, u_centre, u_left, u_right)
        J = np.array([[-1.0, 1.0, 0.0, 0.0, 0.0],
                      [u / h ** 2, -u / h ** 2, 1.0 / h, 0.0, 0.0],
                      [0.0, 0.0, (l2 + l1) / L ** 2, -l2 / L ** 2, -l1 / L ** 2]])
        return pixel_std_px ** 2 * (J @ J.T)


# ----------------------------------------------- noise and initialization
def as_features(features) -> np.ndarray:
    """(h_I, u_I, l1, l2) as a float array, from a sequence or an object with those attributes
    (e.g. ``services.vision.features.MarkerFeatures``)."""
    if hasattr(features, "h_I"):
        features = (features.h_I, features.u_I, features.l1, features.l2)
    return np.asarray(features, dtype=float).reshape(-1)


def valid_features(feat) -> bool:
    return len(feat) == 4 and all(math.isfinite(v) for v in feat) and feat[0] > 0 and feat[2] > 0 and feat[3] > 0


def measurement_noise(feat, mm: MarkerMeasurement, config: HumanoidKFConfig) -> np.ndarray:
    """R_z for one detection, by the configured ``noise_mode`` (feature noise only)."""
    if config.noise_mode == "direct":
        return np.diag([config.z_std_h_px ** 2, config.z_std_u_ratio ** 2, config.z_std_l_ratio ** 2])
    return mm.feature_noise(feat, config.pixel_std_px)


def calibration_covariance(config: HumanoidKFConfig) -> np.ndarray:
    """Σ_c (6×6, diagonal) of c = (δf, δc_u, δyaw, δlateral, ε_u, ε_h) (:meth:`MarkerMeasurement.calibration_jacobian`):
    uniform tolerances of half-width w give σ = w/√3; the lens calibration's residual σ_res (RMS
    px per point) enters u_I as σ_res and h_I (two points) as √2·σ_res."""
    r3 = math.sqrt(3.0)
    res = config.calib_distortion_residual_px
    return np.diag([(config.calib_focal_halfwidth_frac / r3) ** 2,
                    (config.calib_principal_halfwidth_px / r3) ** 2,
                    (math.radians(config.calib_yaw_halfwidth_deg) / r3) ** 2,
                    (config.calib_lateral_halfwidth_m / r3) ** 2,
                    res ** 2, 2.0 * res ** 2])


def calibration_cov_rel(rel, mm: MarkerMeasurement, Sigma_c) -> np.ndarray:
    """J_c Σ_c J_cᵀ (3×3, in (d, e, ψ)): the relative pose's error from the camera's calibration."""
    J = mm.calibration_jacobian(rel)
    S = J @ np.asarray(Sigma_c) @ J.T
    return 0.5 * (S + S.T)


def invert(feat, mm: MarkerMeasurement) -> np.ndarray:
    """(d, e, ψ) of the humanoid's centre from features (h_I, u_I, l1, l2)."""
    h, u, l1, l2 = feat
    dm = mm.f * mm.Dv / h
    em = mm.Dv * u / h
    s = (2.0 * l1 / (l1 + l2) - 1.0) * dm / mm.a
    psi = math.asin(min(1.0, max(-1.0, s)))
    return mm.from_centre(dm, em, psi)


def inversion_covariance(rel, R_z, mm: MarkerMeasurement, psi_prior_std: float | None = None) -> np.ndarray:
    """Σ_rel of the inversion; with a ψ prior of std ``psi_prior_std`` (rad) if given."""
    J = mm.jac_rel(rel)
    info = J.T @ np.linalg.solve(R_z, J)
    # without a prior, a negligible 1e-9 rad⁻² keeps the matrix invertible when cos ψ = 0
    info[2, 2] += 1e-9 if psi_prior_std is None else 1.0 / psi_prior_std ** 2
    S = np.linalg.inv(info)
    return 0.5 * (S + S.T)


def initial_relative(feat, mm: MarkerMeasurement, config: HumanoidKFConfig) -> tuple[np.ndarray, np.ndarray]:
    """(d, e, ψ) and Σ_rel of one detection for initializing the filter: the inversion with the
    prior N(0, σ_ψ²) on ψ (``init_psi_prior_std_deg``), ψ at its MAP value."""
    rel = invert(feat, mm)
    psi_std = math.radians(config.init_psi_prior_std_deg)
    S_rel = inversion_covariance(rel, measurement_noise(feat, mm, config), mm, psi_std)
    rel = rel - S_rel[:, 2] * (rel[2] / psi_std ** 2)
    rel[2] = wrap_scalar(rel[2])
    return rel, S_rel
