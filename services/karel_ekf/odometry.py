"""Karel's wheel odometry (docs/thesis.md §3): exact arc model, Jacobians, noise.

State μ = (x, y, θ): Karel's centre in the world frame W (metres) and heading
(radians, counter-clockwise from +x). Inputs per sample: the wheel increments
Δθ_d (right) and Δθ_e (left) in radians; wheel radii r_d, r_e and separation b
in metres come from :class:`shared.models.KarelModel`.

    ΔL = (Δθ_d·r_d + Δθ_e·r_e) / 2            Δθ = (Δθ_d·r_d − Δθ_e·r_e) / b

Arc model without a branch (sinc(u) = sin u / u, smooth and exact at Δθ = 0):

    x' = x + ΔL·sinc(Δθ/2)·cos(θ + Δθ/2)
    y' = y + ΔL·sinc(Δθ/2)·sin(θ + Δθ/2)
    θ' = wrap(θ + Δθ)

Jacobians (k = sinc(Δθ/2), k' = sinc'(Δθ/2), φ = θ + Δθ/2):

    G = ∂g/∂μ = [[1, 0, −ΔL·k·sin φ], [0, 1, ΔL·k·cos φ], [0, 0, 1]]
    ∂g/∂(ΔL, Δθ) = [[k·cos φ, ΔL/2·(k'·cos φ − k·sin φ)],
                    [k·sin φ, ΔL/2·(k'·sin φ + k·cos φ)],
                    [0,       1                         ]]
    V = ∂g/∂(Δθ_d, Δθ_e) = ∂g/∂(ΔL, Δθ) · [[r_d/2, r_e/2], [r_d/b, −r_e/b]]

At Δθ = 0 (k = 1, k' = 0) G and V reduce to the thesis's G*, V*.

Noise (2.11, 2.22): the true increments are the measured ones plus zero-mean
Gaussian noise of std proportional to the increment, plus an optional floor σ₀:

    M = diag((α_d·|Δθ_d|)² + κ²·|Δθ_d| + σ₀², (α_e·|Δθ_e|)² + κ²·|Δθ_e| + σ₀²)

The thesis's term grows with the square of each increment, so summed over a
distance it shrinks with a faster wheel sample rate; the term κ²·|Δθ| (ours,
``wheel_var_per_rad``, default 0) is a random walk whose variance grows with
the distance turned, whatever the sample rate: slip on a real floor.

The floor (``wheel_std_floor_rad``) keeps V M Vᵀ from vanishing when Karel
stands still, so Σ̄ stays positive definite even after many updates have
squeezed Σ; with the default 1e-6 rad it adds a negligible ~(5e-8 m)² per step.
"""

from __future__ import annotations

import math

import numpy as np

from shared.geometry import wrap_scalar

_SERIES_U = 1e-2  # |u| below which sinc and sinc' use their Taylor series


def sinc(u: float) -> float:
    """sin(u)/u, with its series near 0 (error < 1e-20 there)."""
    if abs(u) < _SERIES_U:
        u2 = u * u
        return 1.0 - u2 / 6.0 * (1.0 - u2 / 20.0 * (1.0 - u2 / 42.0 * (1.0 - u2 / 72.0)))
    return math.sin(u) / u


def dsinc(u: float) -> float:
    """d sinc/du = (u·cos u − sin u)/u², series −u/3 + u³/30 − u⁵/840 + u⁷/45360 near 0."""
    if abs(u) < _SERIES_U:
        u2 = u * u
        return u * (-1.0 / 3.0 + u2 * (1.0 / 30.0 + u2 * (-1.0 / 840.0 + u2 / 45360.0)))
    return (u * math.cos(u) - math.sin(u)) / (u * u)


def body_increments(dtheta_r: float, dtheta_l: float, r_r: float, r_l: float, b: float) -> tuple[float, float]:
    """(ΔL m, Δθ rad) from the right and left wheel increments (rad)."""
    dL = 0.5 * (dtheta_r * r_r + dtheta_l * r_l)
    dth = (dtheta_r * r_r - dtheta_l * r_l) / b
    return dL, dth


def arc_step(mu, dL: float, dth: float) -> np.ndarray:
    """g(μ, ΔL, Δθ): the exact arc in sinc form."""
    x, y, th = mu
    k = sinc(0.5 * dth)
    phi = th + 0.5 * dth
    return np.array([x + dL * k * math.cos(phi), y + dL * k * math.sin(phi), wrap_scalar(th + dth)])


class ArcOdometry:
    """The odometry model bound to one robot's wheel geometry and noise gains.

    ``alpha_r``, ``alpha_l`` are dimensionless (std of a wheel increment per
    unit increment); ``floor_rad`` is σ₀ above.
    """

    def __init__(self, r_r: float, r_l: float, b: float,
                 alpha_r: float = 0.0, alpha_l: float = 0.0, floor_rad: float = 0.0, var_per_rad: float = 0.0):
        self.r_r, self.r_l, self.b = float(r_r), float(r_l), float(b)
        self.alpha_r, self.alpha_l, self.floor_rad = float(alpha_r), float(alpha_l), float(floor_rad)
        self.var_per_rad = float(var_per_rad)
        # ∂(ΔL, Δθ)/∂(Δθ_d, Δθ_e)
        self.W = np.array([[0.5 * r_r, 0.5 * r_l], [r_r / b, -r_l / b]])

    @classmethod
    def from_model(cls, karel, alpha_r: float = 0.0, alpha_l: float = 0.0, floor_rad: float = 0.0,
                   var_per_rad: float = 0.0):
        """From a :class:`shared.models.KarelModel`."""
        return cls(karel.wheel_radius_right_m, karel.wheel_radius_left_m, karel.wheel_separation_m,
                   alpha_r, alpha_l, floor_rad, var_per_rad)

    def body(self, dtheta_r: float, dtheta_l: float) -> tuple[float, float]:
        return body_increments(dtheta_r, dtheta_l, self.r_r, self.r_l, self.b)

    def g(self, mu, dtheta_r: float, dtheta_l: float) -> np.ndarray:
        """μ' = g(μ, Δθ_d, Δθ_e)."""
        return arc_step(mu, *self.body(dtheta_r, dtheta_l))

    def jacobians(self, mu, dtheta_r: float, dtheta_l: float) -> tuple[np.ndarray, np.ndarray]:
        """(G 3×3 = ∂g/∂μ, V 3×2 = ∂g/∂(Δθ_d, Δθ_e)) at (μ, increments)."""
        dL, dth = self.body(dtheta_r, dtheta_l)
        h = 0.5 * dth
        k, kp = sinc(h), dsinc(h)
        phi = mu[2] + h
        c, s = math.cos(phi), math.sin(phi)
        G = np.array([[1.0, 0.0, -dL * k * s], [0.0, 1.0, dL * k * c], [0.0, 0.0, 1.0]])
        B = np.array([[k * c, 0.5 * dL * (kp * c - k * s)],
                      [k * s, 0.5 * dL * (kp * s + k * c)],
                      [0.0, 1.0]])
        return G, B @ self.W

    def noise(self, dtheta_r: float, dtheta_l: float, scale: float = 1.0) -> np.ndarray:
        """M (2×2, rad²); ``scale`` multiplies the variances (disturbance injection)."""
        f2, k2 = self.floor_rad ** 2, self.var_per_rad
        return np.diag([scale * ((self.alpha_r * dtheta_r) ** 2 + k2 * abs(dtheta_r) + f2),
                        scale * ((self.alpha_l * dtheta_l) ** 2 + k2 * abs(dtheta_l) + f2)])

    def propagate(self, mu, Sigma, dtheta_r: float, dtheta_l: float,
                  scale: float = 1.0, fraction: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """(μ̄, Σ̄) = (g(μ, u), G Σ Gᵀ + V M Vᵀ), Σ̄ symmetrized.

        ``fraction`` f ∈ (0, 1]: apply the part f·u of a sample's increments
        u = (Δθ_d, Δθ_e), with noise f·M(u) (the sample's error spread evenly
        over its interval, so the parts' variances add up to the whole's).
        The arc parts compose to the whole arc; f = 1 is the plain step.
        """
        dr, dl = dtheta_r * fraction, dtheta_l * fraction
        G, V = self.jacobians(mu, dr, dl)
        M = self.noise(dtheta_r, dtheta_l, scale) * fraction
        S = G @ Sigma @ G.T + V @ M @ V.T
        return self.g(mu, dr, dl), 0.5 * (S + S.T)
