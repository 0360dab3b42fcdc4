"""Physical models shared by simulation, drivers, estimators and planner.

One place for the numbers that must agree across processes: the camera
(docs/thesis.md §2), the marker (§6), the floor grid (§4.1), Karel's wheels (§3) and
the humanoid's gait (§6). Every deploy file carries them under ``[model.*]``.

Frames. Karel's frame K: x forward along the heading, y to the left, z up,
origin at Karel's centre on the floor. The camera sits at (offset_m,
lateral_m, height_m) in K, optical axis along +x of K tilted down by
``pitch_deg`` (and yawed / rolled by ``yaw_deg`` / ``roll_deg``, see
:class:`CameraModel`).
Camera frame C (OpenCV): x right, y down, z forward. Pixels (u, v) with u to
the right and v down; ``u - cu_px`` is the "u measured from the principal
point" of docs/thesis.md §6.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Annotated

import numpy as np

from shared.config import Positive, PositiveInt, Range


@dataclass(frozen=True)
class CameraModel:
    """The *assumed* (calibrated) camera: pinhole K, OpenCV lens distortion, 6-DOF mount on Karel.

    Mount (same convention as the simulator's ``services/world/lens.py``):
    the camera is yawed about K's z (``yaw_deg``, left positive), pitched down
    about its own x (``pitch_deg``, down positive), then rolled about its
    optical axis (``roll_deg``, right-handed about +z_C)::

        R_ck = Rz(roll) · Rx(pitch) · R0 · Rz_K(yaw)ᵀ,   p_C = R_ck (p_K − t_K)
        t_K = (offset_m, lateral_m, height_m)

    R0 maps K to a level camera looking along +x_K. Lens: OpenCV's
    (k1, k2, p1, p2, k3) on normalized coordinates; the projection methods
    here are the *ideal* pinhole (K only): vision undistorts the image first
    (``services/vision/pipeline.py``), after which every pixel obeys them.
    With the new keys at 0 every number equals the level/pitched model of
    before (tests/unit/test_vision_distortion.py).
    """
    width_px: PositiveInt = 640
    height_px: PositiveInt = 480
    focal_px: Positive = 200.0
    cu_px: float = 320.0
    cv_px: float = 240.0
    height_m: Positive = 0.30
    offset_m: float = 0.08
    pitch_deg: Annotated[float, Range(gt=-60, lt=60)] = 0.0
    lateral_m: float = 0.0          # camera centre to the left of Karel's axis (m)
    roll_deg: Annotated[float, Range(ge=-45, le=45)] = 0.0    # about the optical axis (deg)
    yaw_deg: Annotated[float, Range(ge=-45, le=45)] = 0.0     # about K's z, left positive (deg)
    k1: float = 0.0                 # OpenCV distortion coefficients (dimensionless)
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    @property
    def pitch_rad(self) -> float:
        return math.radians(self.pitch_deg)

    @property
    def distortion(self) -> np.ndarray:
        """OpenCV's (k1, k2, p1, p2, k3)."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    @property
    def has_distortion(self) -> bool:
        return any(c != 0.0 for c in (self.k1, self.k2, self.p1, self.p2, self.k3))

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.focal_px, 0, self.cu_px], [0, self.focal_px, self.cv_px], [0, 0, 1.0]])

    @cached_property
    def R_ck(self) -> np.ndarray:
        """Rotation taking Karel-frame vectors into the camera frame: Rz(roll)·Rx(pitch)·R0·Rz_K(yaw)ᵀ."""
        p = self.pitch_rad
        c, s = math.cos(p), math.sin(p)
        # Rx(pitch)·R0; rows: camera x (right), y (down), z (forward) expressed in K
        R = np.array([[0.0, -1.0, 0.0], [-s, 0.0, -c], [c, 0.0, -s]])
        if self.roll_deg != 0.0:
            r = math.radians(self.roll_deg)
            R = np.array([[math.cos(r), -math.sin(r), 0.0], [math.sin(r), math.cos(r), 0.0], [0.0, 0.0, 1.0]]) @ R
        if self.yaw_deg != 0.0:
            y = math.radians(self.yaw_deg)
            R = R @ np.array([[math.cos(y), -math.sin(y), 0.0], [math.sin(y), math.cos(y), 0.0], [0.0, 0.0, 1.0]]).T
        R.setflags(write=False)
        return R

    @property
    def t_k(self) -> np.ndarray:
        """Camera centre in Karel's frame."""
        return np.array([self.offset_m, self.lateral_m, self.height_m])

    def karel_to_camera(self, pts_k: np.ndarray) -> np.ndarray:
        """(N,3) points in K -> (N,3) points in C."""
        return (np.asarray(pts_k, float) - self.t_k) @ self.R_ck.T

    def camera_to_pixels(self, pts_c: np.ndarray) -> np.ndarray:
        """(N,3) camera points (z > 0) -> (N,2) ideal (undistorted) pixels."""
        pts_c = np.asarray(pts_c, float)
        z = pts_c[:, 2]
        return np.stack([self.cu_px + self.focal_px * pts_c[:, 0] / z,
                         self.cv_px + self.focal_px * pts_c[:, 1] / z], axis=1)

    def project(self, pts_k: np.ndarray) -> np.ndarray:
        """(N,3) points in K -> (N,2) ideal pixels (caller ensures they are in front)."""
        return self.camera_to_pixels(self.karel_to_camera(pts_k))

    def floor_homography(self) -> np.ndarray:
        """3x3 H with [u, v, 1]^T ~ H [x_k, y_k, 1]^T for floor points (z = 0), ideal pixels."""
        R = self.R_ck
        t = -R @ self.t_k
        return self.K @ np.column_stack([R[:, 0], R[:, 1], t])

    def pixels_to_floor(self, uv: np.ndarray) -> np.ndarray:
        """(N,2) ideal pixels -> (N,2) floor points (x_k, y_k); NaN above the horizon."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        rays_c = np.column_stack([(uv[:, 0] - self.cu_px) / self.focal_px,
                                  (uv[:, 1] - self.cv_px) / self.focal_px,
                                  np.ones(len(uv))])
        rays_k = rays_c @ self.R_ck  # R^T applied to each row
        s = -self.height_m / rays_k[:, 2]
        out = self.t_k[:2] + s[:, None] * rays_k[:, :2]
        out[~(rays_k[:, 2] < -1e-9)] = np.nan
        return out

    def horizon_v_at(self, u) -> np.ndarray | float:
        """Image row of the horizon at column(s) u: floor directions n·ray = 0, n = R_ck·e_z.

        With roll the horizon is a tilted line; yaw does not move it.
        """
        n = self.R_ck[:, 2]
        if self.roll_deg == 0.0:
            return np.zeros_like(np.asarray(u, float)) + self.horizon_v_px
        return self.cv_px - (n[2] * self.focal_px + n[0] * (np.asarray(u, float) - self.cu_px)) / n[1]

    @property
    def horizon_v_px(self) -> float:
        """Image row of the horizon at the principal point's column (floor is below it)."""
        if self.roll_deg == 0.0:
            return self.cv_px - self.focal_px * math.tan(self.pitch_rad)
        return float(self.horizon_v_at(self.cu_px))

    @property
    def horizon_v_max_px(self) -> float:
        """Lowest image row (largest v) the horizon reaches inside the image: floor only below it."""
        return float(np.max(self.horizon_v_at(np.array([0.0, self.width_px - 1.0]))))


@dataclass(frozen=True)
class MarkerModel:
    """Rhombus on the humanoid's back (docs/thesis.md §6)."""
    diag_v_m: Positive = 0.12
    diag_h_m: Positive = 0.08
    centre_height_m: float = 0.30
    patch_width_m: float = 0.14     # light patch around the rhombus
    patch_height_m: float = 0.18
    back_offset_m: float = 0.0      # marker plane behind the humanoid's centre

    def validate(self) -> None:
        if self.patch_width_m <= self.diag_h_m or self.patch_height_m <= self.diag_v_m:
            raise ValueError("the light patch must be larger than the rhombus")


@dataclass(frozen=True)
class FloorGrid:
    """Known floor lines: x = k*spacing and y = k*spacing inside the area."""
    x_min_m: float = 0.0
    x_max_m: float = 10.0
    y_min_m: float = 0.0
    y_max_m: float = 7.0
    spacing_m: Positive = 1.0
    line_width_m: float = 0.02

    def validate(self) -> None:
        if self.x_max_m <= self.x_min_m or self.y_max_m <= self.y_min_m:
            raise ValueError("bad floor grid extent: need x_max_m > x_min_m and y_max_m > y_min_m")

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
    """Differential drive (docs/thesis.md §3)."""
    wheel_radius_right_m: Positive = 0.05
    wheel_radius_left_m: Positive = 0.05
    wheel_separation_m: Positive = 0.30
    ticks_per_rev: PositiveInt = 4096
    footprint_radius_m: float = 0.15
    max_wheel_speed_radps: float = 12.0

    @property
    def rad_per_tick(self) -> float:
        return 2.0 * math.pi / self.ticks_per_rev

    def wheel_speeds(self, v_mps: float, w_radps: float) -> tuple[float, float]:
        """Right and left wheel speeds (rad/s) for body speeds (v, w): docs/thesis.md §3 inverted."""
        half = w_radps * self.wheel_separation_m / 2
        return (v_mps + half) / self.wheel_radius_right_m, (v_mps - half) / self.wheel_radius_left_m


@dataclass(frozen=True)
class HumanoidModel:
    """Robosapien gait (docs/thesis.md §6) and body for rendering and collisions."""
    walk_speed_mps: Positive = 0.08
    turn_rate_radps: Positive = 0.5
    footprint_radius_m: float = 0.12
    body_width_m: float = 0.22
    body_depth_m: float = 0.10
    body_height_m: float = 0.38


@dataclass(frozen=True)
class Models:
    camera: CameraModel = field(default_factory=CameraModel)
    marker: MarkerModel = field(default_factory=MarkerModel)
    floor: FloorGrid = field(default_factory=FloorGrid)
    karel: KarelModel = field(default_factory=KarelModel)
    humanoid: HumanoidModel = field(default_factory=HumanoidModel)
