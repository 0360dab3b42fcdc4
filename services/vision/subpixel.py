"""Sub-pixel helpers shared by the detectors: bilinear sampling, level crossings, line fits.

Image coordinates are pixels (u right, v down) with pixel centres at integer
values, as in :class:`~shared.models.CameraModel`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def as_gray(image: np.ndarray) -> np.ndarray:
    """A uint8 single-channel view of ``image`` (grey or BGR)."""
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


def sample(gray: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear grey values (float32) at float pixel positions (arrays of one shape).

    Exact bilinear interpolation in numpy, the reference for
    :func:`sample_remap`; positions are clamped to the image.
    """
    h, w = gray.shape
    u = np.clip(np.asarray(u, np.float32), 0, w - 1.001)
    v = np.clip(np.asarray(v, np.float32), 0, h - 1.001)
    u0, v0 = np.floor(u), np.floor(v)
    fu, fv = u - u0, v - v0
    i = (v0 * w + u0).astype(np.intp)      # exact: w·h is far below float32's 2^24
    flat = gray.reshape(-1)
    a, b, c, d = (np.take(flat, i + k).astype(np.float32) for k in (0, 1, w, w + 1))
    return (a + (b - a) * fu) * (1 - fv) + (c + (d - c) * fu) * fv


def sample_remap(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear grey values (float32) at float pixel positions (arrays of one shape), by ``cv2.remap``.

    The same values as :func:`sample` (to float32 rounding with OpenCV 5's
    remap of a float32 image and float32 maps; tests/unit/test_vision_subpixel.py
    checks it), several times faster on many points. An 8-bit ``image`` is
    converted to float32 first (remap would round 8-bit results); positions
    outside the image take the border's values.
    """
    image = image if image.dtype == np.float32 else image.astype(np.float32)
    u, v = np.asarray(u, np.float32), np.asarray(v, np.float32)
    shape = u.shape
    if u.ndim != 2 or max(shape) >= 32767:   # remap takes 2-D maps under 2^15 a side: lay the points out in rows
        n = u.size
        pad = -n % 256
        u, v = (np.concatenate([x.ravel(), np.zeros(pad, np.float32)]).reshape(-1, 256) for x in (u, v))
        out = cv2.remap(image, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return out.ravel()[:n].reshape(shape)
    return cv2.remap(image, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def rising_crossing(profiles: np.ndarray, s: np.ndarray, level: np.ndarray | float) -> np.ndarray:
    """Position along ``s`` where each row of ``profiles`` rises through ``level``.

    profiles: (N, M) values sampled at the M abscissae ``s`` (ascending).
    Of all rising crossings of a row the one nearest s = 0 is returned
    (linear interpolation); NaN for rows without one.
    """
    lev = np.asarray(level, np.float32).reshape(-1, 1)  # one level, or one per row
    a, b = profiles[:, :-1], profiles[:, 1:]
    with np.errstate(invalid="ignore", divide="ignore"):  # b == a: not a rising crossing, masked below
        pos = s[:-1] + (lev - a) / (b - a) * (s[1:] - s[:-1])
    pos = np.where((a < lev) & (b >= lev), pos, np.inf)
    k = np.argmin(np.abs(pos), axis=1)
    out = pos[np.arange(len(pos)), k]
    out[np.isinf(out)] = np.nan
    return out


def fit_lines(points: np.ndarray, labels: np.ndarray, n_sets: int, reject_sigma: float = 3.0,
              min_tol: float = 0.15, min_points: int = 3
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`fit_line` for several point sets at once: set ``labels[i]`` (0 … n_sets−1) holds point i.

    Returns per set the point on the line (n_sets, 2), the unit direction
    (n_sets, 2), the rms residual (n_sets,) and whether the fit exists
    (n_sets,) (at least ``min_points`` finite points, before and after the
    rejection), and the inlier mask over all points (N,). Rows of sets
    without a fit hold meaningless numbers.
    """
    pts = np.asarray(points, float).reshape(-1, 2)
    labels = np.asarray(labels, np.intp)
    finite = np.isfinite(pts).all(axis=1)
    x, y = np.where(finite, pts[:, 0], 0.0), np.where(finite, pts[:, 1], 0.0)
    mask, ok = finite, np.ones(n_sets, bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        for _ in range(2):  # fit, reject, refit; a second rejection only sets the returned mask
            w = mask.astype(float)  # sums over a set's points in the mask
            n = np.bincount(labels, w, n_sets)
            ok &= n >= max(2, min_points)
            cx = np.bincount(labels, w * x, n_sets) / n
            cy = np.bincount(labels, w * y, n_sets) / n
            qx, qy = x - cx[labels], y - cy[labels]
            wqx, wqy = w * qx, w * qy
            sxx = np.bincount(labels, wqx * qx, n_sets)
            syy = np.bincount(labels, wqy * qy, n_sets)
            sxy = np.bincount(labels, wqx * qy, n_sets)
            ang = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # principal axis of each scatter
            dx, dy = np.cos(ang), np.sin(ang)
            res = np.abs(qy * dx[labels] - qx * dy[labels])
            rms = np.sqrt(np.bincount(labels, w * res * res, n_sets) / n)
            mask = finite & (res <= np.maximum(reject_sigma * rms, min_tol)[labels])
    return np.column_stack([cx, cy]), np.column_stack([dx, dy]), rms, ok, mask


def fit_line(points: np.ndarray, reject_sigma: float = 3.0, min_tol: float = 0.15, min_points: int = 3
             ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray] | None:
    """Total-least-squares line through (N, 2) points, with one outlier-rejection pass.

    Points farther than max(reject_sigma·rms, min_tol) from the first fit are
    dropped and the line refitted. Returns (point on line, unit direction,
    rms residual, inlier mask) or None with fewer than ``min_points`` points.
    """
    pts = np.asarray(points, float)
    mask = np.all(np.isfinite(pts), axis=1)
    for _ in range(2):
        if mask.sum() < max(2, min_points):
            return None
        p = pts[mask]
        c = p.mean(axis=0)
        q = p - c
        sxx, syy, sxy = float(q[:, 0] @ q[:, 0]), float(q[:, 1] @ q[:, 1]), float(q[:, 0] @ q[:, 1])
        ang = 0.5 * math.atan2(2.0 * sxy, sxx - syy)  # principal axis of the scatter
        direction = np.array([math.cos(ang), math.sin(ang)])
        normal = np.array([-direction[1], direction[0]])
        with np.errstate(invalid="ignore"):
            res = np.abs((pts - c) @ normal)
        rms = float(np.sqrt(np.mean(res[mask] ** 2)))
        with np.errstate(invalid="ignore"):
            new = np.isfinite(res) & (res <= max(reject_sigma * rms, min_tol))
        if np.array_equal(new, mask):
            break
        mask = new
    return c, direction, rms, mask


def intersect(p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray) -> np.ndarray | None:
    """Intersection of the lines p1 + t·d1 and p2 + s·d2 (None if nearly parallel)."""
    det = d2[0] * d1[1] - d1[0] * d2[1]
    if abs(det) < 1e-9:
        return None
    rx, ry = p2[0] - p1[0], p2[1] - p1[1]
    t = (d2[0] * ry - d2[1] * rx) / det  # Cramer's rule for p1 + t·d1 = p2 + s·d2
    return p1 + t * d1
