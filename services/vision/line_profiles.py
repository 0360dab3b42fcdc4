"""Sub-pixel measurement across floor lines: the profile analysis behind :mod:`services.vision.lines`.

All positions are image pixels (u right, v down, pixel centres at integers);
floor quantities are in Karel's frame K (metres), through
``CameraModel.pixels_to_floor``.
"""

from __future__ import annotations

import math

import numpy as np

from services.vision.subpixel import sample_remap
from shared.geometry import wrap
from shared.models import CameraModel


def predicted_width(camera: CameraModel, pts: np.ndarray, normals: np.ndarray,
                    line_width_m: float) -> np.ndarray:
    """Image width (px, across the image line) of a floor strip ``line_width_m`` wide at each point.

    pts (N, 2) lie on image lines with unit normals ``normals`` (N, 2). A
    one-pixel step along the normal moves the floor point by Δ; only Δ's
    component across the floor line (the back-projected image line) changes
    the distance to it, so the width is line_width_m / |Δ·n_floor|. NaN at or
    above the horizon.
    """
    along2 = 2.0 * normals[:, ::-1] * [1.0, -1.0]
    across2 = 2.0 * normals
    n = len(pts)
    fl = camera.pixels_to_floor(np.concatenate([pts + along2, pts - along2, pts + across2, pts - across2]))
    f_along = fl[:n] - fl[n:2 * n]         # floor vectors of 4 px along and 4 px across the image line
    f_across = fl[2 * n:3 * n] - fl[3 * n:]
    # Δ·n_floor = (f_across / 4)·perp(f_along) / |f_along|
    cross = f_along[:, 0] * f_across[:, 1] - f_along[:, 1] * f_across[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        return 4.0 * line_width_m * np.hypot(f_along[:, 0], f_along[:, 1]) / np.abs(cross)


def profile_centres(image: np.ndarray, base: np.ndarray, normals: np.ndarray, width: np.ndarray,
                    min_contrast: float, max_offset: np.ndarray | float) -> np.ndarray:
    """Offsets (px, along each normal) of the floor-line centre at each base point; NaN if none.

    ``image`` is the grey frame, or the part of it that holds all profiles,
    as float32 (an 8-bit one is converted), base in its pixels. At each
    point a grey profile across the line is sampled every 0.5 px (bilinear,
    :func:`~services.vision.subpixel.sample_remap`).
    The dark bump's centre is the midpoint of its two crossings of the level
    halfway between its darkest value and the floor beside it; for a wide
    line these are its two edges, so the result is the centre line. A sample
    is kept only if it looks like a floor line of the predicted ``width``:

    - at least ``min_contrast`` grey levels darker than the floor,
    - floor of about equal brightness on both sides (rejects the edge of a
      dark object: the rhombus, a box, the body),
    - measured width within [0.6, 1.6]·predicted + 0.5 px for lines at least
      2 px wide, and at most predicted + 2.2 px for thinner ones (blur),
    - centre within ``max_offset`` of the base point.
    """
    n = len(base)
    if n == 0:
        return np.zeros(0)
    half = np.nan_to_num(width, nan=1.0) / 2.0
    reach = float(np.clip(half.max() + 5.0, 5.0, 20.0))
    s = np.arange(-reach, reach + 1e-6, 0.5, dtype=np.float32)
    m, rows = len(s), np.arange(n)
    b32, n32 = base.astype(np.float32), normals.astype(np.float32)
    prof = sample_remap(image, b32[:, 0:1] + s * n32[:, 0:1], b32[:, 1:2] + s * n32[:, 1:2])
    # floor beside the line: the mean over s in [-inner - 3, -inner) and in (inner, inner + 3]
    inner = half + 1.5
    s64 = s.astype(float)
    l0, l1 = np.searchsorted(s64, -inner - 3.0, "left"), np.searchsorted(s64, -inner, "left")
    r0, r1 = np.searchsorted(s64, inner, "right"), np.searchsorted(s64, inner + 3.0, "right")
    cum = np.concatenate([[0.0], np.cumsum(prof, dtype=float)])    # over the rows one after the other
    first = rows * m
    with np.errstate(invalid="ignore", divide="ignore"):
        b_left = (cum[first + l1] - cum[first + l0]) / (l1 - l0)
        b_right = (cum[first + r1] - cum[first + r0]) / (r1 - r0)
    # darkest sample of the core |s| <= inner, and the nearest samples above the level on either side
    core_prof = np.where(np.abs(s) <= inner[:, None], prof, np.inf)
    k = np.argmin(core_prof, axis=1)
    i_min = core_prof[rows, k]
    bg = np.minimum(b_left, b_right)
    depth = bg - i_min
    level = (bg + i_min) / 2.0
    idx = np.arange(m)
    above = prof >= level[:, None]
    left_of, right_of = above & (idx < k[:, None]), above & (idx > k[:, None])
    j_l = m - 1 - np.argmax(left_of[:, ::-1], axis=1)
    j_r = np.argmax(right_of, axis=1)
    ok = left_of[rows, j_l] & right_of[rows, j_r] & (depth >= min_contrast)
    ok &= np.abs(b_left - b_right) <= np.maximum(12.0, 0.3 * depth)
    j_l, j_r = np.clip(j_l, 0, len(s) - 2), np.clip(j_r, 1, len(s) - 1)
    a0, a1 = prof[rows, j_l], prof[rows, j_l + 1]  # falling through the level
    c0, c1 = prof[rows, j_r - 1], prof[rows, j_r]  # rising through the level
    with np.errstate(invalid="ignore", divide="ignore"):
        x_l = s[j_l] + 0.5 * (a0 - level) / (a0 - a1)
        x_r = s[j_r - 1] + 0.5 * (level - c0) / (c1 - c0)
        measured = x_r - x_l
        pred = np.nan_to_num(width, nan=0.0)
        ok &= np.where(pred >= 2.0, (measured >= 0.6 * pred) & (measured <= 1.6 * pred + 0.5),
                       measured <= pred + 2.2)
        centre = 0.5 * (x_l + x_r)
        ok &= np.isfinite(centre) & np.isfinite(width) & (np.abs(centre) <= max_offset)
    return np.where(ok, centre, np.nan)


def line_covariances(camera: CameraModel, a: np.ndarray, b: np.ndarray, rho: np.ndarray, alpha: np.ndarray,
                     sigma_px: np.ndarray, n: np.ndarray, lines_from_points) -> tuple[np.ndarray, np.ndarray]:
    """2×2 covariances of (ρ [m], α [rad]) for k image lines, each fitted to n points spread over a..b.

    a, b: (k, 2) end points; rho, alpha: the lines' (ρ, α); sigma_px, n: the
    residual and point count of each fit. The fitted line's offset and angle
    have standard deviations σ/√n and σ·√(12/n)/L (points uniform over length
    L, residual σ); they are propagated to the floor by finite differences
    of the back-projection (shift by 0.5 px, rotate by 0.5 px at the ends).
    ``lines_from_points(p, q)`` gives (ρ, α, valid) arrays of floor point
    pairs. Returns the (k, 2, 2) covariances and whether each exists (the
    perturbed end points stay on the floor).
    """
    k = len(a)
    ab = b - a
    length = np.hypot(ab[:, 0], ab[:, 1])
    normal = np.column_stack([-ab[:, 1], ab[:, 0]]) / length[:, None]
    sig2 = np.column_stack([sigma_px ** 2 / n, sigma_px ** 2 * (12.0 / n) / length ** 2])
    steps = np.column_stack([np.full(k, 0.5), 0.5 / length])
    # the perturbed end points: a shift by 0.5 px, then a rotation by 0.5/L rad
    fl = camera.pixels_to_floor(np.concatenate([a + 0.5 * normal, a - 0.25 * normal,
                                                b + 0.5 * normal, b + 0.25 * normal]))
    ok = np.all(np.isfinite(fl.reshape(2, 2, k, 2)), axis=(0, 1, 3))
    r2, a2, _ = lines_from_points(fl[:2 * k], fl[2 * k:])
    rho2, alpha2 = np.tile(rho, 2), np.tile(alpha, 2)
    flip = np.abs(wrap(a2 - alpha2)) > math.pi / 2  # flipped through ρ = 0
    r2, a2 = np.where(flip, -r2, r2), np.where(flip, a2 + math.pi, a2)
    jac = np.empty((k, 2, 2))
    jac[:, 0, :] = ((r2 - rho2) / steps.T.ravel()).reshape(2, k).T
    jac[:, 1, :] = (wrap(a2 - alpha2) / steps.T.ravel()).reshape(2, k).T
    return np.einsum("kij,kj,klj->kil", jac, sig2, jac), ok
