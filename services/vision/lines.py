"""Detect the floor's grid lines and measure them in Karel's frame (docs/thesis.md §4.1).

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
4. **Sub-pixel refinement** (:mod:`services.vision.line_profiles`). Along
   each hypothesis, grey profiles across the line are sampled at full
   resolution; at each, the dark bump's centre is the midpoint of its two
   half-depth crossings (so a wide line gives the centre line between its
   two edges). A sample counts only if it looks like a floor line: light
   floor of equal brightness on both sides, enough depth, and a width
   matching the image width of a ``line_width_m`` strip at that place
   (predicted through the homography). This rejects the rhombus's edges, box
   edges and the like. Pass 1 probes every third position of all hypotheses
   in one batch and drops the ones that are not lines; pass 2 re-centres the
   profiles on the pass-1 line and samples every ``step_px``. A robust
   straight-line fit to the centres, back-projected to the floor at its two
   ends, gives (ρ, α).
5. **Gates and merging.** A fit must have a small residual and an estimated
   σ_ρ ≤ ``max_sigma_rho_m`` and σ_α ≤ ``max_sigma_alpha_deg`` (short or far
   lines fail); the covariance is returned with the line for the filter.
   Lines that agree within ``merge_rho_m`` and ``merge_alpha_deg`` are one
   physical line; the best supported is kept.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from services.vision.line_profiles import line_covariance, predicted_width, profile_centres
from services.vision.subpixel import as_gray, fit_line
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
    """docs/thesis.md §4.1: world line n·p = c, n = (cos β, sin β), seen from Karel at (x, y, θ)."""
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
    """Image row of the floor point ``dist_m`` straight ahead of the camera.

    With roll or yaw, the smallest row over the floor points at ``dist_m``
    from the camera that fall inside the image (the search region's top).
    """
    if camera.roll_deg == 0.0 and camera.yaw_deg == 0.0:
        p = np.array([[camera.offset_m + dist_m, camera.lateral_m, 0.0]])
        return float(camera.project(p)[0, 1])
    phi = np.radians(np.arange(-80.0, 80.5, 1.0)) + math.radians(camera.yaw_deg)
    p = np.column_stack([camera.offset_m + dist_m * np.cos(phi), camera.lateral_m + dist_m * np.sin(phi),
                         np.zeros(len(phi))])
    pc = camera.karel_to_camera(p)
    front = pc[:, 2] > 1e-6
    uv = camera.camera_to_pixels(pc[front])
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= camera.width_px - 1)
    return float(uv[inside, 1].min()) if inside.any() else float(camera.height_px)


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


@dataclass(frozen=True)
class _Setup:
    """The frame and the tunables of one detection."""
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


def _positions(st: _Setup, lines: list[tuple[np.ndarray, np.ndarray, float, float]]) -> list[np.ndarray]:
    """For each image line (c, d, t_min, t_max): points c + t·d every ``step_px`` in the usable floor."""
    h, w = st.gray.shape
    bases = [c + np.arange(t0, t1, st.step_px)[:, None] * d for c, d, t0, t1 in lines]
    if not bases:
        return []
    base = np.concatenate(bases)
    keep = (base[:, 0] >= 3) & (base[:, 0] <= w - 4) & (base[:, 1] >= st.v0) & (base[:, 1] <= h - 4)
    for u_a, v_a, u_b, v_b in st.exclude:
        keep &= ~((base[:, 0] >= u_a) & (base[:, 0] <= u_b) & (base[:, 1] >= v_a) & (base[:, 1] <= v_b))
    floor = st.camera.pixels_to_floor(base)
    with np.errstate(invalid="ignore"):
        keep &= np.hypot(floor[:, 0] - st.camera.offset_m, floor[:, 1]) <= st.max_range_m
    parts = np.split(np.arange(len(base)), np.cumsum([len(b) for b in bases])[:-1])
    return [base[i[keep[i]]] for i in parts]


def _centres(st: _Setup, bases: list[np.ndarray], dirs: list[np.ndarray], max_offset: float) -> list[np.ndarray]:
    """Line-centre points for several lines in one batch: one (N_i, 2) array each, NaN rows where none."""
    if not bases:
        return []
    counts = [len(b) for b in bases]
    base = np.concatenate(bases)
    normals = np.concatenate([np.tile([-d[1], d[0]], (n, 1)) for d, n in zip(dirs, counts, strict=True)])
    width = predicted_width(st.camera, base, normals, st.line_width_m)
    off = profile_centres(st.gray, base, normals, width, st.min_contrast, max_offset + 0.5 * np.nan_to_num(width))
    pts = base + off[:, None] * normals
    return np.split(pts, np.cumsum(counts)[:-1])


def _to_floor_line(st: _Setup, c: np.ndarray, d: np.ndarray, pts: np.ndarray):
    """(ρ, α) and the image end points of the fitted line over the extent of pts."""
    along = (pts - c) @ d
    a, b = c + along.min() * d, c + along.max() * d
    floor = st.camera.pixels_to_floor(np.array([a, b]))
    if not np.all(np.isfinite(floor)) or np.linalg.norm(floor[1] - floor[0]) < 1e-6:
        return None
    return line_from_floor_points(floor[0], floor[1]), a, b, float(np.linalg.norm(floor[1] - floor[0]))


def _seeds(st: _Setup, groups: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(c, d, positions) of the image line through each group's segment end points."""
    lines = []
    for group in groups:
        ends = group.reshape(-1, 2)
        fit = fit_line(ends, reject_sigma=10.0, min_tol=50.0, min_points=2)
        if fit is not None:
            c, d, _, _ = fit
            proj = (ends - c) @ d
            lines.append((c, d, proj.min() - 10.0, proj.max() + 10.0))
    return [(c, d, base) for (c, d, _, _), base in zip(lines, _positions(st, lines), strict=True) if len(base) >= 10]


def _finish(st: _Setup, c: np.ndarray, d: np.ndarray, pts: np.ndarray) -> FloorLine | None:
    """Final fit of one line's centre points, with the quality gates."""
    pts = pts[np.isfinite(pts[:, 0])]
    fit = fit_line(pts, reject_sigma=3.0, min_tol=0.3)
    if fit is None:
        return None
    c, d, rms, mask = fit
    pts = pts[mask]
    if len(pts) < 10 or rms > st.max_rms_px:
        return None
    res = _to_floor_line(st, c, d, pts)
    if res is None:
        return None
    (rho, alpha), a, b, floor_len = res
    if floor_len < 0.2 or np.hypot(*(b - a)) < 30:
        return None
    cov = line_covariance(st.camera, a, b, (rho, alpha), max(rms, st.sigma_floor_px), len(pts),
                          line_from_floor_points)
    if cov is None or cov[0, 0] > st.max_sigma_rho_m ** 2 or cov[1, 1] > st.max_sigma_alpha_rad ** 2:
        return None
    return FloorLine(rho_m=rho, alpha_rad=alpha, segment_px=(float(a[0]), float(a[1]), float(b[0]), float(b[1])),
                     n_points=int(len(pts)), rms_px=float(rms), cov=tuple(map(tuple, cov.tolist())))


def detect_floor_lines(image: np.ndarray, camera: CameraModel, *, line_width_m: float = 0.02,
                       max_range_m: float = 2.0, exclude: Sequence[Sequence[float]] = (),
                       min_contrast: float = 15.0, merge_rho_m: float = 0.08,
                       merge_alpha_deg: float = 4.0, step_px: float = 3.0,
                       max_rms_px: float = 0.35, sigma_floor_px: float = 0.15,
                       max_sigma_rho_m: float = 0.01, max_sigma_alpha_deg: float = 0.5) -> list[FloorLine]:
    """Floor lines in Karel's frame from a grey or BGR frame (see the module docstring).

    line_width_m: physical width of the floor lines (m). max_range_m: the
    farthest floor point used, from the camera (m). exclude: image rectangles
    (u0, v0, u1, v1) px to ignore. min_contrast: grey levels a line must be
    darker than the floor. merge_*: two measurements closer than these are
    one line. step_px: spacing of the profiles along a line. max_rms_px:
    largest residual of an accepted line fit. sigma_floor_px: least pixel
    noise assumed in the covariance; lines whose σ_ρ or σ_α exceed
    max_sigma_rho_m / max_sigma_alpha_deg are dropped (short or far lines).
    Returns lines, best supported first.
    """
    gray = as_gray(image)
    h, _ = gray.shape
    v0 = int(math.ceil(max(camera.horizon_v_max_px + 2.0, _floor_row(camera, max_range_m))))
    if v0 >= h - 10:
        return []
    # the black-hat kernel must span the thickest line, found at the bottom row
    thick = predicted_width(camera, np.array([[camera.cu_px, h - 1.0]]), np.array([[0.0, 1.0]]), line_width_m)[0]
    kernel_px = int(np.clip(2.0 * thick + 5.0, 9, 61)) | 1 if np.isfinite(thick) else 25
    exclude = tuple(tuple(float(x) for x in box) for box in exclude)
    st = _Setup(gray, camera, v0, exclude, line_width_m, min_contrast, step_px, max_rms_px, max_range_m,
                sigma_floor_px, max_sigma_rho_m, math.radians(max_sigma_alpha_deg))
    merge_alpha = math.radians(merge_alpha_deg)

    groups = _group(_segments(gray, v0, exclude, kernel_px, min_contrast), camera, merge_rho_m, merge_alpha)
    seeds = _seeds(st, [g for _, g in groups])
    # pass 1, every third position of all hypotheses at once: reject non-lines, first sub-pixel fit
    firsts: list[tuple[tuple[float, float], int, np.ndarray, np.ndarray, np.ndarray]] = []
    sparse = _centres(st, [s[2][::3] for s in seeds], [s[1] for s in seeds], 4.0)
    for (_, _, base), pts in zip(seeds, sparse, strict=True):
        good = np.isfinite(pts[:, 0])
        if good.sum() < 4 or good.mean() < 0.3:
            continue
        fit = fit_line(pts[good], reject_sigma=3.0, min_tol=0.5)
        res = None if fit is None else _to_floor_line(st, fit[0], fit[1], pts[good])
        if res is None:
            continue
        rough = res[0]
        dup = [i for i, f in enumerate(firsts) if same_line(f[0], rough, merge_rho_m, merge_alpha)]
        if dup and firsts[dup[0]][1] >= good.sum():
            continue
        entry = (rough, int(good.sum()), fit[0], fit[1], base)
        if dup:
            firsts[dup[0]] = entry
        else:
            firsts.append(entry)
    # pass 2, every position, profiles centred on the pass-1 lines
    bases = [c + ((base - c) @ d)[:, None] * d for _, _, c, d, base in firsts]
    lines: list[FloorLine] = []
    for (_, _, c, d, _), pts in zip(firsts, _centres(st, bases, [f[3] for f in firsts], 1.5), strict=True):
        line = _finish(st, c, d, pts)
        if line is None:
            continue
        dup = [i for i, o in enumerate(lines) if same_line(o.rho_alpha, line.rho_alpha, merge_rho_m, merge_alpha)]
        if not dup:
            lines.append(line)
        elif line.n_points > lines[dup[0]].n_points:
            lines[dup[0]] = line
    log.debug("%d Hough hypotheses, %d after pass 1, %d lines", len(seeds), len(firsts), len(lines))
    return sorted(lines, key=lambda ln: -ln.n_points)
