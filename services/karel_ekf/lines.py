"""Floor-line measurement model (docs/thesis.md §4.1) and data association.

A world line n·p = c, n = (cos β, sin β), seen from Karel's pose μ = (x, y, θ)
is, in Karel's frame K (x forward, y left, metres), the line
x·cos α + y·sin α = ρ with

    ρ_raw = c − x·cos β − y·sin β        α_raw = β − θ
    H_raw = ∂(ρ, α)/∂μ = [[−cos β, −sin β, 0], [0, 0, −1]]

(ρ, α) and (−ρ, α + π) are the same line. **Normalization**: a measurement is
stored with ρ ≥ 0 (α flipped by π when ρ < 0). A prediction is written in the
representation with sign s ∈ {+1, −1}: ρ̂ = s·ρ_raw, α̂ = wrap(α_raw + (1−s)·π/2),
H = diag(s, 1)·H_raw. :func:`predict_line` uses s = sign(ρ_raw) (plain ρ ≥ 0
normalization). For the innovation (:func:`innovation`, :class:`LineMap`) s is
chosen so that α̂ is the representation nearest the measured α (s = sign of
cos(α_z − α_raw)). Away from ρ = 0 this is the same as normalizing both sides;
when Karel stands on a line (ρ ≈ 0) it keeps the innovation small and
continuous where independent normalization would jump by (2ρ, π).

Innovation ν = (ρ_z − ρ̂, wrap(α_z − α̂)); S = H Σ Hᵀ + R; d² = νᵀ S⁻¹ ν.
Association: the grid line with the smallest d², accepted if d² ≤ χ²₂(gate_prob)
and the second-smallest d² (the neighbouring grid line) exceeds
χ²₂(ambiguity_prob): a detection that two grid lines could explain is not used.

Calibration floor (:func:`calibration_noise`). A line z = (ρ, α) of K lies at
the signed distance r = ρ − D·cos α − l·sin α from the camera's foot point
(D, l) = (offset_m, lateral_m). Back-projecting through a camera at height h
whose pitch is off by δθ moves a floor point p (from the foot point, x
forward) by δp = −δθ·(h·e_x + (x/h)·p) (from x = h·cot(depression)), and a
height error δh scales the floor about the foot point by δh/h. For the line:

    J_θ = ∂(ρ, α)/∂θ = (−cos α·(h² + r²)/h + J_θα·(l·cos α − D·sin α),  J_θα),
          J_θα = −sin α·r/h        (the rotation about the foot point moves ρ, taken from Karel's centre)
    J_h = ∂(ρ, α)/∂h = (r/h, 0)
    J_t = ∂(ρ, α)/∂t = (−v·cos α, −ω)          (Karel moving at v, ω; stamp error)

    R_floor = diag(σ_ρ0², σ_α0²) + σ_θ² J_θ J_θᵀ + σ_h² J_h J_hᵀ + σ_t² J_t J_tᵀ

so σ_ρ grows as (h² + r²)/h·σ_θ (≈ r²) and σ_α as r/h·σ_θ (≈ r) with range.
The errors are constant over a run: by default the EKF carries them as states
b = (assumed − true pitch, assumed − true height, true capture time − stamp),
z ≈ h(pose) + C b with C = [J_θ J_h J_t] (:func:`calibration_jacobians`), and
R_floor (white noise, ``calibration_states = "off"``) is only the old way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.geometry import wrap, wrap_scalar


def normalize_line(rho: float, alpha: float) -> tuple[float, float]:
    """(ρ, α) with ρ ≥ 0 and α in [−π, π)."""
    if rho < 0.0:
        return -rho, wrap_scalar(alpha + math.pi)
    return rho, wrap_scalar(alpha)


def predict_line(pose, beta: float, c: float) -> tuple[np.ndarray, np.ndarray]:
    """Predicted (ρ ≥ 0, α) of world line (β, c) from ``pose`` and H (2×3)."""
    x, y, th = pose
    cb, sb = math.cos(beta), math.sin(beta)
    rho = c - x * cb - y * sb
    s = -1.0 if rho < 0.0 else 1.0
    alpha = wrap_scalar(beta - th + (0.0 if s > 0 else math.pi))
    H = np.array([[-s * cb, -s * sb, 0.0], [0.0, 0.0, -1.0]])
    return np.array([s * rho, alpha]), H


def innovation(z, pose, beta: float, c: float) -> tuple[np.ndarray, np.ndarray]:
    """ν = z − ĥ(pose) (angle wrapped) and H, in the representation matching z."""
    x, y, th = pose
    cb, sb = math.cos(beta), math.sin(beta)
    rho_raw, alpha_raw = c - x * cb - y * sb, beta - th
    s = 1.0 if math.cos(z[1] - alpha_raw) >= 0.0 else -1.0
    alpha_hat = alpha_raw + (0.0 if s > 0 else math.pi)
    nu = np.array([z[0] - s * rho_raw, wrap_scalar(z[1] - alpha_hat)])
    H = np.array([[-s * cb, -s * sb, 0.0], [0.0, 0.0, -1.0]])
    return nu, H


def calibration_jacobians(z, camera_offset_m: float, camera_lateral_m: float, camera_height_m: float,
                          v_mps: float = 0.0, w_radps: float = 0.0) -> np.ndarray:
    """C = [J_θ J_h J_t] (2×3): ∂(ρ, α) of detection z = (ρ, α) per unit calibration error.

    Columns: the camera's pitch (per rad), its height (per m), the frame's
    stamp (per s), in the representation of z. With the calibration errors
    b = (assumed − true pitch, assumed − true height, true capture time − stamp)
    the detection is z ≈ h(pose) + C·b (docs/estimators.md §2).
    """
    rho, alpha = float(z[0]), float(z[1])
    ca, sa = math.cos(alpha), math.sin(alpha)
    h = camera_height_m
    r = rho - camera_offset_m * ca - camera_lateral_m * sa
    j_alpha = -sa * r / h
    # ρ is measured from Karel's centre: the line's rotation about the foot point moves it by Δα·τ·(D, l)
    j_th0 = -ca * (h * h + r * r) / h + j_alpha * (-camera_offset_m * sa + camera_lateral_m * ca)
    return np.array([[j_th0, r / h, -v_mps * ca], [j_alpha, 0.0, -w_radps]])


# The camera's further calibration errors (docs/estimators.md §2), each b = assumed − true:
# yaw, roll (rad), lateral mount offset (m), principal point cx, cy (px), focal length (px).
CAMERA_ERRORS = ("yaw", "roll", "lateral", "cx", "cy", "focal")


@dataclass(frozen=True)
class CameraGeometry:
    """What the line Jacobians need of the assumed camera, all in Karel's frame K.

    ``pitch_axis``, ``roll_axis``: rotation axes (unit, K) of an increase of the pitch and the roll
    (yaw's is e_z); ``optical``, ``cam_x``, ``cam_y``: the camera's z (forward), x (right), y (down) axes.
    """
    offset_m: float
    lateral_m: float
    height_m: float
    focal_px: float
    pitch_axis: tuple[float, float, float]
    roll_axis: tuple[float, float, float]
    optical: tuple[float, float, float]
    cam_x: tuple[float, float, float]
    cam_y: tuple[float, float, float]

    @classmethod
    def from_camera(cls, cam) -> CameraGeometry:
        """From a :class:`shared.models.CameraModel` (R_ck = Rz(roll)·Rx(pitch)·R0·Rz_K(yaw)ᵀ).

        Pitch turns the camera about its own x before the roll: in K about Rz(yaw)·e_y (down positive);
        roll turns it about the optical axis, right-handed in C, i.e. about −z_C in K.
        """
        R = np.asarray(cam.R_ck, float)             # rows: camera x, y, z in K
        psi = math.radians(getattr(cam, "yaw_deg", 0.0))
        tup = lambda v: tuple(float(x) for x in v)  # noqa: E731
        return cls(float(cam.offset_m), float(cam.lateral_m), float(cam.height_m), float(cam.focal_px),
                   (-math.sin(psi), math.cos(psi), 0.0), tup(-R[2]), tup(R[2]), tup(R[0]), tup(R[1]))


def camera_jacobians(z, geom: CameraGeometry, names=CAMERA_ERRORS) -> np.ndarray:
    """∂(ρ, α)/∂b (2×k) of detection z for the named errors (``CAMERA_ERRORS``, and "pitch", "height").

    Derivation (docs/estimators.md §2): a floor point p seen along d = p − c (c the camera centre,
    height h) is back-projected by the assumed camera along d + δd; with a centre error δc and
    δd = G d to first order it lands at p' = p + δc_xy + (G d)_xy + d_xy·(δc_z + (G d)_z)/h.
    On the line n·p = ρ (t = e_z × n, p = ρ n + τ t) the normal shift n·δp is linear in τ:
    δρ its value at τ = 0, δα = −its slope. With r = ρ − n·c_xy, τ_c = t·c_xy, m = n + (r/h) e_z:

    - a rotation by ω = b·w (G d = ω × d; w the rotation axis of the parameter):
      J_α = w_z − (r/h) w·n,  J_ρ = −(h² + r²)/h · w·t + τ_c J_α;
    - a ray shear G d = k (a·d) u (principal point: k = −1/f, u = x_C or y_C; focal: k = 1/f, u = a;
      a the optical axis): g = k m·u, J_α = −g a·t, J_ρ = g (r a·n − h a_z) + τ_c J_α;
    - a centre shift: lateral J = (sin α, 0), height J = (r/h, 0).
    """
    rho, alpha = float(z[0]), float(z[1])
    ca, sa = math.cos(alpha), math.sin(alpha)
    D, l, h, f = geom.offset_m, geom.lateral_m, geom.height_m, geom.focal_px
    r = rho - D * ca - l * sa
    tau_c = -D * sa + l * ca
    n, t = (ca, sa, 0.0), (-sa, ca, 0.0)
    m = (ca, sa, r / h)
    dot = lambda u, v: u[0] * v[0] + u[1] * v[1] + u[2] * v[2]  # noqa: E731

    def rotation(w):
        ja = w[2] - r / h * dot(w, n)
        return -(h * h + r * r) / h * dot(w, t) + tau_c * ja, ja

    def shear(k, u):
        a = geom.optical
        g = k * dot(m, u)
        ja = -g * dot(a, t)
        return g * (r * dot(a, n) - h * a[2]) + tau_c * ja, ja

    cols = {"pitch": lambda: rotation(geom.pitch_axis), "yaw": lambda: rotation((0.0, 0.0, 1.0)),
            "roll": lambda: rotation(geom.roll_axis), "height": lambda: (r / h, 0.0),
            "lateral": lambda: (sa, 0.0), "cx": lambda: shear(-1.0 / f, geom.cam_x),
            "cy": lambda: shear(-1.0 / f, geom.cam_y), "focal": lambda: shear(1.0 / f, geom.optical)}
    out = np.empty((2, len(names)))
    for j, name in enumerate(names):
        out[:, j] = cols[name]()
    return out


def calibration_noise(z, camera_offset_m: float, camera_lateral_m: float, camera_height_m: float,
                      pitch_std_rad: float, height_std_m: float, min_rho_std_m: float = 0.0,
                      min_alpha_std_rad: float = 0.0, v_mps: float = 0.0, w_radps: float = 0.0,
                      stamp_std_s: float = 0.0) -> np.ndarray:
    """R_floor (2×2, m², m·rad, rad²) of a detection z = (ρ, α) from the calibration and stamp errors.

    See the module docstring: J_θ, J_h, J_t of (ρ, α) with respect to the
    camera's pitch, its height and the frame's stamp, taken as white noise
    (``calibration_states = "off"``): diag(σ_ρ0², σ_α0²) + C diag(σ_θ², σ_h², σ_t²) Cᵀ.
    """
    C = calibration_jacobians(z, camera_offset_m, camera_lateral_m, camera_height_m, v_mps, w_radps)
    j_th, j_h, j_t = C[:, 0], C[:, 1], C[:, 2]
    return (np.diag([min_rho_std_m ** 2, min_alpha_std_rad ** 2]) + pitch_std_rad ** 2 * np.outer(j_th, j_th)
            + height_std_m ** 2 * np.outer(j_h, j_h) + stamp_std_s ** 2 * np.outer(j_t, j_t))


@dataclass(frozen=True)
class Association:
    """Best grid line for one detection: index into the map, d², ν, H, S; and the runner-up's d²."""
    index: int
    d2: float
    nu: np.ndarray
    H: np.ndarray
    S: np.ndarray
    d2_second: float = math.inf


class LineMap:
    """The known world lines, vectorized for association over the whole grid.

    ``lines`` is a sequence of (β rad, c m) — e.g. ``FloorGrid.lines()`` — or
    any object with a ``lines()`` method returning one.
    """

    def __init__(self, lines):
        if hasattr(lines, "lines"):
            lines = lines.lines()
        arr = np.asarray(list(lines), dtype=float).reshape(-1, 2)
        if len(arr) == 0:
            raise ValueError("a line map needs at least one line")
        self.beta, self.c = arr[:, 0].copy(), arr[:, 1].copy()
        self.cos_b, self.sin_b = np.cos(self.beta), np.sin(self.beta)

    def __len__(self) -> int:
        return len(self.beta)

    def innovations(self, z, pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For every map line: ν (N,2), sign s (N,), H (N,2,3), representation matching z."""
        x, y, th = pose
        rho_raw = self.c - x * self.cos_b - y * self.sin_b
        alpha_raw = self.beta - th
        s = np.where(np.cos(z[1] - alpha_raw) >= 0.0, 1.0, -1.0)
        nu = np.empty((len(self), 2))
        nu[:, 0] = z[0] - s * rho_raw
        nu[:, 1] = wrap(z[1] - alpha_raw - np.where(s > 0, 0.0, math.pi))
        H = np.zeros((len(self), 2, 3))
        H[:, 0, 0] = -s * self.cos_b
        H[:, 0, 1] = -s * self.sin_b
        H[:, 1, 2] = -1.0
        return nu, s, H

    def associate(self, z, pose, Sigma, R, cross=None) -> Association:
        """The map line nearest to detection z = (ρ ≥ 0, α) in Mahalanobis distance (and the runner-up's d²).

        ``cross``: X (3×2), the pose's cross-covariance with the rest of the
        measurement (Σ_pb Cᵀ for the calibration states); S gains H X + Xᵀ Hᵀ.
        ``R`` then holds everything independent of the map line (C Σ_bb Cᵀ + R).
        """
        nu, s, H = self.innovations(z, pose)
        a, b = H[:, 0, 0], H[:, 0, 1]
        # S = H Σ Hᵀ + R in closed form (H's rows: (a, b, 0) and (0, 0, −1))
        s11 = a * a * Sigma[0, 0] + 2 * a * b * Sigma[0, 1] + b * b * Sigma[1, 1] + R[0, 0]
        s12 = -(a * Sigma[0, 2] + b * Sigma[1, 2]) + R[0, 1]
        s22 = Sigma[2, 2] + R[1, 1]
        if cross is not None:               # + H X + Xᵀ Hᵀ
            X = cross
            s11 = s11 + 2.0 * (a * X[0, 0] + b * X[1, 0])
            s12 = s12 + (a * X[0, 1] + b * X[1, 1]) - X[2, 0]
            s22 = s22 - 2.0 * X[2, 1]
        det = s11 * s22 - s12 * s12
        d2 = (s22 * nu[:, 0] ** 2 - 2 * s12 * nu[:, 0] * nu[:, 1] + s11 * nu[:, 1] ** 2) / det
        i = int(np.argmin(d2))
        S = np.array([[s11[i], s12[i]], [s12[i], s22]])
        second = float(np.partition(d2, 1)[1]) if len(d2) > 1 else math.inf
        return Association(i, float(d2[i]), nu[i].copy(), H[i].copy(), S, second)

    def nearest_plain(self, z, pose, max_angle_rad: float) -> int | None:
        """Geometric baseline: among lines within ``max_angle_rad`` of z's α, the
        one with the smallest |ρ_z − ρ̂| (plain distance, no covariance)."""
        nu, _, _ = self.innovations(z, pose)
        ok = np.abs(nu[:, 1]) <= max_angle_rad
        if not ok.any():
            return None
        cost = np.where(ok, np.abs(nu[:, 0]), np.inf)
        return int(np.argmin(cost))
