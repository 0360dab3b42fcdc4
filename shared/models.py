"""Physical models shared by simulation, drivers, estimators and planner.

One place for the numbers that must agree across processes: the camera
(THESIS.md §2), the marker (§6), the floor grid (§4.1), Karel's wheels (§3) and
the humanoid's gait (§6). Every deploy file carries them under ``[model.*]``.

Frames. Karel's frame K: x forward along the heading, y to the left, z up,
origin at Karel's centre on the floor. The camera sits at (offset_m, 0,
height_m) in K, optical axis along +x of K tilted down by ``pitch_deg``.
Camera frame C (OpenCV): x right, y down, z forward. Pixels (u, v) with u to
the right and v down; ``u - cu_px`` is the "u measured from the principal
point" of THESIS.md §6.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CameraModel:
    width_px: int = 640
    height_px: int = 480
    focal_px: float = 200.0
    cu_px: float = 320.0
    cv_px: float = 240.0
    height_m: float = 0.30
    offset_m: float = 0.08
    pitch_deg: float = 0.0

    def validate(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0 or self.focal_px <= 0:
            raise ValueError("image size and focal length must be positive")
        if self.height_m <= 0:
            raise ValueError("height_m must be positive")

    @property
    def pitch_rad(self) -> float:
        return math.radians(self.pitch_deg)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.focal_px, 0, self.cu_px], [0, self.focal_px, self.cv_px], [0, 0, 1.0]])

    @property
    def R_ck(self) -> np.ndarray:
        """Rotation taking Karel-frame vectors into the camera frame."""
        p = self.pitch_rad
        c, s = math.cos(p), math.sin(p)
        # rows: camera x (right), y (down), z (forward) expressed in K
        return np.array([[0.0, -1.0, 0.0], [-s, 0.0, -c], [c, 0.0, -s]])

    @property
    def t_k(self) -> np.ndarray:
        """Camera centre in Karel's frame."""
        return np.array([self.offset_m, 0.0, self.height_m])

    def karel_to_camera(self, pts_k: np.ndarray) -> np.ndarray:
        """(N,3) points in K -> (N,3) points in C."""
        return (np.asarray(pts_k, float) - self.t_k) @ self.R_ck.T

    def camera_to_pixels(self, pts_c: np.ndarray) -> np.ndarray:
        """(N,3) camera points (z > 0) -> (N,2) pixels."""
        pts_c = np.asarray(pts_c, float)
        z = pts_c[:, 2]
        return np.stack([self.cu_px + self.focal_px * pts_c[:, 0] / z,
                         self.cv_px + self.focal_px * pts_c[:, 1] / z], axis=1)

    def project(self, pts_k: np.ndarray) -> np.ndarray:
        """(N,3) points in K -> (N,2) pixels (caller ensures they are in front)."""
        return self.camera_to_pixels(self.karel_to_camera(pts_k))

    def floor_homography(self) -> np.ndarray:
        """3x3 H with [u, v, 1]^T ~ H [x_k, y_k, 1]^T for floor points (z = 0)."""
        R = self.R_ck
        t = -R @ self.t_k
        return self.K @ np.column_stack([R[:, 0], R[:, 1], t])

    def pixels_to_floor(self, uv: np.ndarray) -> np.ndarray:
        """(N,2) pixels -> (N,2) floor points (x_k, y_k); NaN above the horizon."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        rays_c = np.column_stack([(uv[:, 0] - self.cu_px) / self.focal_px,
                                  (uv[:, 1] - self.cv_px) / self.focal_px,
                                  np.ones(len(uv))])
        rays_k = rays_c @ self.R_ck  # R^T applied to each row
        s = -self.height_m / rays_k[:, 2]
        out = self.t_k[:2] + s[:, None] * rays_k[:, :2]
        out[~(rays_k[:, 2] < -1e-9)] = np.nan
        return out

    @property
    def horizon_v_px(self) -> float:
        """Image row of the horizon (floor is below it)."""
        return self.cv_px - self.focal_px * math.tan(self.pitch_rad)


@dataclass(frozen=True)
class MarkerModel:
    """Rhombus on the humanoid's back (THESIS.md §6)."""
    diag_v_m: float = 0.12
    diag_h_m: float = 0.08
    centre_height_m: float = 0.30
    patch_width_m: float = 0.14     # light patch around the rhombus
    patch_height_m: float = 0.18
    back_offset_m: float = 0.0      # marker plane behind the humanoid's centre

    def validate(self) -> None:
        if self.diag_v_m <= 0 or self.diag_h_m <= 0:
            raise ValueError("marker diagonals must be positive")
        if self.patch_width_m <= self.diag_h_m or self.patch_height_m <= self.diag_v_m:
            raise ValueError("the light patch must be larger than the rhombus")


@dataclass(frozen=True)
class FloorGrid:
    """Known floor lines: x = k*spacing and y = k*spacing inside the area."""
    x_min_m: float = 0.0
    x_max_m: float = 10.0
    y_min_m: float = 0.0
    y_max_m: float = 7.0
    spacing_m: float = 1.0
    line_width_m: float = 0.02

    def validate(self) -> None:
        if self.x_max_m <= self.x_min_m or self.y_max_m <= self.y_min_m or self.spacing_m <= 0:
            raise ValueError("bad floor grid extent or spacing")

    def lines(self) -> list[tuple[float, float]]:
        """World lines as (beta, c): n·p = c with n = (cos beta, sin beta)."""
        out = []
        for k in range(math.ceil(self.x_min_m / self.spacing_m - 1e-9),
                       math.floor(self.x_max_m / self.spacing_m + 1e-9) + 1):
            out.append((0.0, k * self.spacing_m))
        for k in range(math.ceil(self.y_min_m / self.spacing_m - 1e-9),
                       math.floor(self.y_max_m / self.spacing_m + 1e-9) + 1):
            out.append((math.pi / 2, k * self.spacing_m))
        return out


@dataclass(frozen=True)
class KarelModel:
    """Differential drive (THESIS.md §3)."""
    wheel_radius_right_m: float = 0.05
    wheel_radius_left_m: float = 0.05
    wheel_separation_m: float = 0.30
    ticks_per_rev: int = 4096
    footprint_radius_m: float = 0.15
    max_wheel_speed_radps: float = 12.0

    def validate(self) -> None:
        if min(self.wheel_radius_right_m, self.wheel_radius_left_m, self.wheel_separation_m) <= 0:
            raise ValueError("wheel radii and separation must be positive")
        if self.ticks_per_rev <= 0:
            raise ValueError("ticks_per_rev must be positive")

    @property
    def rad_per_tick(self) -> float:
        return 2.0 * math.pi / self.ticks_per_rev

    def wheel_speeds(self, v_mps: float, w_radps: float) -> tuple[float, float]:
        """Right and left wheel speeds (rad/s) for body speeds (v, w): THESIS.md §3 inverted."""
        half = w_radps * self.wheel_separation_m / 2
        return (v_mps + half) / self.wheel_radius_right_m, (v_mps - half) / self.wheel_radius_left_m


@dataclass(frozen=True)
class HumanoidModel:
    """Robosapien gait (THESIS.md §6) and body for rendering and collisions."""
    walk_speed_mps: float = 0.08
    turn_rate_radps: float = 0.5
    footprint_radius_m: float = 0.12
    body_width_m: float = 0.22
    body_depth_m: float = 0.10
    body_height_m: float = 0.38

    def validate(self) -> None:
        if self.walk_speed_mps <= 0 or self.turn_rate_radps <= 0:
            raise ValueError("walk speed and turn rate must be positive")


@dataclass(frozen=True)
class Models:
    camera: CameraModel = field(default_factory=CameraModel)
    marker: MarkerModel = field(default_factory=MarkerModel)
    floor: FloorGrid = field(default_factory=FloorGrid)
    karel: KarelModel = field(default_factory=KarelModel)
    humanoid: HumanoidModel = field(default_factory=HumanoidModel)
