"""Synthetic camera frames for Karel's camera: a pure function of the poses.

:func:`render` draws the scene of :mod:`services.camera.scene` as seen by the
*true* camera on Karel (:class:`~services.world.lens.TrueCamera`: a 6-DOF
mount, pinhole and OpenCV lens distortion; by default the ideal camera
``TrueCamera.like(models.camera)``): a light floor with the dark floor-line
grid, obstacle boxes, and the humanoid's body with the light patch and the
dark rhombus on its back. Output: (height_px, width_px) uint8 grey. Only the
scene's sizes come from :class:`~shared.models.Models`; nothing is projected
through the assumed :class:`~shared.models.CameraModel`.

Frames. Poses are world (x, y, θ) in metres / radians (docs/thesis.md §2). World
points go to the camera frame C (x right, y down, z forward) with
``TrueCamera.world_to_camera`` and to ideal pinhole pixels with its K (pixel
centres at integer coordinates). The background is the floor where a pixel's
ray points down and the wall elsewhere: a half-plane bounded by the horizon
line, tilted by roll.

Lens. Without distortion the ideal image is the output. With it, the scene is
drawn on an ideal canvas large enough for everything the lens sees (barrel
distortion k1 < 0 sees more: :func:`camera_view`), then ``cv2.remap``-ped into
the output with a map computed once per camera from
``TrueCamera.ideal_pixels_of`` (bilinear; cached by camera).

Floor look (optional :class:`~services.camera.impairments.FloorLook`): tape
lines of uneven width and wear replace the model's strips; soft shadows of
both robots and the floor texture are world-frame rasters warped onto the
canvas and applied to the floor-plane part of each pixel (a second, coverage
canvas records where the floor shows).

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
mean 0.014 px, standard deviation 0.036 px (undistorted; through a lens the
bilinear remap adds a few hundredths, measured < 0.3 px on a floor line in
``tests/unit/test_camera_lens.py``). Floor lines beyond ``far_m`` are
not drawn (far thinner than a pixel, they would only alias).

Painter's algorithm: floor and wall, then floor lines, then boxes ordered back to front
by a separating-line test on their footprints (exact for disjoint convex
boxes), each box drawing only the faces that face the camera, decals last.

Noise: optional zero-mean Gaussian grey noise (std ``noise_std`` grey levels)
drawn from ``rng`` through a 256-entry inverse-CDF table (fast and seeded).
Exposure time, rolling shutter, auto-gain and vignetting need several instants
or a clock: :mod:`services.camera.exposure`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from statistics import NormalDist

import cv2
import numpy as np

from services.camera.impairments import FloorLook, FloorMap, TapeStrips, shadow_gain
from services.camera.scene import (
    SHADES,
    Prism,
    back_to_front,
    floor_strips,
    humanoid_prism,
    obstacle_prism,
    prism_faces,
    swayed,
)
from services.world.lens import TrueCamera
from shared.models import Models

NEAR_M = 0.05          # near clipping plane, camera depth z_c (m)
FAR_M = 6.0            # floor lines are drawn up to this camera depth (m)
FRUSTUM_MARGIN_PX = 8  # clip the sides this far outside the image
VIEW_MARGIN_PX = 3     # a distorted camera's canvas extends this far beyond what the lens sees
_SHIFT = 8             # fractional bits for cv2.fillConvexPoly
_NOISE_TABLE = np.array([NormalDist().inv_cdf((i + 0.5) / 256.0) for i in range(256)])


def _true(camera) -> TrueCamera:
    return camera if isinstance(camera, TrueCamera) else TrueCamera.like(camera)


def world_to_camera(karel_pose: Sequence[float], camera) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with p_C = R @ p_W + t for world points p_W (metres).

    ``camera``: a :class:`TrueCamera`, or an assumed camera model whose numbers
    are taken as the true ones (``TrueCamera.like``).
    """
    return _true(camera).world_to_camera(karel_pose)


def camera_eye_world(karel_pose: Sequence[float], camera) -> np.ndarray:
    """(3,) world position of the camera centre."""
    return _true(camera).eye_world(karel_pose)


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


@dataclass(frozen=True)
class View:
    """Where one camera's ideal (undistorted) canvas lies, and how the lens maps it to the output.

    Canvas pixel (j, i) is the ideal pinhole pixel (u0 + j, v0 + i). Without
    distortion the canvas is the output image (u0 = v0 = 0). With it, the
    canvas covers every ideal pixel the distorted output sees (barrel
    distortion sees more) and ``map_x``, ``map_y`` give, for each output
    pixel, its canvas position (for ``cv2.remap``).
    """
    u0: int
    v0: int
    width: int
    height: int
    map_x: np.ndarray | None = None
    map_y: np.ndarray | None = None


@lru_cache(maxsize=8)
def camera_view(camera: TrueCamera) -> View:
    """The canvas and remap of ``camera`` (computed once per camera)."""
    w, h = camera.width_px, camera.height_px
    if not camera.has_distortion:
        return View(0, 0, w, h)
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    ideal = camera.ideal_pixels_of(np.column_stack([u.ravel(), v.ravel()]))
    lo = np.floor(ideal.min(axis=0)) - VIEW_MARGIN_PX
    hi = np.ceil(ideal.max(axis=0)) + VIEW_MARGIN_PX
    lo = np.maximum(lo, [-w, -h])                   # a pathological lens: at most 3x the image
    hi = np.minimum(hi, [2 * w, 2 * h])
    u0, v0 = int(lo[0]), int(lo[1])
    map_x = (ideal[:, 0] - u0).reshape(h, w).astype(np.float32)
    map_y = (ideal[:, 1] - v0).reshape(h, w).astype(np.float32)
    return View(u0, v0, int(hi[0]) - u0 + 1, int(hi[1]) - v0 + 1, map_x, map_y)


def _frustum(camera: TrueCamera, view: View, far: float | None) -> np.ndarray:
    """Clip planes (a, b, c, d) in C around the canvas, inside where a·x + b·y + c·z + d >= 0."""
    m = FRUSTUM_MARGIN_PX
    ul, ur = (view.u0 - m - camera.cx) / camera.fx, (view.u0 + view.width + m - camera.cx) / camera.fx
    vt, vb = (view.v0 - m - camera.cy) / camera.fy, (view.v0 + view.height + m - camera.cy) / camera.fy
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
    """Supersampled drawing surface; world polygons in, coverage-correct pixels out.

    With ``mask`` a second surface records the floor plane: 0 where the floor
    (or tape) shows, 255 where the wall or a box covers it.
    """

    def __init__(self, camera: TrueCamera, view: View, r: np.ndarray, t: np.ndarray, s: int, far_m: float,
                 mask: bool = False, record: bool = False):
        self.s = s
        self.r, self.t = r.tolist(), t.tolist()
        shape = (view.height * s, view.width * s)
        # recording: fills are kept as (points, shade, solid) in ``ops`` (for :func:`_over_layer`), not drawn
        self.ops: list[tuple[np.ndarray, int, bool]] | None = [] if record else None
        self.img = None if record else np.empty(shape, np.uint8)
        self.mask = np.empty(shape, np.uint8) if mask and not record else None
        self.fx, self.fy = camera.fx, camera.fy
        self.cu, self.cv = camera.cx - view.u0, camera.cy - view.v0
        self.view = view
        self.planes = _frustum(camera, view, None).tolist()
        self.planes_far = _frustum(camera, view, far_m).tolist()

    def _draw(self, q: list[tuple[float, float]], shade: int, solid: bool) -> None:
        """Fill canvas-pixel polygon q (pixel centres at integers)."""
        s = self.s
        q = [((x + 0.5) * s - 0.5, (y + 0.5) * s - 0.5) for x, y in q]
        q = _shrink(q) or q
        pts = np.round(np.array(q) * (1 << _SHIFT)).astype(np.int32)
        if self.ops is not None:
            self.ops.append((pts, int(shade), solid))
            return
        cv2.fillConvexPoly(self.img, pts, int(shade), cv2.LINE_8, _SHIFT)
        if solid and self.mask is not None:
            cv2.fillConvexPoly(self.mask, pts, 255, cv2.LINE_8, _SHIFT)

    def fill(self, poly_w, shade: int, far: bool = False, solid: bool = True) -> None:
        """Fill a planar convex world polygon ((N, 3) m); ``solid`` False for the floor plane."""
        (r0, r1, r2), (t0, t1, t2) = self.r, self.t
        pts = poly_w.tolist() if isinstance(poly_w, np.ndarray) else poly_w
        pc = [(r0[0] * x + r0[1] * y + r0[2] * z + t0, r1[0] * x + r1[1] * y + r1[2] * z + t1,
               r2[0] * x + r2[1] * y + r2[2] * z + t2) for x, y, z in pts]
        pc = _clip(pc, self.planes_far if far else self.planes)
        if len(pc) < 3:
            return
        fx, fy, cu, cv = self.fx, self.fy, self.cu, self.cv
        self._draw([(cu + fx * x / z, cv + fy * y / z) for x, y, z in pc], shade, solid)

    def background(self, floor_shade: int, wall_shade: int) -> None:
        """Floor everywhere, then the wall where a pixel's ray does not go down (above the horizon).

        A ray d_C = ((u − cx)/fx, (v − cy)/fy, 1) points down in the world when
        (Rᵀ d_C)_z < 0; that is linear in (u, v), so the wall is a half-plane
        of the canvas, drawn as a polygon (sub-pixel exact, any roll or yaw).
        """
        self.img.fill(floor_shade)
        if self.mask is not None:
            self.mask.fill(0)
        (r0, r1, r2) = self.r
        a, b = r0[2] / self.fx, r1[2] / self.fy
        c = r2[2] - a * self.cu - b * self.cv
        w, h = self.view.width, self.view.height
        rect = [(-2.0, -2.0, 1.0), (w + 1.0, -2.0, 1.0), (w + 1.0, h + 1.0, 1.0), (-2.0, h + 1.0, 1.0)]
        poly = _clip(rect, [(a, b, c, 0.0)])
        if len(poly) >= 3:
            self._draw([(x, y) for x, y, _ in poly], wall_shade, True)

    def _down(self, img: np.ndarray) -> np.ndarray:
        v = self.view
        return img if self.s == 1 else cv2.resize(img, (v.width, v.height), interpolation=cv2.INTER_AREA)

    def pixels(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The canvas (and the mask) box-filtered to canvas resolution (uint8)."""
        return self._down(self.img), (self._down(self.mask) if self.mask is not None else None)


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


def to_output(img: np.ndarray, view: View) -> np.ndarray:
    """Canvas-resolution image → the output image through the lens (``cv2.remap``, bilinear)."""
    if view.map_x is None:
        return img
    return cv2.remap(img, view.map_x, view.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


class StandingView:
    """Karel's view without the humanoid, kept while Karel stands (one camera and scene per instance).

    While Karel stands (the robots move one at a time; in scenario 1 Karel is
    exactly still for a quarter to two fifths of the frames, and creeps on
    through its motor lag for a while after each stop), the floor, its lines
    and the boxes look the same frame after frame;
    only the humanoid moves. :func:`draw_scene` then paints the humanoid
    over a copy of this layer, only in the block of supersampled pixels its
    faces reach, and box-filters that block alone. The result is identical
    to painting everything: the layer is used only when the humanoid is the
    last prism of the painter's order and the boxes keep their order, and a
    box filter by an integer factor averages each block on its own.
    A layer (with its floor coverage) is built on the second render from
    the same Karel pose (the first one may be a pose Karel only passes
    through).
    """

    def __init__(self) -> None:
        self._seen: tuple | None = None
        self._key: tuple | None = None
        self._layer: tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray | None] | None = None
        self.hits = 0

    def layer(self, key: tuple, paint) -> tuple | None:
        """(img_ss, mask_ss, img, cover) for ``key``, painted by ``paint()`` (a canvas) when first wanted."""
        if key == self._key:
            self.hits += 1
            return self._layer
        if key != self._seen:
            self._seen = key
            return None
        canvas = paint()
        img, cover = canvas.pixels()
        self._key, self._layer = key, (canvas.img, canvas.mask, img, cover)
        return self._layer


def _paint_prism(canvas: _Canvas, prism: Prism, eye: np.ndarray) -> None:
    for poly, shade, has_decals in prism_faces(prism, eye):
        canvas.fill(poly, shade)
        if has_decals:
            for decal, dshade in prism.decals:
                canvas.fill(decal, dshade)


def _over_layer(layer: tuple, ops: list[tuple[np.ndarray, int, bool]], s: int, mask: bool
                ) -> tuple[np.ndarray, np.ndarray | None]:
    """The standing layer with the recorded fills ``ops`` painted over it (see :class:`StandingView`)."""
    img_ss, mask_ss, img, cover = layer
    if not mask:
        mask_ss = cover = None
    img, cover = img.copy(), (cover.copy() if cover is not None else None)
    if not ops:
        return img, cover
    pts = np.concatenate([p for p, _, _ in ops]) >> _SHIFT
    h, w = img_ss.shape
    x0, y0 = (max(0, int(pts[:, 0].min()) - 1) // s) * s, (max(0, int(pts[:, 1].min()) - 1) // s) * s
    x1 = min(w, -(-(int(pts[:, 0].max()) + 2) // s) * s)
    y1 = min(h, -(-(int(pts[:, 1].max()) + 2) // s) * s)
    if x1 <= x0 or y1 <= y0:
        return img, cover
    shift = np.array([x0 << _SHIFT, y0 << _SHIFT], np.int32)
    crops = [img_ss[y0:y1, x0:x1].copy(), mask_ss[y0:y1, x0:x1].copy() if mask_ss is not None else None]
    for p, shade, solid in ops:
        cv2.fillConvexPoly(crops[0], p - shift, shade, cv2.LINE_8, _SHIFT)
        if solid and crops[1] is not None:
            cv2.fillConvexPoly(crops[1], p - shift, 255, cv2.LINE_8, _SHIFT)
    size = ((x1 - x0) // s, (y1 - y0) // s)
    for out, crop in ((img, crops[0]), (cover, crops[1])):
        if out is not None:
            out[y0 // s:y1 // s, x0 // s:x1 // s] = crop if s == 1 else cv2.resize(crop, size,
                                                                                  interpolation=cv2.INTER_AREA)
    return img, cover


def draw_scene(karel_pose: Sequence[float], humanoid_pose: Sequence[float] | None, obstacles, models: Models,
               camera: TrueCamera, supersample: int = 3, far_m: float = FAR_M, sway_m: float = 0.0,
               roll_rad: float = 0.0, tape: TapeStrips | None = None, mask: bool = False,
               standing: StandingView | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """The noiseless, unblurred ideal-pinhole canvas of ``camera`` and its floor-plane coverage.

    Returns (image, floor) on the canvas of :func:`camera_view` (the output
    image itself for a lens without distortion; :func:`to_output` maps it
    through the lens): image (Hc, Wc) uint8, floor (Hc, Wc) float32 in
    [0, 1] or None, the fraction of each pixel showing the floor plane (floor
    and tape), only with ``mask``. ``tape`` replaces the model grid's strips.
    ``standing``: a :class:`StandingView` kept between calls for one camera
    and scene (same result, faster while Karel stands).
    """
    view = camera_view(camera)
    r, t = camera.world_to_camera(karel_pose)
    eye = camera.eye_world(karel_pose)
    s = int(supersample)
    boxes = _as_prisms(obstacles)
    human = None
    if humanoid_pose is not None:
        human = humanoid_prism(swayed(humanoid_pose, sway_m), models.humanoid, models.marker, roll_rad)
    order = back_to_front(boxes + ([human] if human is not None else []), eye)

    def paint(prisms: list[Prism], mask: bool) -> _Canvas:
        canvas = _Canvas(camera, view, r, t, s, far_m, mask)
        canvas.background(SHADES["floor"], SHADES["wall"])
        if tape is None:
            for strip in floor_strips(models.floor):
                canvas.fill(strip, SHADES["floor_line"], far=True, solid=False)
        else:
            for strip, shade in tape.visible(r, t, canvas.planes_far):
                canvas.fill(strip, shade, far=True, solid=False)
        for prism in prisms:
            _paint_prism(canvas, prism, eye)
        return canvas

    img = cover = None
    if standing is not None and (human is None or order[-1] is human):
        box_order = tuple(next(i for i, b in enumerate(boxes) if b is p) for p in order if p is not human)
        key = (tuple(map(float, karel_pose)), id(camera), id(tape), s, far_m, box_order)
        layer = standing.layer(key, lambda: paint([p for p in order if p is not human], True))
        if layer is not None:
            ops = []
            if human is not None:
                rec = _Canvas(camera, view, r, t, s, far_m, record=True)
                _paint_prism(rec, human, eye)
                ops = rec.ops
            img, cover = _over_layer(layer, ops, s, mask)
    if img is None:
        img, cover = paint(order, mask).pixels()
    if cover is None:
        return img, None
    return img, 1.0 - cover.astype(np.float32) * np.float32(1 / 255)


def floor_light(camera: TrueCamera, karel_pose: Sequence[float], fmap: FloorMap,
                shadow: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The floor's (gain, added grey) on the camera's canvas: the world rasters warped to it.

    ``fmap.texture`` (grey levels) and ``shadow`` (brightness factors, same
    raster) are floor-plane rasters; the floor-to-canvas homography
    K_c [r1 r2 t] takes them to the canvas. Both are smooth, so they are
    warped at half the canvas resolution and interpolated up. Pixels that do
    not show the floor get meaningless values (the caller weighs them by the
    floor coverage).
    """
    has_tex = fmap.textured
    if shadow is None and not has_tex:
        return None, None
    view = camera_view(camera)
    r, t = camera.world_to_camera(karel_pose)
    kc = np.array([[camera.fx, 0.0, camera.cx - view.u0], [0.0, camera.fy, camera.cy - view.v0], [0.0, 0.0, 1.0]])
    half = np.array([[0.5, 0.0, -0.25], [0.0, 0.5, -0.25], [0.0, 0.0, 1.0]])   # canvas px -> half-resolution px
    hom = half @ kc @ np.column_stack([r[:, 0], r[:, 1], t]) @ fmap.to_world
    small = ((view.width + 1) // 2, (view.height + 1) // 2)
    out = []
    for raster, neutral in ((shadow, 1.0), (fmap.texture if has_tex else None, 0.0)):
        if raster is None:
            out.append(None)
            continue
        warped = cv2.warpPerspective(raster, hom, small, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                     borderValue=neutral)
        out.append(cv2.resize(warped, (view.width, view.height), interpolation=cv2.INTER_LINEAR))
    return out[0], out[1]


def light_floor(img: np.ndarray, floor: np.ndarray, gain: np.ndarray | None, grey: np.ndarray | None
                ) -> np.ndarray:
    """img with the floor-plane part of each pixel (coverage ``floor``) lit by gain and grey (float32).

    out = img · (1 + floor·(gain − 1)) + floor·grey, computed in place on a
    float32 copy (a float32 ``img`` is updated in place).
    """
    out = img if img.dtype == np.float32 else img.astype(np.float32)
    shows = np.flatnonzero(floor.max(axis=1) > 0)         # the rows that show floor (none above the horizon)
    if not len(shows):
        return out
    rows = np.s_[shows[0]:shows[-1] + 1]
    part, cover = out[rows], floor[rows]
    if gain is not None:
        g = gain[rows] - np.float32(1.0)
        g *= cover
        g += np.float32(1.0)
        part *= g
    if grey is not None:
        part += cover * grey[rows]
    return out


def robot_shadows(models: Models, karel_pose: Sequence[float] | None, humanoid_pose: Sequence[float] | None,
                  sway_m: float = 0.0) -> list[tuple[float, float, float, float, float]]:
    """Footprint ellipses (x, y, θ, half_length, half_width) (m, rad) of both robots, for the shadows."""
    out = []
    if karel_pose is not None:
        rk = models.karel.footprint_radius_m
        out.append((float(karel_pose[0]), float(karel_pose[1]), float(karel_pose[2]), rk, rk))
    if humanoid_pose is not None:
        x, y, th = swayed(humanoid_pose, sway_m)
        back = models.marker.back_offset_m
        d = models.humanoid.body_depth_m / 2 - back      # the body box's centre, ahead of the marker plane
        out.append((x + d * math.cos(th), y + d * math.sin(th), th, models.humanoid.body_depth_m / 2,
                    models.humanoid.body_width_m / 2))
    return out


def render(karel_pose: Sequence[float], humanoid_pose: Sequence[float] | None,
           obstacles: Sequence[Sequence[float]] | None = None, models: Models | None = None,
           rng: np.random.Generator | int | None = None, noise_std: float = 2.0, blur_px: float = 0.0,
           supersample: int = 3, far_m: float = FAR_M, *, camera: TrueCamera | None = None,
           sway_m: float = 0.0, roll_rad: float = 0.0, look: FloorLook | None = None) -> np.ndarray:
    """Render Karel's camera frame at one instant.

    karel_pose, humanoid_pose: world (x, y, θ) in m / rad; ``humanoid_pose``
    None leaves the humanoid out; ``sway_m`` moves the humanoid to its left
    (m), ``roll_rad`` rolls its marker (rad, see :mod:`services.camera.scene`).
    obstacles: (x0, x1, y0, y1[, height]) world rectangles in m (height 0.5 m
    by default). models: the scene's sizes (floor grid, marker, bodies;
    defaults if None). camera: the true camera (None: the ideal one,
    ``TrueCamera.like(models.camera)``). look: the run's floor (tape widths and
    wear, texture, shadow strength; None: the ideal floor, no shadows).
    rng: a numpy Generator or an int seed for the pixel noise (None: seed 0,
    so a call is deterministic); ``blur_px`` the sigma of a Gaussian lens blur
    in pixels (0: none); ``noise_std`` in grey levels, 0 for none. Returns a
    (height_px, width_px) uint8 grey image. (Exposure, rolling shutter, gain
    and vignetting: :mod:`services.camera.exposure`.)
    """
    models = models or Models()
    cam = camera if camera is not None else TrueCamera.like(models.camera)
    lit = look is not None and look.lights_floor
    img, floor = draw_scene(karel_pose, humanoid_pose, obstacles, models, cam, supersample, far_m, sway_m, roll_rad,
                            tape=look.tape if look is not None else None, mask=lit)
    if lit:
        shadow = shadow_gain(look.floor, robot_shadows(models, karel_pose, humanoid_pose, sway_m),
                             look.shadow_strength_frac)
        gain, grey = floor_light(cam, karel_pose, look.floor, shadow)
        img = np.clip(np.rint(light_floor(img, floor, gain, grey)), 0, 255).astype(np.uint8)
    img = to_output(img, camera_view(cam))
    if blur_px > 0:  # the lens's point spread (Gaussian, sigma in pixels)
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    if noise_std > 0:
        img = add_noise(img, noise_std, rng)
    return img
