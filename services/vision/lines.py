"""Detect the floor's grid lines and measure them in Karel's frame (THESIS.md §4.1).

Output lines are in Karel's frame K (x forward, y left, metres, origin at
Karel's centre on the floor) in normal form x·cos α + y·sin α = ρ with ρ ≥ 0,
α in [−π, π).

Pipeline (pure function of one grey or BGR frame):

1. **Region.** Only the near floor: image rows below the projection of the
   floor point ``max_range_m`` ahead of the camera (far lines are thinner
   than a pixel and cannot be placed to the centimetre). Rectangles in
   ``exclude`` (e.g. the humanoid's box from
   :func:`services.vision.marker.exclusion_box`) are masked out.
2. **Thin dark evidence.** A morphological black-hat (closing minus image)
   keeps only dark features narrower than its kernel: lines, not the body or
   the obstacles. It is thresholded, halved, and ``cv2.HoughLinesP`` finds
   segments (OpenCV 5 returns (N, 4)).
3. **Hypotheses.** Segments are back-projected through the floor homography
   into K and grouped when their floor lines agree (both edges and the inside
   of a 2 cm line give one group).
4. **Sub-pixel refinement.** Along each hypothesis, grey profiles across the
   line are sampled at full resolution; at each, the dark bump's centre is
   the midpoint of its two half-depth crossings (so a wide line gives the
   centre line between its two edges). A sample counts only if it looks like
   a floor line: light floor of equal brightness on both sides, enough
   depth, and a width matching the image width of a ``line_width_m`` strip
   at that place (predicted through the homography). This rejects the
   rhombus's edges, box edges and the like. A robust straight-line fit to the
   centres, back-projected to the floor at its two ends, gives (ρ, α).
5. **Merging.** Lines that agree within ``merge_rho_m`` and ``merge_alpha_deg``
   are one physical line; the best supported is kept.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from services.vision.subpixel import as_gray, fit_line, sample
from shared.geometry import wrap_scalar
from shared.models import CameraModel

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FloorLine:
    """A detected floor line: normal form in K and its image segment (u0, v0, u1, v1) px."""
    rho_m: float
    alpha_rad: float
    segment_px: tuple[float, float, float, float]
    n_points: int       # profile samples supporting the fit
    rms_px: float       # residual of the image-line fit
    cov: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 0.0), (0.0, 0.0))
    """Estimated covariance of (ρ [m], α [rad]) from the fit (see :func:`detect_floor_lines`)."""

    @property
    def rho_alpha(self) -> tuple[float, float]:
        return self.rho_m, self.alpha_rad


def normalize_line(rho: float, alpha: float) -> tuple[float, float]:
    """Normal form with ρ ≥ 0 (flip α by π when needed), α wrapped to [−π, π)."""
    if rho < 0:
        rho, alpha = -rho, alpha + math.pi
    return rho, wrap_scalar(alpha)


def world_line_in_karel(beta: float, c: float, karel_pose: Sequence[float]) -> tuple[float, float]:
    """THESIS.md §4.1: world line n·p = c, n = (cos β, sin β), seen from Karel at (x, y, θ)."""
    x, y, th = karel_pose
    return normalize_line(c - x * math.cos(beta) - y * math.sin(beta), beta - th)


def line_from_floor_points(p: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """(ρ, α) of the line through two floor points of K."""
    t = (q - p) / np.linalg.norm(q - p)
    n = np.array([-t[1], t[0]])
    return normalize_line(float(n @ p), math.atan2(n[1], n[0]))


def same_line(a: tuple[float, float], b: tuple[float, float], rho_tol: float, alpha_tol: float) -> bool:
    """Do two normalized (ρ, α) describe the same line? (handles the flip at ρ ≈ 0)."""
    da = abs(wrap_scalar(a[1] - b[1]))
    if da <= alpha_tol and abs(a[0] - b[0]) <= rho_tol:
        return True
    return abs(da - math.pi) <= alpha_tol and abs(a[0] + b[0]) <= rho_tol


def _floor_row(camera: CameraModel, dist_m: float) -> float:
    """Image row of the floor point ``dist_m`` straight ahead of the camera."""
    p = np.array([[camera.offset_m + dist_m, 0.0, 0.0]])
    return float(camera.project(p)[0, 1])


def _segments(gray: np.ndarray, v0: int, exclude, kernel_px: int, min_contrast: float) -> np.ndarray:
    """Hough segments (N, 4) in full-resolution pixels from the black-hat of rows v0:.

    Works at half resolution: averaging 2×2 pixels halves the noise, so the
    black-hat of the noise stays well under the threshold.
    """
    roi = gray[v0:]
    small = cv2.resize(roi, (roi.shape[1] // 2, roi.shape[0] // 2), interpolation=cv2.INTER_AREA)
    k = max(3, kernel_px // 2) | 1
    hat = cv2.morphologyEx(small, cv2.MORPH_BLACKHAT, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)))
    for u_a, v_a, u_b, v_b in exclude:
        r0, r1 = max(0, int(v_a - v0) // 2), max(0, int(v_b - v0) // 2 + 1)
        hat[r0:r1, max(0, int(u_a) // 2):max(0, int(u_b) // 2 + 1)] = 0
    _, binary = cv2.threshold(hat, min_contrast * 0.6, 255, cv2.THRESH_BINARY)
    segs = cv2.HoughLinesP(binary, 1, math.pi / 180, threshold=20, minLineLength=15, maxLineGap=4)
    if segs is None:
        return np.zeros((0, 4))
    segs = np.asarray(segs, float).reshape(-1, 4) * 2.0 + 0.5
    segs[:, [1, 3]] += v0
    return segs


def _group(segs: np.ndarray, camera: CameraModel, rho_tol: float, alpha_tol: float
           ) -> list[tuple[tuple[float, float], np.ndarray]]:
    """Group segments whose floor lines agree: [(rough (ρ, α), (M, 4) segments)], longest first."""
    floor = camera.pixels_to_floor(segs.reshape(-1, 2)).reshape(-1, 4)
    length = np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])
    groups: list[tuple[tuple[float, float], list[int]]] = []
    for i in np.argsort(-length):
        p, q = floor[i, :2], floor[i, 2:]
        if not (np.all(np.isfinite(floor[i])) and np.linalg.norm(q - p) > 1e-6):
            continue
        line = line_from_floor_points(p, q)
        for ref, members in groups:
            if same_line(ref, line, rho_tol, alpha_tol):
                members.append(i)
                break
        else:
            groups.append((line, [i]))
    total = [float(length[m].sum()) for _, m in groups]
    order = np.argsort(total)[::-1]
    return [(groups[i][0], segs[groups[i][1]]) for i in order]


def _predicted_width(camera: CameraModel, pts: np.ndarray, normal_img: np.ndarray,
                     line_width_m: float) -> np.ndarray:
    """Image width (px, across the image line) of a floor strip ``line_width_m`` wide at pts.

    ``normal_img`` is the unit normal of the image line. Moving one pixel
    along it moves the floor point by Δ; only Δ's component across the floor
    line (whose direction is the back-projected image line) changes the
    distance to the line, so the width is line_width_m / |Δ·n_floor|.
    """
    along = np.array([normal_img[1], -normal_img[0]])
    f_along = camera.pixels_to_floor(pts + 2.0 * along) - camera.pixels_to_floor(pts - 2.0 * along)
    delta = (camera.pixels_to_floor(pts + 2.0 * normal_img) - camera.pixels_to_floor(pts - 2.0 * normal_img)) / 4.0
    with np.errstate(invalid="ignore", divide="ignore"):
        n_floor = np.column_stack([-f_along[:, 1], f_along[:, 0]]) / np.hypot(f_along[:, 0], f_along[:, 1])[:, None]
        width = line_width_m / np.abs(np.sum(delta * n_floor, axis=1))
    return width  # NaN above the horizon


def _profile_centres(gray: np.ndarray, base: np.ndarray, normal: np.ndarray, width: np.ndarray,
                     min_contrast: float, max_offset: float) -> np.ndarray:
    """Sub-pixel offsets (along ``normal``) of the line centre at each base point; NaN if not a floor line."""
    n = len(base)
    half = np.nan_to_num(width, nan=1.0) / 2.0
    reach = float(np.clip(np.nanmax(half) + 5.0, 5.0, 20.0)) if n else 5.0
    s = np.arange(-reach, reach + 1e-6, 0.5, dtype=np.float32)
    prof = sample(gray, base[:, 0:1] + s[None, :] * normal[0], base[:, 1:2] + s[None, :] * normal[1])
    inner = half[:, None] + 1.5
    core = np.abs(s)[None, :] <= inner
    left = (s[None, :] < -inner) & (s[None, :] >= -inner - 3.0)
    right = (s[None, :] > inner) & (s[None, :] <= inner + 3.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        b_left = np.sum(np.where(left, prof, 0.0), axis=1) / np.sum(left, axis=1)
        b_right = np.sum(np.where(right, prof, 0.0), axis=1) / np.sum(right, axis=1)
    core_prof = np.where(core, prof, np.inf)
    k = np.argmin(core_prof, axis=1)
    i_min = core_prof[np.arange(n), k]
    bg = np.minimum(b_left, b_right)
    depth = bg - i_min
    level = (bg + i_min) / 2.0
    idx = np.arange(len(s))[None, :]
    above = prof >= level[:, None]
    j_l = np.max(np.where(above & (idx < k[:, None]), idx, -1), axis=1)
    j_r = np.min(np.where(above & (idx > k[:, None]), idx, len(s)), axis=1)
    ok = (j_l >= 0) & (j_r < len(s)) & (depth >= min_contrast)
    ok &= np.abs(b_left - b_right) <= np.maximum(12.0, 0.3 * depth)
    j_l, j_r = np.clip(j_l, 0, len(s) - 2), np.clip(j_r, 1, len(s) - 1)
    rows = np.arange(n)
    a0, a1 = prof[rows, j_l], prof[rows, j_l + 1]  # falling: a0 >= level > a1
    c0, c1 = prof[rows, j_r - 1], prof[rows, j_r]  # rising: c0 < level <= c1
    with np.errstate(invalid="ignore", divide="ignore"):
        x_l = s[j_l] + 0.5 * (a0 - level) / (a0 - a1)
        x_r = s[j_r - 1] + 0.5 * (level - c0) / (c1 - c0)
    measured = x_r - x_l
    pred = np.nan_to_num(width, nan=0.0)
    ok &= np.where(pred >= 2.0, (measured >= 0.6 * pred) & (measured <= 1.6 * pred + 0.5),
                   measured <= pred + 2.2)
    with np.errstate(invalid="ignore"):
        centre = 0.5 * (x_l + x_r)
        ok &= np.isfinite(centre) & np.isfinite(width) & (np.abs(centre) <= max_offset)
    return np.where(ok, centre, np.nan)


@dataclass(frozen=True)
class _Setup:
    """Everything the per-line refinement needs about the frame and the tunables."""
    gray: np.ndarray
    camera: CameraModel
    v0: int
    exclude: tuple
    line_width_m: float
    min_contrast: float
    step_px: float
    max_rms_px: float
    max_range_m: float
    sigma_floor_px: float
    max_sigma_rho_m: float
    max_sigma_alpha_rad: float


def _positions(st: _Setup, c: np.ndarray, d: np.ndarray, t_min: float, t_max: float) -> np.ndarray:
    """Sample points along the image line c + t·d inside the usable floor region."""
    base = c + np.arange(t_min, t_max, st.step_px)[:, None] * d
    h, w = st.gray.shape
    keep = (base[:, 0] >= 3) & (base[:, 0] <= w - 4) & (base[:, 1] >= st.v0) & (base[:, 1] <= h - 4)
    for u_a, v_a, u_b, v_b in st.exclude:
        keep &= ~((base[:, 0] >= u_a) & (base[:, 0] <= u_b) & (base[:, 1] >= v_a) & (base[:, 1] <= v_b))
    base = base[keep]
    floor = st.camera.pixels_to_floor(base)
    with np.errstate(invalid="ignore"):
        near = np.hypot(floor[:, 0] - st.camera.offset_m, floor[:, 1]) <= st.max_range_m
    return base[near]


def _centres(st: _Setup, base: np.ndarray, normal: np.ndarray, max_offset: float) -> np.ndarray:
    """Line-centre points (N, 2) found across the line at ``base``; NaN rows where none."""
    width = _predicted_width(st.camera, base, normal, st.line_width_m)
    off = _profile_centres(st.gray, base, normal, width, st.min_contrast,
                           max_offset + 0.5 * float(np.nanmax(width, initial=0.0)))
    return base + off[:, None] * normal


def _refine(st: _Setup, group: np.ndarray) -> FloorLine | None:
    """Measure the line seeded by a group of Hough segments; None if it is not a floor line."""
    ends = group.reshape(-1, 2)
    fit = fit_line(ends, reject_sigma=10.0, min_tol=50.0, min_points=2)
    if fit is None:
        return None
    c, d, _, _ = fit
    proj = (ends - c) @ d
    base = _positions(st, c, d, proj.min() - 10.0, proj.max() + 10.0)
    if len(base) < 10:
        return None
    # pass 1, on every third position: cheap rejection and a first sub-pixel line
    pts = _centres(st, base[::3], np.array([-d[1], d[0]]), 4.0)
    good = np.isfinite(pts[:, 0])
    if good.sum() < 4 or good.mean() < 0.3:
        return None
    fit = fit_line(pts[good], reject_sigma=3.0, min_tol=0.5)
    if fit is None:
        return None
    c, d, _, _ = fit
    # pass 2, every position, profiles centred on the pass-1 line
    base = c + ((base - c) @ d)[:, None] * d
    pts = _centres(st, base, np.array([-d[1], d[0]]), 1.5)
    pts = pts[np.isfinite(pts[:, 0])]
    fit = fit_line(pts, reject_sigma=3.0, min_tol=0.3)
    if fit is None:
        return None
    c, d, rms, mask = fit
    pts = pts[mask]
    if len(pts) < 10 or rms > st.max_rms_px:
        return None
    along = (pts - c) @ d
    a, b = c + along.min() * d, c + along.max() * d
    floor = st.camera.pixels_to_floor(np.array([a, b]))
    if not np.all(np.isfinite(floor)) or np.linalg.norm(floor[1] - floor[0]) < 0.2 or np.hypot(*(b - a)) < 30:
        return None
    rho, alpha = line_from_floor_points(floor[0], floor[1])
    cov = _covariance(st.camera, a, b, (rho, alpha), max(rms, st.sigma_floor_px), len(pts))
    if cov is None or cov[0, 0] > st.max_sigma_rho_m ** 2 or cov[1, 1] > st.max_sigma_alpha_rad ** 2:
        return None
    return FloorLine(rho_m=rho, alpha_rad=alpha, segment_px=(float(a[0]), float(a[1]), float(b[0]), float(b[1])),
                     n_points=int(len(pts)), rms_px=float(rms), cov=tuple(map(tuple, cov.tolist())))


def _covariance(camera: CameraModel, a: np.ndarray, b: np.ndarray, line: tuple[float, float],
                sigma_px: float, n: int) -> np.ndarray | None:
    """2×2 covariance of (ρ, α) for an image line fitted to n points a..b with residual sigma_px.

    The fitted line's offset and angle have standard deviations σ/√n and
    σ·√(12/n)/L (uniform points over length L); they are propagated to the
    floor by finite differences of the back-projection.
    """
    length = float(np.hypot(*(b - a)))
    d = (b - a) / length
    normal = np.array([-d[1], d[0]])
    mid = 0.5 * (a + b)
    sig = np.array([sigma_px / math.sqrt(n), sigma_px * math.sqrt(12.0 / n) / length])
    jac = np.empty((2, 2))
    for k, (da, db) in enumerate(((normal, normal), (-0.5 * length * normal, 0.5 * length * normal))):
        h = 0.5 if k == 0 else 0.5 / length  # a half-pixel shift / a small rotation (rad)
        fl = camera.pixels_to_floor(np.array([a + h * da, b + h * db]))
        if not np.all(np.isfinite(fl)):
            return None
        r2, a2 = line_from_floor_points(fl[0], fl[1])
        if abs(wrap_scalar(a2 - line[1])) > math.pi / 2:  # flipped through ρ = 0
            r2, a2 = -r2, a2 + math.pi
        jac[:, k] = [(r2 - line[0]) / h, wrap_scalar(a2 - line[1]) / h]
    return jac @ np.diag(sig ** 2) @ jac.T


def detect_floor_lines(image: np.ndarray, camera: CameraModel, *, line_width_m: float = 0.02,
                       max_range_m: float = 2.0, exclude: Sequence[Sequence[float]] = (),
                       min_contrast: float = 15.0, merge_rho_m: float = 0.08,
                       merge_alpha_deg: float = 4.0, step_px: float = 3.0,
                       max_rms_px: float = 0.35, sigma_floor_px: float = 0.15,
                       max_sigma_rho_m: float = 0.01, max_sigma_alpha_deg: float = 0.5) -> list[FloorLine]:
    """Floor lines in Karel's frame from a grey or BGR frame (see the module docstring).

    line_width_m: physical width of the floor lines. max_range_m: farthest
    floor distance from the camera used. exclude: image rectangles
    (u0, v0, u1, v1) px to ignore. min_contrast: grey levels a line must be
    darker than the floor. merge_*: two measurements closer than these are
    one line. step_px: spacing of the profiles along a line. max_rms_px: the
    largest residual of a line fit accepted. Returns lines, best supported first.
    """
    gray = as_gray(image)
    h, _ = gray.shape
    v0 = int(math.ceil(max(camera.horizon_v_px + 2.0, _floor_row(camera, max_range_m))))
    if v0 >= h - 10:
        return []
    # the black-hat kernel must span the thickest line, found at the bottom row
    bottom = np.array([[camera.cu_px, h - 1.0]])
    thick = _predicted_width(camera, bottom, np.array([0.0, 1.0]), line_width_m)[0]
    kernel_px = int(np.clip(2.0 * thick + 5.0, 9, 61)) | 1 if np.isfinite(thick) else 25
    exclude = tuple(tuple(float(x) for x in box) for box in exclude)
    segs = _segments(gray, v0, exclude, kernel_px, min_contrast)
    st = _Setup(gray, camera, v0, exclude, line_width_m, min_contrast, step_px, max_rms_px, max_range_m,
                sigma_floor_px, max_sigma_rho_m, math.radians(max_sigma_alpha_deg))
    merge_alpha = math.radians(merge_alpha_deg)
    lines: list[FloorLine] = []
    for rough, group in _group(segs, camera, merge_rho_m, merge_alpha):
        if any(same_line(other.rho_alpha, rough, merge_rho_m, merge_alpha) for other in lines):
            continue  # already measured
        line = _refine(st, group)
        if line is None:
            continue
        for i, other in enumerate(lines):
            if same_line(other.rho_alpha, line.rho_alpha, merge_rho_m, merge_alpha):
                if line.n_points > other.n_points:
                    lines[i] = line
                break
        else:
            lines.append(line)
    return sorted(lines, key=lambda ln: -ln.n_points)
