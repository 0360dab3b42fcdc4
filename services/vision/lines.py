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
from functools import lru_cache

import cv2
import numpy as np

from services.vision.line_profiles import line_covariances, predicted_width, profile_centres
from services.vision.subpixel import as_gray, fit_lines
from shared.geometry import wrap, wrap_scalar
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
    """(ρ, α) of the line through two floor points of K (one pair of :func:`lines_from_floor_points`)."""
    rho, alpha, _ = lines_from_floor_points(np.reshape(p, (1, 2)), np.reshape(q, (1, 2)))
    return float(rho[0]), float(alpha[0])


def lines_from_floor_points(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`line_from_floor_points` for (N, 2) arrays of point pairs: (ρ, α, valid) arrays.

    ``valid`` is False where a point is not finite (above the horizon) or the
    two coincide; ρ and α are meaningless there.
    """
    dx, dy = q[:, 0] - p[:, 0], q[:, 1] - p[:, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        length = np.hypot(dx, dy)
        valid = length > 1e-6               # NaN (a point above the horizon) compares False
        nx, ny = -dy / length, dx / length
        rho = nx * p[:, 0] + ny * p[:, 1]
        alpha = np.arctan2(ny, nx)
    alpha = wrap(np.where(rho < 0, alpha + math.pi, alpha))
    return np.abs(rho), alpha, valid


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


@lru_cache(maxsize=16)
def _region(camera: CameraModel, max_range_m: float, line_width_m: float) -> tuple[int, int]:
    """(first image row searched, black-hat kernel px): they depend on the camera only, so are cached.

    The region starts below the horizon and at the row of the floor point
    ``max_range_m`` ahead; the black-hat kernel must span the thickest line,
    found at the bottom row.
    """
    h = camera.height_px
    v0 = int(math.ceil(max(camera.horizon_v_max_px + 2.0, _floor_row(camera, max_range_m))))
    thick = predicted_width(camera, np.array([[camera.cu_px, h - 1.0]]), np.array([[0.0, 1.0]]), line_width_m)[0]
    kernel_px = int(np.clip(2.0 * thick + 5.0, 9, 61)) | 1 if np.isfinite(thick) else 25
    return v0, kernel_px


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


def _same_line_matrix(rho: np.ndarray, alpha: np.ndarray, rho_tol: float, alpha_tol: float) -> np.ndarray:
    """(N, N) booleans: :func:`same_line` of lines i and j, for N normalized (ρ, α)."""
    da = np.abs(wrap(alpha[:, None] - alpha[None, :]))
    return (((da <= alpha_tol) & (np.abs(rho[:, None] - rho[None, :]) <= rho_tol))
            | ((np.abs(da - math.pi) <= alpha_tol) & (np.abs(rho[:, None] + rho[None, :]) <= rho_tol)))


def _group(segs: np.ndarray, camera: CameraModel, rho_tol: float, alpha_tol: float
           ) -> tuple[np.ndarray, np.ndarray, int]:
    """Group segments whose floor lines agree: (segments (M, 4), group of each (ascending), group count).

    Longest segments first, each joins the first group whose founding
    segment's floor line it matches; groups are numbered by total segment
    length, longest first.
    """
    floor = camera.pixels_to_floor(segs.reshape(-1, 2)).reshape(-1, 4)
    rho, alpha, valid = lines_from_floor_points(floor[:, :2], floor[:, 2:])
    length = np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])
    same = _same_line_matrix(rho, alpha, rho_tol, alpha_tol).tolist()
    groups: list[tuple[int, list[int]]] = []   # (founding segment, members)
    for i in np.argsort(-length).tolist():
        if not valid[i]:
            continue
        for ref, members in groups:
            if same[ref][i]:
                members.append(i)
                break
        else:
            groups.append((i, [i]))
    members = np.array([i for _, m in groups for i in m], dtype=np.intp)
    lab = np.repeat(np.arange(len(groups)), [len(m) for _, m in groups])
    rank = np.empty(len(groups), np.intp)
    rank[np.argsort(np.bincount(lab, length[members], len(groups)))[::-1]] = np.arange(len(groups))
    lab = rank[lab]
    order = np.argsort(lab, kind="stable")
    return segs[members[order]], lab[order], len(groups)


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


# Several image lines at once are handled as one array of points and the line
# index of each point (``lab``, ascending): the per-line work is batched.

def _starts(lab: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(index of each line's first point, point count of each line) for ascending labels 0 … n−1."""
    return np.searchsorted(lab, np.arange(n)), np.bincount(lab, minlength=n)


def _positions(st: _Setup, c: np.ndarray, d: np.ndarray, t0: np.ndarray, t1: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Points c + t·d, t from t0 to t1 every ``step_px``, of each image line, in the usable floor: (points, lab)."""
    h, w = st.gray.shape
    counts = np.maximum(np.ceil((t1 - t0) / st.step_px), 0).astype(int)   # as np.arange(t0, t1, step_px)
    lab = np.repeat(np.arange(len(c)), counts)
    t = t0[lab] + (np.arange(len(lab)) - (np.cumsum(counts) - counts)[lab]) * st.step_px
    base = c[lab] + t[:, None] * d[lab]
    keep = (base[:, 0] >= 3) & (base[:, 0] <= w - 4) & (base[:, 1] >= st.v0) & (base[:, 1] <= h - 4)
    for u_a, v_a, u_b, v_b in st.exclude:
        keep &= ~((base[:, 0] >= u_a) & (base[:, 0] <= u_b) & (base[:, 1] >= v_a) & (base[:, 1] <= v_b))
    floor = st.camera.pixels_to_floor(base)
    with np.errstate(invalid="ignore"):
        keep &= np.hypot(floor[:, 0] - st.camera.offset_m, floor[:, 1]) <= st.max_range_m
    return base[keep], lab[keep]


def _centres(st: _Setup, base: np.ndarray, dirs: np.ndarray, max_offset: float) -> np.ndarray:
    """Line-centre points (N, 2) near the points ``base`` of image lines with directions ``dirs``; NaN where none."""
    normals = np.column_stack([-dirs[:, 1], dirs[:, 0]])
    width = predicted_width(st.camera, base, normals, st.line_width_m)
    # the rows the profiles reach (at most 20 px from a point), as float32
    top = int(max(0.0, np.floor(base[:, 1].min()) - 21.0)) if len(base) else 0
    crop = st.gray[top:].astype(np.float32)
    off = profile_centres(crop, base - [0.0, top], normals, width, st.min_contrast,
                          max_offset + 0.5 * np.nan_to_num(width))
    return base + off[:, None] * normals


def _floor_lines(st: _Setup, c: np.ndarray, d: np.ndarray, pts: np.ndarray, lab: np.ndarray):
    """Per line k: the image line c[k] + t·d[k] over the extent of its points (finite, lab ascending).

    Returns (ρ, α, image end points a and b, floor length a–b, valid); a line
    without points, or one reaching above the horizon, is not valid.
    """
    n = len(c)
    along = np.sum((pts - c[lab]) * d[lab], axis=1)
    starts, counts = _starts(lab, n)
    t_min, t_max = np.zeros(n), np.zeros(n)
    some = counts > 0
    if some.any():
        t_min[some] = np.minimum.reduceat(along, starts[some])
        t_max[some] = np.maximum.reduceat(along, starts[some])
    a, b = c + t_min[:, None] * d, c + t_max[:, None] * d
    floor = st.camera.pixels_to_floor(np.concatenate([a, b]))
    rho, alpha, valid = lines_from_floor_points(floor[:n], floor[n:])
    return rho, alpha, a, b, np.hypot(*(floor[n:] - floor[:n]).T), valid & some


def _seeds(st: _Setup, segs: np.ndarray, group: np.ndarray, n_groups: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The image line through each group's segment end points and its positions: (c, d, points, lab).

    Lines with fewer than 10 positions in the usable floor are left out.
    """
    ends = segs.reshape(-1, 2)
    lab = np.repeat(group, 2)
    c, d, _, ok, _ = fit_lines(ends, lab, n_groups, reject_sigma=10.0, min_tol=50.0, min_points=2)
    proj = np.sum((ends - c[lab]) * d[lab], axis=1)
    starts, _ = _starts(lab, n_groups)
    t0, t1 = np.minimum.reduceat(proj, starts) - 10.0, np.maximum.reduceat(proj, starts) + 10.0
    ok = np.flatnonzero(ok)
    base, lab = _positions(st, c[ok], d[ok], t0[ok], t1[ok])
    counts = np.bincount(lab, minlength=len(ok))
    big = counts >= 10
    relabel = np.cumsum(big) - 1
    keep = big[lab]
    return c[ok][big], d[ok][big], base[keep], relabel[lab[keep]]


def _first_pass(st: _Setup, c: np.ndarray, d: np.ndarray, base: np.ndarray, lab: np.ndarray,
                merge_rho: float, merge_alpha: float) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """Pass 1: profiles at every third position of all hypotheses at once, a first sub-pixel fit each.

    Hypotheses with too few line-like samples are dropped; of those giving the
    same floor line the best supported is kept. Returns (c, d, hypothesis
    index) of the fitted image lines.
    """
    n = len(c)
    starts, _ = _starts(lab, n)
    probe = (np.arange(len(lab)) - starts[lab]) % 3 == 0
    pts, plab = _centres(st, base[probe], d[lab[probe]], 4.0), lab[probe]
    good = np.isfinite(pts[:, 0])
    n_probe = np.bincount(plab, minlength=n)
    n_good = np.bincount(plab, good, n).astype(int)
    with np.errstate(invalid="ignore", divide="ignore"):
        enough = (n_good >= 4) & (n_good / n_probe >= 0.3)
    pts, plab = pts[good], plab[good]
    c1, d1, _, ok, _ = fit_lines(pts, plab, n, reject_sigma=3.0, min_tol=0.5)
    rho, alpha, _, _, _, valid = _floor_lines(st, c1, d1, pts, plab)
    firsts: list[tuple[tuple[float, float], int, int]] = []    # (rough (ρ, α), support, hypothesis)
    for k in np.flatnonzero(enough & ok & valid).tolist():
        rough, support = (float(rho[k]), float(alpha[k])), int(n_good[k])
        dup = [i for i, f in enumerate(firsts) if same_line(f[0], rough, merge_rho, merge_alpha)]
        if dup and firsts[dup[0]][1] >= support:
            continue
        if dup:
            firsts[dup[0]] = (rough, support, k)
        else:
            firsts.append((rough, support, k))
    return [(c1[k], d1[k], k) for _, _, k in firsts]


def _finish(st: _Setup, c: np.ndarray, d: np.ndarray, pts: np.ndarray, lab: np.ndarray) -> list[FloorLine | None]:
    """Final fit of each line's centre points (NaN rows where none), with the quality gates (None where one fails)."""
    n = len(c)
    out: list[FloorLine | None] = [None] * n
    c, d, rms, ok, inlier = fit_lines(pts, lab, n, reject_sigma=3.0, min_tol=0.3)
    n_in = np.bincount(lab, inlier, n).astype(int)
    ok &= (n_in >= 10) & (rms <= st.max_rms_px)
    # the floor line over the extent of the inliers
    use = inlier & ok[lab]
    rho, alpha, a, b, floor_len, valid = _floor_lines(st, c, d, pts[use], lab[use])
    keep = np.flatnonzero(ok & valid & (floor_len >= 0.2) & (np.hypot(*(b - a).T) >= 30))
    cov, ok = line_covariances(st.camera, a[keep], b[keep], rho[keep], alpha[keep],
                               np.maximum(rms[keep], st.sigma_floor_px), n_in[keep], lines_from_floor_points)
    ok &= (cov[:, 0, 0] <= st.max_sigma_rho_m ** 2) & (cov[:, 1, 1] <= st.max_sigma_alpha_rad ** 2)
    for k, cov_k in zip(keep[ok].tolist(), cov[ok], strict=True):
        out[k] = FloorLine(rho_m=float(rho[k]), alpha_rad=float(alpha[k]),
                           segment_px=(float(a[k, 0]), float(a[k, 1]), float(b[k, 0]), float(b[k, 1])),
                           n_points=int(n_in[k]), rms_px=float(rms[k]), cov=tuple(map(tuple, cov_k.tolist())))
    return out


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
    v0, kernel_px = _region(camera, float(max_range_m), float(line_width_m))
    if v0 >= h - 10:
        return []
    exclude = tuple(tuple(float(x) for x in box) for box in exclude)
    st = _Setup(gray, camera, v0, exclude, line_width_m, min_contrast, step_px, max_rms_px, max_range_m,
                sigma_floor_px, max_sigma_rho_m, math.radians(max_sigma_alpha_deg))
    merge_alpha = math.radians(merge_alpha_deg)

    segs, group, n_groups = _group(_segments(gray, v0, exclude, kernel_px, min_contrast), camera, merge_rho_m,
                                   merge_alpha)
    if not n_groups:
        return []
    c, d, base, lab = _seeds(st, segs, group, n_groups)
    firsts = _first_pass(st, c, d, base, lab, merge_rho_m, merge_alpha)
    if not firsts:
        return []
    # pass 2, every position of the kept hypotheses, profiles centred on the pass-1 lines
    c1, d1 = np.array([f[0] for f in firsts]), np.array([f[1] for f in firsts])
    rank = np.full(len(c), -1)
    rank[[f[2] for f in firsts]] = np.arange(len(firsts))
    rows = np.flatnonzero(rank[lab] >= 0)
    rows = rows[np.argsort(rank[lab[rows]], kind="stable")]
    lab2 = rank[lab[rows]]
    base2 = c1[lab2] + np.sum((base[rows] - c1[lab2]) * d1[lab2], axis=1)[:, None] * d1[lab2]
    lines: list[FloorLine] = []
    for line in _finish(st, c1, d1, _centres(st, base2, d1[lab2], 1.5), lab2):
        if line is None:
            continue
        dup = [i for i, o in enumerate(lines) if same_line(o.rho_alpha, line.rho_alpha, merge_rho_m, merge_alpha)]
        if not dup:
            lines.append(line)
        elif line.n_points > lines[dup[0]].n_points:
            lines[dup[0]] = line
    log.debug("%d Hough hypotheses, %d after pass 1, %d lines", len(c), len(firsts), len(lines))
    return sorted(lines, key=lambda ln: -ln.n_points)
