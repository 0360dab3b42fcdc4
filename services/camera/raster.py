"""The rasterizer: convex world polygons to coverage-correct pixels of one camera's canvas.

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

:class:`StandingView` keeps a painted layer (Karel's view without the
humanoid) for :func:`services.camera.render.draw_scene` to paint over.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from services.world.lens import TrueCamera

NEAR_M = 0.05          # near clipping plane, camera depth z_c (m)
FRUSTUM_MARGIN_PX = 8  # clip the sides this far outside the image
VIEW_MARGIN_PX = 3     # a distorted camera's canvas extends this far beyond what the lens sees
_SHIFT = 8             # fractional bits for cv2.fillConvexPoly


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


@lru_cache(maxsize=16)
def _frustum(camera: TrueCamera, far: float | None) -> tuple[tuple[float, float, float, float], ...]:
    """Clip planes (a, b, c, d) in C around the canvas, inside where a·x + b·y + c·z + d >= 0 (once per camera)."""
    view = camera_view(camera)
    m = FRUSTUM_MARGIN_PX
    ul, ur = (view.u0 - m - camera.cx) / camera.fx, (view.u0 + view.width + m - camera.cx) / camera.fx
    vt, vb = (view.v0 - m - camera.cy) / camera.fy, (view.v0 + view.height + m - camera.cy) / camera.fy
    planes = [[0, 0, 1, -NEAR_M], [1, 0, -ul, 0], [-1, 0, ur, 0], [0, 1, -vt, 0], [0, -1, vb, 0]]
    if far is not None:
        planes.append([0, 0, -1, far])
    return tuple(map(tuple, np.array(planes, float).tolist()))


def _area2(q: list[tuple[float, float]]) -> float:
    return sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(q, q[1:] + q[:1]))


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
    for (x0, y0), (x1, y1) in zip(q, q[1:] + q[:1]):
        dx, dy = x1 - x0, y1 - y0
        length = math.hypot(dx, dy)
        if length < 1e-6:
            continue
        nx, ny = sgn * dy / length, -sgn * dx / length
        lines.append((nx, ny, nx * x0 + ny * y0 - 0.5 * max(abs(nx), abs(ny))))
    if len(lines) < 3:
        return None
    out = []
    for (ax, ay, ac), (bx, by, bc) in zip(lines[-1:] + lines[:-1], lines):
        det = ax * by - ay * bx
        if abs(det) < 1e-6:
            return None
        out.append(((ac * by - bc * ay) / det, (ax * bc - bx * ac) / det))
    area2b = _area2(out)
    if area2b * area2 <= 0 or abs(area2b) > abs(area2):
        return None
    return out


class Canvas:
    """Supersampled drawing surface; world polygons in, coverage-correct pixels out.

    With ``mask`` a second surface records the floor plane: 0 where the floor
    (or tape) shows, 255 where the wall or a box covers it.
    """

    def __init__(self, camera: TrueCamera, view: View, r: np.ndarray, t: np.ndarray, s: int, far_m: float,
                 mask: bool = False, record: bool = False):
        self.s = s
        self.r, self.t = r.tolist(), t.tolist()
        self._rt = (*self.r[0], *self.r[1], *self.r[2], *self.t)
        shape = (view.height * s, view.width * s)
        # recording: fills are kept as (points, shade, solid) in ``ops`` (for :func:`over_layer`), not drawn
        self.ops: list[tuple[np.ndarray, int, bool]] | None = [] if record else None
        self.img = None if record else np.empty(shape, np.uint8)
        self.mask = np.empty(shape, np.uint8) if mask and not record else None
        self.fx, self.fy = camera.fx, camera.fy
        self.cu, self.cv = camera.cx - view.u0, camera.cy - view.v0
        self.view = view
        self.planes, self.planes_far = _frustum(camera, None), _frustum(camera, far_m)

    def _draw(self, q: list[tuple[float, float]], shade: int, solid: bool) -> None:
        """Fill polygon q, in supersampled pixels (see :meth:`_supersampled`)."""
        q = _shrink(q) or q
        one = 1 << _SHIFT                   # rounded half to even, as np.round does
        pts = np.array([(round(x * one), round(y * one)) for x, y in q], np.int32)
        if self.ops is not None:
            self.ops.append((pts, int(shade), solid))
            return
        cv2.fillConvexPoly(self.img, pts, int(shade), cv2.LINE_8, _SHIFT)
        if solid and self.mask is not None:
            cv2.fillConvexPoly(self.mask, pts, 255, cv2.LINE_8, _SHIFT)

    def _supersampled(self, q) -> list[tuple[float, float]]:
        """Canvas-pixel points (pixel centres at integers) in the supersampled surface's pixels."""
        s = self.s
        return [((x + 0.5) * s - 0.5, (y + 0.5) * s - 0.5) for x, y in q]

    def fill(self, poly_w, shade: int, far: bool = False, solid: bool = True) -> None:
        """Fill a planar convex world polygon ((N, 3) m); ``solid`` False for the floor plane."""
        a0, a1, a2, b0, b1, b2, c0, c1, c2, t0, t1, t2 = self._rt
        pts = poly_w.tolist() if isinstance(poly_w, np.ndarray) else poly_w
        pc = [(a0 * x + a1 * y + a2 * z + t0, b0 * x + b1 * y + b2 * z + t1, c0 * x + c1 * y + c2 * z + t2)
              for x, y, z in pts]
        pc = _clip(pc, self.planes_far if far else self.planes)
        if len(pc) < 3:
            return
        fx, fy, cu, cv, s = self.fx, self.fy, self.cu, self.cv, self.s
        self._draw([((cu + fx * x / z + 0.5) * s - 0.5, (cv + fy * y / z + 0.5) * s - 0.5) for x, y, z in pc],
                   shade, solid)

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
            self._draw(self._supersampled((x, y) for x, y, _ in poly), wall_shade, True)

    def _down(self, img: np.ndarray) -> np.ndarray:
        v = self.view
        return img if self.s == 1 else cv2.resize(img, (v.width, v.height), interpolation=cv2.INTER_AREA)

    def pixels(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The canvas (and the mask) box-filtered to canvas resolution (uint8)."""
        return self._down(self.img), (self._down(self.mask) if self.mask is not None else None)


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

    def layer(self, key: tuple, paint: Callable[[], Canvas]) -> tuple | None:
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


def over_layer(layer: tuple, ops: list[tuple[np.ndarray, int, bool]], s: int, mask: bool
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
