"""Synthetic camera frames for Karel's camera: a pure function of the poses.

:func:`render` draws the scene of :mod:`services.camera.scene` as seen by the
:class:`~shared.models.CameraModel` on Karel: a light floor with the dark
floor-line grid, obstacle boxes, and the humanoid's body with the light patch
and the dark rhombus on its back. Output: (height_px, width_px) uint8 grey.

Frames. Poses are world (x, y, θ) in metres / radians (THESIS.md §2). World
points go to Karel's frame K (x forward, y left, z up) and then to the camera
frame C (x right, y down, z forward) with ``CameraModel.karel_to_camera``;
pixels follow ``CameraModel.camera_to_pixels`` (pixel centres at integer
coordinates).

Accuracy. Polygons are clipped in C against a near plane (z > ``NEAR_M``),
the four frustum sides (with a margin) and, for floor lines, a far plane, so
nothing behind the camera is projected. They are rasterized with
``cv2.fillConvexPoly`` (8 fractional bits) at ``supersample``× resolution and
box-filtered down (``INTER_AREA``): each pixel gets its area coverage, so an
edge's 50 % grey level lies on the true projected edge. (``fillPoly`` with
``LINE_AA`` was measured to grow shapes by ~0.8 px, too much for sub-pixel
features.) OpenCV's rasterizer fills the pixels between the rounded ends of
each span, i.e. grows a polygon by ~½ sub-pixel (in the L1 sense); every
polygon is shrunk by that amount first. The default factor is odd (3): with
an even factor the many vertices at integer pixel coordinates (the principal
point's row and column) land exactly on the rasterizer's rounding ties,
which biased the rhombus's lower half by 0.1 px. Measured edge error at 3×:
mean 0.014 px, standard deviation 0.036 px. Floor lines beyond ``far_m`` are
not drawn (far thinner than a pixel, they would only alias).

Painter's algorithm: floor, then floor lines, then boxes ordered back to front
by a separating-line test on their footprints (exact for disjoint convex
boxes), each box drawing only the faces that face the camera, decals last.

Noise: optional zero-mean Gaussian grey noise (std ``noise_std`` grey levels)
drawn from ``rng`` through a 256-entry inverse-CDF table (fast and seeded).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from statistics import NormalDist

import cv2
import numpy as np

from services.camera.scene import (
    SHADES,
    Prism,
    back_to_front,
    floor_strips,
    humanoid_prism,
    obstacle_prism,
    prism_faces,
)
from shared.models import CameraModel, Models

NEAR_M = 0.05          # near clipping plane, camera depth z_c (m)
FAR_M = 6.0            # floor lines are drawn up to this camera depth (m)
FRUSTUM_MARGIN_PX = 8  # clip the sides this far outside the image
_SHIFT = 8             # fractional bits for cv2.fillConvexPoly
_NOISE_TABLE = np.array([NormalDist().inv_cdf((i + 0.5) / 256.0) for i in range(256)])


def world_to_camera(karel_pose: Sequence[float], camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with p_C = R @ p_W + t for world points p_W (metres)."""
    x, y, th = (float(v) for v in karel_pose)
    c, s = math.cos(th), math.sin(th)
    r_kw = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # world -> Karel rotation
    t_kw = -r_kw @ np.array([x, y, 0.0])
    r_ck = camera.R_ck
    return r_ck @ r_kw, r_ck @ (t_kw - camera.t_k)


def camera_eye_world(karel_pose: Sequence[float], camera: CameraModel) -> np.ndarray:
    """(3,) world position of the camera centre."""
    x, y, th = (float(v) for v in karel_pose)
    return np.array([x + camera.offset_m * math.cos(th), y + camera.offset_m * math.sin(th),
                     camera.height_m])


def _clip(poly: list[tuple[float, float, float]], planes: list[tuple[float, float, float, float]]
          ) -> list[tuple[float, float, float]]:
    """Sutherland–Hodgman: the part of convex ``poly`` (camera points) with a·x+b·y+c·z+d >= 0.

    Plain Python: the polygons have 3–8 vertices, where numpy's per-call
    overhead would dominate.
    """
    for a, b, c, d in planes:
        dist = [a * x + b * y + c * z + d for x, y, z in poly]
        if min(dist) >= 0.0:
            continue
        if max(dist) < 0.0:
            return []
        out = []
        n = len(poly)
        for i in range(n):
            j = (i + 1) % n
            di, dj = dist[i], dist[j]
            if di >= 0.0:
                out.append(poly[i])
            if (di >= 0.0) != (dj >= 0.0):
                t = di / (di - dj)
                pi, pj = poly[i], poly[j]
                out.append((pi[0] + t * (pj[0] - pi[0]), pi[1] + t * (pj[1] - pi[1]),
                            pi[2] + t * (pj[2] - pi[2])))
        poly = out
    return poly


def _frustum(camera: CameraModel, far: float | None) -> np.ndarray:
    """Clip planes (a, b, c, d) in C, inside where a·x + b·y + c·z + d >= 0."""
    m, f = FRUSTUM_MARGIN_PX, camera.focal_px
    ul, ur = (-m - camera.cu_px) / f, (camera.width_px + m - camera.cu_px) / f
    vt, vb = (-m - camera.cv_px) / f, (camera.height_px + m - camera.cv_px) / f
    planes = [[0, 0, 1, -NEAR_M], [1, 0, -ul, 0], [-1, 0, ur, 0], [0, 1, -vt, 0], [0, -1, vb, 0]]
    if far is not None:
        planes.append([0, 0, -1, far])
    return np.array(planes, float)


def _area2(q: list[tuple[float, float]]) -> float:
    n = len(q)
    return sum(q[i][0] * q[(i + 1) % n][1] - q[(i + 1) % n][0] * q[i][1] for i in range(n))


def _shrink(q: list[tuple[float, float]]) -> list[tuple[float, float]] | None:
    """Move each edge of convex 2-D polygon q inward by ½·max(|n_x|, |n_y|) px.

    Undoes the growth of OpenCV's rasterizer (measured: edges then sit within
    ~0.03 px of the true ones). Returns None when the polygon is too thin to
    shrink; it is then drawn as it is.
    """
    area2 = _area2(q)
    if abs(area2) < 1e-9:
        return None
    sgn = 1.0 if area2 > 0 else -1.0
    lines = []  # (nx, ny, c): outward unit normal and offset of each shrunk edge
    n = len(q)
    for i in range(n):
        (x0, y0), (x1, y1) = q[i], q[(i + 1) % n]
        dx, dy = x1 - x0, y1 - y0
        length = math.hypot(dx, dy)
        if length < 1e-6:
            continue
        nx, ny = sgn * dy / length, -sgn * dx / length
        lines.append((nx, ny, nx * x0 + ny * y0 - 0.5 * max(abs(nx), abs(ny))))
    if len(lines) < 3:
        return None
    out = []
    for k in range(len(lines)):
        (ax, ay, ac), (bx, by, bc) = lines[k - 1], lines[k]
        det = ax * by - ay * bx
        if abs(det) < 1e-6:
            return None
        out.append(((ac * by - bc * ay) / det, (ax * bc - bx * ac) / det))
    area2b = _area2(out)
    if area2b * area2 <= 0 or abs(area2b) > abs(area2):
        return None
    return out


class _Canvas:
    """Supersampled drawing surface; world polygons in, coverage-correct pixels out."""

    def __init__(self, camera: CameraModel, r: np.ndarray, t: np.ndarray, s: int, far_m: float):
        self.camera, self.s = camera, s
        self.r, self.t = r.tolist(), t.tolist()
        self.img = np.empty((camera.height_px * s, camera.width_px * s), np.uint8)
        self.planes = _frustum(camera, None).tolist()
        self.planes_far = _frustum(camera, far_m).tolist()

    def fill(self, poly_w: np.ndarray, shade: int, far: bool = False) -> None:
        (r0, r1, r2), (t0, t1, t2) = self.r, self.t
        pc = [(r0[0] * x + r0[1] * y + r0[2] * z + t0, r1[0] * x + r1[1] * y + r1[2] * z + t1,
               r2[0] * x + r2[1] * y + r2[2] * z + t2) for x, y, z in poly_w.tolist()]
        pc = _clip(pc, self.planes_far if far else self.planes)
        if len(pc) < 3:
            return
        cam, s = self.camera, self.s
        f, cu, cv = cam.focal_px, cam.cu_px, cam.cv_px
        q = [((cu + f * x / z + 0.5) * s - 0.5, (cv + f * y / z + 0.5) * s - 0.5) for x, y, z in pc]
        q = _shrink(q) or q
        pts = np.round(np.array(q) * (1 << _SHIFT)).astype(np.int32)
        cv2.fillConvexPoly(self.img, pts, int(shade), cv2.LINE_8, _SHIFT)


def add_noise(img: np.ndarray, noise_std: float, rng: np.random.Generator | int | None) -> np.ndarray:
    """Add zero-mean Gaussian grey noise (std in grey levels), saturating at 0 and 255.

    One random byte per pixel indexes a 256-entry inverse-CDF table of the
    normal distribution (a 256-level quantized Gaussian): ~10× faster than
    ``Generator.normal`` and reproducible from the seed.
    """
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng or 0)
    idx = np.frombuffer(gen.bytes(img.size), np.uint8).reshape(img.shape)
    table = np.round(_NOISE_TABLE * noise_std)
    pos = np.clip(table, 0, 255).astype(np.uint8)
    neg = np.clip(-table, 0, 255).astype(np.uint8)
    # each pixel gets either a positive or a negative part, so saturation is exact
    return cv2.subtract(cv2.add(img, cv2.LUT(idx, pos)), cv2.LUT(idx, neg))


def _as_prisms(obstacles) -> list[Prism]:
    return [o if isinstance(o, Prism) else obstacle_prism(o) for o in (obstacles or ())]


def render(karel_pose: Sequence[float], humanoid_pose: Sequence[float] | None,
           obstacles: Sequence[Sequence[float]] | None = None, models: Models | None = None,
           rng: np.random.Generator | int | None = None, noise_std: float = 2.0, blur_px: float = 0.0,
           supersample: int = 3, far_m: float = FAR_M) -> np.ndarray:
    """Render Karel's camera frame.

    karel_pose, humanoid_pose: world (x, y, θ) in m / rad; ``humanoid_pose``
    None leaves the humanoid out. obstacles: (x0, x1, y0, y1[, height]) world
    rectangles in m (height 0.5 m by default). models: the physical models
    (defaults if None). rng: a numpy Generator or an int seed for the pixel
    noise (None: seed 0, so a call is deterministic); ``blur_px`` the sigma of a
    Gaussian lens blur in pixels (0: none); ``noise_std`` in grey
    levels, 0 for none. Returns a (height_px, width_px) uint8 grey image.
    """
    models = models or Models()
    cam = models.camera
    r, t = world_to_camera(karel_pose, cam)
    eye = camera_eye_world(karel_pose, cam)
    canvas = _Canvas(cam, r, t, int(supersample), far_m)
    s = canvas.s

    # background: wall above the horizon, floor below
    horizon = (cam.horizon_v_px + 0.5) * s - 0.5
    row = int(np.clip(math.ceil(horizon), 0, canvas.img.shape[0]))
    canvas.img[:row] = SHADES["wall"]
    canvas.img[row:] = SHADES["floor"]

    for strip in floor_strips(models.floor):
        canvas.fill(strip, SHADES["floor_line"], far=True)

    prisms = _as_prisms(obstacles)
    if humanoid_pose is not None:
        prisms.append(humanoid_prism(humanoid_pose, models.humanoid, models.marker))
    for prism in back_to_front(prisms, eye):
        for poly, shade, has_decals in prism_faces(prism, eye):
            canvas.fill(poly, shade)
            if has_decals:
                for decal, dshade in prism.decals:
                    canvas.fill(decal, dshade)

    img = canvas.img
    if s > 1:
        img = cv2.resize(img, (cam.width_px, cam.height_px), interpolation=cv2.INTER_AREA)
    if blur_px > 0:  # the lens's point spread (Gaussian, sigma in pixels)
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    if noise_std > 0:
        img = add_noise(img, noise_std, rng)
    return img
