"""The marker's image features as a function of the humanoid's relative pose (docs/thesis.md §2, §6).

Relative pose (§2), planar, of the humanoid seen from Karel's camera:

- ``d``: depth along Karel's heading from the camera centre (m),
- ``e``: lateral offset, positive to Karel's right (m),
- ``psi``: relative heading θ_H − θ_R, wrapped to [−π, π) (rad); the marker
  faces the camera squarely at ψ = 0.

Features (§6), in pixels, horizontal ones measured from the principal point:

- ``h_I``: image length of the vertical diagonal,
- ``u_I``: u of the diagonals' intersection minus c_u (positive to the right),
- ``l1``, ``l2``: horizontal image extent of the left and right halves of the
  horizontal diagonal (intersection to the image-left / image-right vertex).

For the level camera (pitch 0, the default) the model below is exact for any
marker height: the vertical diagonal is then vertical in the image and
``l1``/``l2`` are differences of u. The detector measures exactly these
quantities. With pitch ≠ 0 the rhombus is seen through a tilted image plane
and the §6 formulas are only approximate (errors grow with |pitch| and with
the marker's height off the camera's height).

The humanoid's right-hand vertex sits at (e + a·cos ψ, d + a·sin ψ) in the
(lateral, depth) plane, a = Dh/2, which gives

    h_I = f·Dv/d,   u_I = f·e/d,
    l1 = f·a·(d·cos ψ − e·sin ψ) / (d·(d − a·sin ψ)),
    l2 = f·a·(d·cos ψ − e·sin ψ) / (d·(d + a·sin ψ)),

so that u_I/h_I = e/Dv and l1/l_I = (d + a·sin ψ)/(2d) exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from shared.geometry import wrap_scalar
from shared.models import CameraModel, MarkerModel


@dataclass(frozen=True)
class MarkerFeatures:
    """§6 image features in pixels (u_I from the principal point, + right)."""
    h_I: float
    u_I: float
    l1: float
    l2: float

    @property
    def l_I(self) -> float:
        return self.l1 + self.l2

    @property
    def z(self) -> tuple[float, float, float]:
        """The thesis's measurement vector (h_I, u_I/h_I, l1/l_I)."""
        return (self.h_I, self.u_I / self.h_I, self.l1 / self.l_I)


def relative_from_poses(karel_pose: Sequence[float], humanoid_pose: Sequence[float],
                        camera: CameraModel) -> tuple[float, float, float]:
    """(d, e, ψ) of the humanoid's centre from world poses (x, y, θ), docs/thesis.md §2."""
    xr, yr, tr = (float(v) for v in karel_pose)
    xh, yh, th = (float(v) for v in humanoid_pose)
    c, s = math.cos(tr), math.sin(tr)
    dx, dy = xh - xr, yh - yr
    d = dx * c + dy * s - camera.offset_m
    e = dx * s - dy * c
    return d, e, wrap_scalar(th - tr)


def marker_centre_relative(d: float, e: float, psi: float, marker: MarkerModel) -> tuple[float, float]:
    """(d, e) of the rhombus centre, ``back_offset_m`` behind the humanoid's centre.

    The humanoid's heading in the (lateral e, depth d) plane is (−sin ψ, cos ψ).
    With the default back_offset_m = 0 this is (d, e) unchanged.
    """
    b = marker.back_offset_m
    return d - b * math.cos(psi), e + b * math.sin(psi)


def features_from_relative(d: float, e: float, psi: float, camera: CameraModel,
                           marker: MarkerModel) -> MarkerFeatures:
    """Exact §6 features for the humanoid at (d, e, ψ) (its centre; m, m, rad).

    Raises ValueError when the marker (or a side vertex) is not in front of
    the camera, or when its face is seen edge-on or from behind (viewing
    angle ≥ 90°, where l1 and l2 would turn negative).
    """
    dm, em = marker_centre_relative(d, e, psi, marker)
    a = marker.diag_h_m / 2.0
    f = camera.focal_px
    s, c = math.sin(psi), math.cos(psi)
    if dm <= 0 or dm - a * abs(s) <= 0:
        raise ValueError(f"marker not in front of the camera (d = {dm:.3f} m)")
    num = f * a * (dm * c - em * s)
    if num <= 0:
        raise ValueError("marker seen edge-on or from behind")
    return MarkerFeatures(h_I=f * marker.diag_v_m / dm, u_I=f * em / dm,
                          l1=num / (dm * (dm - a * s)), l2=num / (dm * (dm + a * s)))


def features_from_poses(karel_pose: Sequence[float], humanoid_pose: Sequence[float],
                        camera: CameraModel, marker: MarkerModel) -> MarkerFeatures:
    """Exact §6 features from world poses (x, y, θ) of Karel and the humanoid."""
    return features_from_relative(*relative_from_poses(karel_pose, humanoid_pose, camera), camera, marker)


def invert_features(features: MarkerFeatures, camera: CameraModel,
                    marker: MarkerModel) -> tuple[float, float, float]:
    """Geometric inversion of the §6 model: (h_I, u_I, l1, l2) -> (d, e, ψ) of the humanoid centre.

    d = f·Dv/h_I, e = Dv·u_I/h_I, and ψ from l1/l_I = (d + (Dh/2)·sin ψ)/(2d),
    taking the solution with |ψ| ≤ 90° (marker facing the camera); the sine is
    clipped to [−1, 1]. Exact inverse of :func:`features_from_relative`.
    """
    if features.h_I <= 0 or features.l_I <= 0:
        raise ValueError("h_I and l_I must be positive")
    dm = camera.focal_px * marker.diag_v_m / features.h_I
    em = marker.diag_v_m * features.u_I / features.h_I
    a = marker.diag_h_m / 2.0
    sin_psi = dm * (2.0 * features.l1 / features.l_I - 1.0) / a
    psi = math.asin(max(-1.0, min(1.0, sin_psi)))
    b = marker.back_offset_m  # undo marker_centre_relative
    return dm + b * math.cos(psi), em - b * math.sin(psi), psi


def viewing_angle(d: float, e: float, psi: float) -> float:
    """Angle (rad, ≥ 0) between the marker's normal and the line of sight to the camera.

    With bearing b = atan2(e, d), the camera sees the marker's face at |b + ψ|
    off its normal (0 = square on; > 90° = from behind).
    """
    return abs(wrap_scalar(math.atan2(e, d) + psi))
