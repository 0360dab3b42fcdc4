"""The true camera's optics: its mount on Karel, pinhole, lens distortion (the world's; the sim camera renders through it).

This is the world's camera, written apart from the estimators' assumed
:class:`shared.models.CameraModel`: the renderer projects through it, vision
never sees it. Its mount has all six degrees of freedom (height, forward and
lateral offset, pitch, roll, yaw) and its lens follows OpenCV's model
(k1, k2, p1, p2, k3), so a rendered frame is what a real, imperfectly mounted
webcam would deliver.

Frames: Karel's K (x forward, y left, z up); camera C (OpenCV: x right, y
down, z forward). With all angles zero the optical axis is K's x axis. The
camera is first yawed about K's z (left positive), then pitched down about
its own x (down positive), then rolled about its optical axis (right-handed
about +z_C)::

    R_ck = Rz(roll) · Rx(pitch) · R0 · Rz_K(yaw)ᵀ,   p_C = R_ck (p_K − t_K)

with t_K = (forward_m, lateral_m, height_m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np

_R0 = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])   # level camera looking along +x_K


@dataclass(frozen=True)
class TrueCamera:
    width_px: int = 640
    height_px: int = 480
    fx: float = 200.0
    fy: float = 0.0                 # 0: equal to fx
    cx: float = 320.0
    cy: float = 240.0
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    height_m: float = 0.30
    forward_m: float = 0.08
    lateral_m: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    yaw_deg: float = 0.0

    # --- construction ------------------------------------------------------
    @classmethod
    def like(cls, camera: Any, **changes: Any) -> TrueCamera:
        """A true camera with the numbers of an assumed one (an ideal world), optionally changed.

        ``camera`` is anything with CameraModel's attribute names; only its
        numbers are copied, none of its code is used.
        """
        g = lambda name, default=0.0: float(getattr(camera, name, default))  # noqa: E731
        cam = cls(width_px=int(camera.width_px), height_px=int(camera.height_px), fx=g("focal_px"),
                  cx=g("cu_px"), cy=g("cv_px"), k1=g("k1"), k2=g("k2"), p1=g("p1"), p2=g("p2"), k3=g("k3"),
                  height_m=g("height_m"), forward_m=g("offset_m"), lateral_m=g("lateral_m"),
                  pitch_deg=g("pitch_deg"), roll_deg=g("roll_deg"), yaw_deg=g("yaw_deg"))
        return replace(cam, **changes).with_fy_equal()

    def with_fy_equal(self) -> TrueCamera:
        return self if self.fy > 0 else replace(self, fy=self.fx)

    @property
    def distortion(self) -> np.ndarray:
        """OpenCV's (k1, k2, p1, p2, k3)."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.distortion != 0))

    @property
    def K(self) -> np.ndarray:
        fy = self.fy or self.fx
        return np.array([[self.fx, 0.0, self.cx], [0.0, fy, self.cy], [0.0, 0.0, 1.0]])

    # --- mount ---------------------------------------------------------------
    @cached_property
    def R_ck(self) -> np.ndarray:
        p, r, y = (math.radians(a) for a in (self.pitch_deg, self.roll_deg, self.yaw_deg))
        rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(p), -math.sin(p)], [0.0, math.sin(p), math.cos(p)]])
        rz = np.array([[math.cos(r), -math.sin(r), 0.0], [math.sin(r), math.cos(r), 0.0], [0.0, 0.0, 1.0]])
        rzk = np.array([[math.cos(y), -math.sin(y), 0.0], [math.sin(y), math.cos(y), 0.0], [0.0, 0.0, 1.0]])
        return rz @ rx @ _R0 @ rzk.T

    @property
    def t_k(self) -> np.ndarray:
        return np.array([self.forward_m, self.lateral_m, self.height_m])

    def world_to_camera(self, karel_pose) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) with p_C = R p_W + t, for Karel at world pose (x, y, θ)."""
        x, y, th = (float(v) for v in karel_pose)
        c, s = math.cos(th), math.sin(th)
        r_kw = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        t_kw = -r_kw @ np.array([x, y, 0.0])
        return self.R_ck @ r_kw, self.R_ck @ (t_kw - self.t_k)

    def eye_world(self, karel_pose) -> np.ndarray:
        x, y, th = (float(v) for v in karel_pose)
        c, s = math.cos(th), math.sin(th)
        f, l = self.forward_m, self.lateral_m
        return np.array([x + f * c - l * s, y + f * s + l * c, self.height_m])

    # --- projection ------------------------------------------------------------
    def distort_normalized(self, xn: np.ndarray, yn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ideal normalized coordinates → distorted normalized coordinates (OpenCV's model)."""
        r2 = xn * xn + yn * yn
        radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xd = xn * radial + 2 * self.p1 * xn * yn + self.p2 * (r2 + 2 * xn * xn)
        yd = yn * radial + self.p1 * (r2 + 2 * yn * yn) + 2 * self.p2 * xn * yn
        return xd, yd

    def camera_to_pixels(self, pts_c: np.ndarray, distort: bool = True) -> np.ndarray:
        """(N,3) camera points (z > 0) → (N,2) pixels, through the lens when ``distort``."""
        pts_c = np.asarray(pts_c, float).reshape(-1, 3)
        xn, yn = pts_c[:, 0] / pts_c[:, 2], pts_c[:, 1] / pts_c[:, 2]
        if distort and self.has_distortion:
            xn, yn = self.distort_normalized(xn, yn)
        return np.stack([self.cx + self.fx * xn, self.cy + (self.fy or self.fx) * yn], axis=1)

    def project_world(self, karel_pose, pts_w: np.ndarray, distort: bool = True) -> np.ndarray:
        R, t = self.world_to_camera(karel_pose)
        return self.camera_to_pixels(np.asarray(pts_w, float).reshape(-1, 3) @ R.T + t, distort)

    def ideal_pixels_of(self, uv: np.ndarray, iterations: int = 20) -> np.ndarray:
        """Distorted pixels → the pixels an ideal (undistorted) pinhole with the same K would show.

        Newton's method on OpenCV's distortion model, started at the distorted
        point. (The fixed-point iteration of OpenCV's undistortPoints does not
        converge in the corners of a wide lens, e.g. k1 = −0.3, k2 = 0.08 at
        r ≈ 2; Newton converges wherever the model is monotonic.)
        """
        uv = np.asarray(uv, float).reshape(-1, 2)
        fy = self.fy or self.fx
        xd, yd = (uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / fy
        if not self.has_distortion:
            return uv.copy()
        k1, k2, k3, p1, p2 = self.k1, self.k2, self.k3, self.p1, self.p2
        x, y = xd.copy(), yd.copy()
        for _ in range(max(iterations, 30)):
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dr = k1 + r2 * (2 * k2 + 3 * k3 * r2)
            fx_ = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xd
            fy_ = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yd
            a = radial + 2 * x * x * dr + 2 * p1 * y + 6 * p2 * x
            b = 2 * x * y * dr + 2 * p1 * x + 2 * p2 * y
            d = radial + 2 * y * y * dr + 6 * p1 * y + 2 * p2 * x
            det = a * d - b * b
            det = np.where(np.abs(det) < 1e-12, 1e-12, det)
            step_x, step_y = (d * fx_ - b * fy_) / det, (a * fy_ - b * fx_) / det
            x, y = x - step_x, y - step_y
            if float(np.max(np.abs(step_x) + np.abs(step_y))) < 1e-12:
                break
        return np.stack([self.cx + self.fx * x, self.cy + fy * y], axis=1)

    def distortion_rms_px(self, other: TrueCamera, n: int = 17) -> float:
        """RMS pixel distance between this lens and ``other``'s over an n×n grid of the image."""
        u, v = np.meshgrid(np.linspace(0, self.width_px - 1, n), np.linspace(0, self.height_px - 1, n))
        ideal = self.ideal_pixels_of(np.column_stack([u.ravel(), v.ravel()]))
        fy = self.fy or self.fx
        xn, yn = (ideal[:, 0] - self.cx) / self.fx, (ideal[:, 1] - self.cy) / fy
        a = self.camera_to_pixels(np.column_stack([xn, yn, np.ones_like(xn)]))
        b = other.camera_to_pixels(np.column_stack([xn, yn, np.ones_like(xn)]))
        return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))

    def perturbed_distortion(self, rms_px: float, rng: np.random.Generator) -> TrueCamera:
        """This lens with (k1, k2, p1, p2) moved in a random direction by ``rms_px`` RMS over the image.

        The whole distortion field is perturbed at once (calibrations of one
        webcam model differ in every coefficient together).
        """
        direction = rng.standard_normal(4) * np.array([1.0, 0.5, 0.002, 0.002])
        unit = replace(self, k1=self.k1 + direction[0] * 1e-3, k2=self.k2 + direction[1] * 1e-3,
                       p1=self.p1 + direction[2] * 1e-3, p2=self.p2 + direction[3] * 1e-3)
        per_unit = self.distortion_rms_px(unit)
        if per_unit <= 0:
            return self
        s = rms_px / per_unit * 1e-3
        return replace(self, k1=float(self.k1 + direction[0] * s), k2=float(self.k2 + direction[1] * s),
                       p1=float(self.p1 + direction[2] * s), p2=float(self.p2 + direction[3] * s))
