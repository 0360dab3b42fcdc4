"""Detect the rhombus marker and measure its §6 features (docs/thesis.md §6).

Pipeline (pure function of one grey or BGR frame):

1. **Candidates.** The frame is halved (area average), Otsu-thresholded for
   dark pixels, and the outer contours (``RETR_CCOMP``, so a rhombus inside the
   patch inside the dark body is found) with a plausible area that reduce to
   a convex quadrilateral (``approxPolyDP``) and do not touch the image border
   are kept. Their coarse vertices are the contour's extreme points.
2. **Edge fitting.** Across each of the four edges, grey profiles are sampled
   (bilinear, full resolution) and the point where the grey rises through the
   mid level between the rhombus (dark) and the patch (light) is located to
   sub-pixel; a total-least-squares line is fitted to these points. This
   stands for the thesis's Hough lines of the rhombus's edges: the same four
   straight lines, found to sub-pixel instead of to an accumulator's bins.
   Three passes, each from the vertices of the one before.
3. **Vertices.** Adjacent edge lines intersect at the four vertices; the
   diagonals top–bottom and left–right intersect at the fifth point.
4. **Checks** (anything failing gives no detection, never a guess): the
   vertical diagonal within 20° of vertical and the horizontal one within 25°
   of horizontal, opposite edges within 20° of parallel, h_I/l_I between half
   and five times Dv/Dh, the intersection near the middle of each diagonal,
   edge-fit residuals below 0.6 px, a uniform dark inside and a uniform light
   ring (the patch) around it with at least ``min_contrast`` grey levels
   between them, and every vertex at least ``border_px`` inside the image (a
   marker cut by the border is rejected).

Features (pixels): ``h_I`` = |top − bottom|; ``u_I`` = u(centre) − c_u;
``l1`` = u(centre) − u(left); ``l2`` = u(right) − u(centre), see
:mod:`services.vision.features`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np

from services.vision.features import MarkerFeatures
from services.vision.subpixel import as_gray, fit_lines, intersect, rising_crossing, sample
from shared.models import CameraModel, HumanoidModel, MarkerModel

log = logging.getLogger(__name__)

Point = tuple[float, float]

MAX_TILT_V_DEG = 20.0       # vertical diagonal off vertical
MAX_TILT_H_DEG = 25.0       # horizontal diagonal off horizontal
MAX_NONPARALLEL_DEG = 20.0  # opposite edges (perspective makes them converge up close)
MAX_EDGE_RMS_PX = 0.6
RING_GAP_PX = 1.5            # the light ring is sampled this far outside each edge,
RING_GAP_FRACTION = 0.04     # plus this fraction of the vertical diagonal (stays in the patch)
INNER_SCALES = (0.15, 0.3, 0.45)  # dark samples on the diagonals, fractions of the half-diagonals


@dataclass(frozen=True)
class MarkerDetection:
    """The rhombus's five image points (u, v) in pixels and its §6 features."""
    top: Point
    bottom: Point
    left: Point
    right: Point
    centre: Point
    features: MarkerFeatures
    contrast: float        # patch minus rhombus grey level
    edge_rms_px: float     # worst edge-fit residual

    def points(self) -> np.ndarray:
        """(5, 2) array: top, bottom, left, right, centre."""
        return np.array([self.top, self.bottom, self.left, self.right, self.centre])


def _order_quad(q: np.ndarray) -> np.ndarray | None:
    """Order 4 points as top, right, bottom, left (None if not rhombus-like)."""
    top, bottom = int(np.argmin(q[:, 1])), int(np.argmax(q[:, 1]))
    rest = [i for i in range(4) if i not in (top, bottom)]
    if top == bottom or len(rest) != 2:
        return None
    left, right = sorted(rest, key=lambda i: q[i, 0])
    return q[[top, right, bottom, left]]


def _edges_of(quad: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edge i of quad runs from vertex i to vertex i+1: (vectors (4, 2), lengths (4,), outward unit normals (4, 2))."""
    q = quad.tolist()                    # four points: plain floats are cheaper than numpy here
    cu, cv = sum(p[0] for p in q) / 4.0, sum(p[1] for p in q) / 4.0
    ab, length, normal = [], [], []
    for i in range(4):
        (ua, va), (ub, vb) = q[i], q[(i + 1) % 4]
        du, dv = ub - ua, vb - va
        n = math.hypot(du, dv)
        nu, nv = dv / max(n, 1e-9), -du / max(n, 1e-9)
        if nu * (ua - cu) + nv * (va - cv) < 0:
            nu, nv = -nu, -nv            # outward: dark inside to light outside
        ab.append((du, dv))
        length.append(n)
        normal.append((nu, nv))
    return np.array(ab), np.array(length), np.array(normal)


def _fit_edges(gray: np.ndarray, quad: np.ndarray, half_width: float, t0: float,
               level: float) -> list[tuple[np.ndarray, np.ndarray, float]] | None:
    """Fit the four edge lines of quad (top, right, bottom, left) to the ``level`` crossing.

    Each edge gets one profile every 1.5 px (6 to 40) over its middle part
    [t0, 1 − t0]; the profiles of all four edges are sampled and the lines
    fitted in one batch. Returns [(point, unit direction, rms px)] per edge,
    or None if an edge is not found.
    """
    s = np.arange(-half_width, half_width + 1e-6, 0.5, dtype=np.float32)
    ab, length, normal = _edges_of(quad)
    counts = np.clip(length / 1.5, 6, 40).astype(int)
    edge = np.repeat(np.arange(4), counts)
    starts = np.cumsum(counts) - counts
    t = t0 + (1.0 - 2.0 * t0) * (np.arange(len(edge)) - starts[edge]) / (counts[edge] - 1)
    base = quad[edge] + t[:, None] * ab[edge]
    nrm = normal[edge]
    prof = sample(gray, base[:, 0:1] + s[None, :] * nrm[:, 0:1], base[:, 1:2] + s[None, :] * nrm[:, 1:2])
    pts = base + rising_crossing(prof, s, level)[:, None] * nrm
    found = np.bincount(edge, np.isfinite(pts[:, 0]), 4)
    if np.any(found < np.maximum(4, counts // 2)):
        return None
    p, d, rms, ok, _ = fit_lines(pts, edge, 4)
    if not ok.all():
        return None
    return [(p[i], d[i], float(rms[i])) for i in range(4)]


def _vertices(edges) -> np.ndarray | None:
    out = []
    for i in range(4):  # vertex i between edge i-1 and edge i: top, right, bottom, left
        (p1, d1, _), (p2, d2, _) = edges[i - 1], edges[i]
        x = intersect(p1, d1, p2, d2)
        if x is None:
            return None
        out.append(x)
    return np.array(out)


def _levels(gray: np.ndarray, quad: np.ndarray) -> tuple[float, float, float, float]:
    """(dark median, dark spread, light median, light spread) inside and around the rhombus.

    Inside: points on the diagonals near the centre. Around: points a few
    pixels outside each edge (perpendicular), well inside the light patch.
    Spreads are 90th minus 10th percentile.
    """
    c = quad.mean(axis=0)
    inner = (c + np.asarray(INNER_SCALES)[:, None, None] * (quad - c)).reshape(-1, 2)
    size = float(np.hypot(*(quad[2] - quad[0])))
    gap = RING_GAP_PX + RING_GAP_FRACTION * size
    ab, _, normal = _edges_of(quad)
    t = np.linspace(0.1, 0.9, 10)[None, :, None]
    ring = (quad[:, None, :] + t * ab[:, None, :] + gap * normal[:, None, :]).reshape(-1, 2)
    pts = np.concatenate([inner, ring])
    vals = sample(gray, pts[:, 0], pts[:, 1])
    out = []
    for v in (np.sort(vals[:len(inner)]), np.sort(vals[len(inner):])):
        n = len(v)
        out += [float(v[n // 2]), float(v[(9 * n) // 10] - v[n // 10])]
    return out[0], out[1], out[2], out[3]


def _angle_deg(v: np.ndarray) -> float:
    return math.degrees(math.atan2(v[1], v[0]))


def _plausible(quad: np.ndarray, aspect: float, slack_deg: float = 0.0) -> bool:
    """Shape checks on (top, right, bottom, left) vertices; ``slack_deg`` loosens the angles.

    ``aspect`` is the marker's Dv/Dh; the image ratio h_I/l_I may range from
    half of it (off-axis stretching up close) to five times it (a face seen
    ~75° off its normal).
    """
    top, right, bottom, left = quad
    vert = bottom - top
    horiz = right - left
    if (abs(_angle_deg(vert) - 90.0) > MAX_TILT_V_DEG + slack_deg
            or abs(_angle_deg(horiz)) > MAX_TILT_H_DEG + slack_deg):
        return False
    h, l = float(np.hypot(*vert)), float(np.hypot(*horiz))
    if not (0.5 * aspect <= h / max(l, 1e-9) <= 5.0 * aspect):
        return False
    for a, b in ((right - top, bottom - left), (bottom - right, top - left)):
        ang = abs(_angle_deg(a) - _angle_deg(b)) % 180.0
        if min(ang, 180.0 - ang) > MAX_NONPARALLEL_DEG + slack_deg:
            return False
    x = intersect(top, vert, left, horiz)
    if x is None:
        return False
    sv = float((x - top) @ vert) / (h * h)
    sh = float((x - left) @ horiz) / (l * l)
    return 0.35 <= sv <= 0.65 and 0.25 <= sh <= 0.75


def _contrast_ok(gray: np.ndarray, quad: np.ndarray, min_contrast: float, max_spread: float
                 ) -> tuple[float, float] | None:
    """(dark, light) levels if the rhombus is uniformly dark inside a uniform light ring."""
    dark, dark_spread, light, light_spread = _levels(gray, quad)
    contrast = light - dark
    if contrast < min_contrast or max(dark_spread, light_spread) > max_spread * contrast:
        return None
    return dark, light


def _inside(quad: np.ndarray, shape: tuple[int, int], border_px: float) -> bool:
    h, w = shape
    return bool(quad[:, 0].min() >= border_px and quad[:, 1].min() >= border_px
                and quad[:, 0].max() <= w - 1 - border_px and quad[:, 1].max() <= h - 1 - border_px)


def _refine(gray: np.ndarray, quad: np.ndarray, camera: CameraModel, min_contrast: float,
            border_px: float, aspect: float) -> MarkerDetection | None:
    """Sub-pixel vertices, checks and features of one candidate (None if it fails a check)."""
    levels = _contrast_ok(gray, quad, min_contrast, 1.0)  # coarse vertices: contrast only
    if levels is None:
        log.debug("candidate %s: no dark rhombus in a light ring", quad.round(1).tolist())
        return None
    level = 0.5 * sum(levels)
    edges = None
    size = float(np.hypot(*(quad[2] - quad[0])))
    for half_width, t0 in ((4.0, 0.25), (3.0, 0.2), (2.5, 0.18)):
        edges = _fit_edges(gray, quad, half_width, t0, level)
        if edges is None:
            log.debug("candidate %s: edge fit failed", quad.round(1).tolist())
            return None
        new = _vertices(edges)
        if new is None or np.max(np.abs(new - quad)) > max(6.0, 0.2 * size):
            log.debug("candidate %s: vertices moved too far", quad.round(1).tolist())
            return None
        quad = new
    rms = max(e[2] for e in edges)
    if rms > MAX_EDGE_RMS_PX or not _plausible(quad, aspect) or not _inside(quad, gray.shape, border_px):
        log.debug("candidate %s: rms %.2f px, shape or border check failed", quad.round(1).tolist(), rms)
        return None
    levels = _contrast_ok(gray, quad, min_contrast, 0.25)
    if levels is None:
        log.debug("candidate %s: contrast check failed after refinement", quad.round(1).tolist())
        return None
    contrast = levels[1] - levels[0]
    top, right, bottom, left = quad
    centre = intersect(top, bottom - top, left, right - left)
    feats = MarkerFeatures(h_I=float(np.hypot(*(bottom - top))), u_I=float(centre[0] - camera.cu_px),
                           l1=float(centre[0] - left[0]), l2=float(right[0] - centre[0]))
    if feats.l1 <= 0 or feats.l2 <= 0:
        return None
    as_pt = lambda p: (float(p[0]), float(p[1]))  # noqa: E731
    return MarkerDetection(top=as_pt(top), bottom=as_pt(bottom), left=as_pt(left), right=as_pt(right),
                           centre=as_pt(centre), features=feats, contrast=contrast, edge_rms_px=rms)


def _extremes(pts: np.ndarray, tol: float = 1.0) -> np.ndarray:
    """Top, right, bottom, left extreme points of a contour (N, 2).

    Each is the middle of the contour points within ``tol`` of the extreme
    coordinate, so a blunt vertex (a flat run) is placed at its centre.
    """
    out = []
    for axis, sign in ((1, -1), (0, 1), (1, 1), (0, -1)):
        val = sign * pts[:, axis]
        run = pts[val >= val.max() - tol]
        other = 1 - axis
        p = np.empty(2)
        p[axis] = pts[np.argmax(val), axis]
        p[other] = 0.5 * (run[:, other].min() + run[:, other].max())
        out.append(p)
    return np.array(out)


def _candidates(gray: np.ndarray, min_area_px: float, max_area_px: float, aspect: float) -> list[np.ndarray]:
    """Convex dark quadrilaterals (full-resolution vertices, top/right/bottom/left)."""
    small = cv2.resize(gray, (gray.shape[1] // 2, gray.shape[0] // 2), interpolation=cv2.INTER_AREA)
    _, binary = cv2.threshold(small, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    contours, hierarchy = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return []
    hs, ws = small.shape
    out = []
    for c, hier in zip(contours, hierarchy.reshape(-1, 4), strict=True):
        if hier[3] != -1:
            continue
        area = cv2.contourArea(c) * 4.0
        if not (min_area_px <= area <= max_area_px):
            continue
        x, y, bw, bh = cv2.boundingRect(c)
        if x <= 0 or y <= 0 or x + bw >= ws or y + bh >= hs:
            continue  # touches the border: possibly cut
        poly = cv2.approxPolyDP(c, 0.05 * cv2.arcLength(c, True), True)
        if len(poly) != 4 or not cv2.isContourConvex(poly):
            continue
        # the contour's extreme points are the vertices of a rhombus with near
        # vertical / horizontal diagonals, and better placed than approxPolyDP's
        quad = _order_quad(_extremes(c.reshape(-1, 2).astype(float)) * 2.0 + 0.5)
        if quad is not None and _plausible(quad, aspect, slack_deg=15.0):
            out.append(quad)
    return out


def detect_marker(image: np.ndarray, camera: CameraModel, marker: MarkerModel, *,
                  min_contrast: float = 40.0, border_px: float = 2.0, min_area_px: float = 60.0,
                  max_area_fraction: float = 0.25, origin: tuple[int, int] = (0, 0),
                  frame_shape: tuple[int, int] | None = None) -> MarkerDetection | None:
    """Find the rhombus in a grey or BGR frame; None when absent, cut or implausible.

    camera: for the principal point (u_I). marker: its diagonals' ratio bounds
    the accepted shapes. min_contrast: grey levels between the light patch
    and the dark rhombus. border_px: every vertex must be this far inside the
    image. min_area_px, max_area_fraction: the rhombus's area bounds (px², and
    a fraction of the frame). With several valid candidates the one with the
    highest contrast wins.

    origin, frame_shape: ``image`` is the window of a frame (rows, cols) whose
    pixel (0, 0) is the frame's (u, v) = ``origin`` (the vision node's search
    window, :func:`services.vision.pipeline.find_marker_near`): the same checks
    within the window, the area bound the frame's, the points in frame pixels.
    """
    gray = as_gray(image)
    aspect = marker.diag_v_m / marker.diag_h_m
    rows, cols = frame_shape or gray.shape[:2]
    max_area = max_area_fraction * rows * cols
    du, dv = origin
    if du:
        camera = dataclasses.replace(camera, cu_px=camera.cu_px - du)     # u_I from the frame's principal point
    best = None
    for quad in _candidates(gray, min_area_px, max_area, aspect):
        det = _refine(gray, quad, camera, min_contrast, border_px, aspect)
        if det is not None and (best is None or det.contrast > best.contrast):
            best = det
    if best is None or origin == (0, 0):
        return best
    shift = lambda p: (p[0] + du, p[1] + dv)  # noqa: E731
    return dataclasses.replace(best, top=shift(best.top), bottom=shift(best.bottom), left=shift(best.left),
                               right=shift(best.right), centre=shift(best.centre))


def exclusion_box(det: MarkerDetection, camera: CameraModel, marker: MarkerModel,
                  humanoid: HumanoidModel, margin: float = 0.25) -> tuple[int, int, int, int]:
    """Image box (u0, v0, u1, v1) px that holds the humanoid seen behind ``det``.

    The marker's scale gives its depth d = f·Dv/h_I; the body (width and
    height of ``humanoid``, grown by ``margin`` of itself) is placed at that
    depth under the marker. Level-camera approximation; for masking only.
    """
    d = camera.focal_px * marker.diag_v_m / det.features.h_I
    k = camera.focal_px / d
    half_w = (0.5 + margin) * max(humanoid.body_width_m, marker.patch_width_m) * k
    u_c, v_c = det.centre
    top_m = max(humanoid.body_height_m, marker.centre_height_m + marker.patch_height_m / 2)
    v0 = v_c - (top_m - marker.centre_height_m + margin * 0.1) * k
    v1 = v_c + (marker.centre_height_m + margin * 0.1) * k
    return int(u_c - half_w), int(v0), int(math.ceil(u_c + half_w)), int(math.ceil(v1))
