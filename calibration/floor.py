"""The camera's mount on Karel from frames of the floor grid taken at known poses.

Unknowns: ``height_m``, ``pitch_deg``, ``roll_deg``, ``yaw_deg`` and
``lateral_m`` of ``[model.camera]``; the forward offset ``offset_m``, the
intrinsics and the lens distortion are taken as known (calibrate the lens
first). The mount follows the convention of the world's camera
(:mod:`services.world.lens`): yaw about Karel's z (left positive), then pitch
down about the camera's x, then roll about the optical axis::

    R_ck = Rz(roll) · Rx(pitch) · R0 · Rz_K(yaw)ᵀ,   t_K = (offset_m, lateral_m, height_m)

Method. With the current estimate, every tape of the grid (``[model.floor]``:
lines x = k·spacing and y = k·spacing, width ``line_width_m``) in view is
sampled every few pixels; at each sample a short profile across the tape is
read from the image (the profile is laid out on the floor and projected
through the lens, so it follows the distorted image) and the dark run's two
50 % crossings give the tape's centre in the image. The centres are
undistorted and their distances to the projected centre lines are minimized
over the five unknowns (Levenberg–Marquardt with Huber weights, numeric
Jacobian, numpy only); then the tapes are searched again around the new
prediction with a narrower window, until the estimate settles.

Needs an initial guess within a few degrees and centimetres (the deploy file's
values, or a tape-measure estimate). Raises :class:`calibration.CalibrationError`
when too few tapes are seen or the fit diverges.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from calibration import CalibrationError, toml_snippet

PARAMS = ("height_m", "pitch_deg", "roll_deg", "yaw_deg", "lateral_m")
_R0 = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
_STEP = np.array([1e-4, 1e-3, 1e-3, 1e-3, 1e-4])        # numeric-Jacobian steps (m, deg)
MAX_RMS_PX = 1.0
MIN_LINES = 3


@dataclass(frozen=True)
class Lens:
    """Pinhole + OpenCV distortion (k1, k2, p1, p2, k3), single focal length."""
    width_px: int
    height_px: int
    f: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def of(cls, camera: Any) -> Lens:
        g = lambda n: float(getattr(camera, n, 0.0) or 0.0)  # noqa: E731
        return cls(int(camera.width_px), int(camera.height_px), g("focal_px"), g("cu_px"), g("cv_px"),
                   (g("k1"), g("k2"), g("p1"), g("p2"), g("k3")))

    def distort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k1, k2, p1, p2, k3 = self.dist
        r2 = x * x + y * y
        rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        return (x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)

    def to_pixels(self, pc: np.ndarray) -> np.ndarray:
        """(…,3) camera points → (…,2) distorted pixels."""
        x, y = self.distort(pc[..., 0] / pc[..., 2], pc[..., 1] / pc[..., 2])
        return np.stack([self.cx + self.f * x, self.cy + self.f * y], axis=-1)

    def normalized(self, uv: np.ndarray, iterations: int = 30) -> np.ndarray:
        """(N,2) distorted pixels → (N,2) ideal normalized coordinates (fixed-point inversion)."""
        xd, yd = (uv[:, 0] - self.cx) / self.f, (uv[:, 1] - self.cy) / self.f
        k1, k2, p1, p2, k3 = self.dist
        x, y = xd.copy(), yd.copy()
        if any(self.dist):
            for _ in range(iterations):
                r2 = x * x + y * y
                rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
                x = (xd - 2 * p1 * x * y - p2 * (r2 + 2 * x * x)) / rad
                y = (yd - p1 * (r2 + 2 * y * y) - 2 * p2 * x * y) / rad
        return np.column_stack([x, y])


def mount_rotation(pitch_deg: float, roll_deg: float, yaw_deg: float) -> np.ndarray:
    p, r, y = (math.radians(a) for a in (pitch_deg, roll_deg, yaw_deg))
    rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(p), -math.sin(p)], [0.0, math.sin(p), math.cos(p)]])
    rz = np.array([[math.cos(r), -math.sin(r), 0.0], [math.sin(r), math.cos(r), 0.0], [0.0, 0.0, 1.0]])
    rzk = np.array([[math.cos(y), -math.sin(y), 0.0], [math.sin(y), math.cos(y), 0.0], [0.0, 0.0, 1.0]])
    return rz @ rx @ _R0 @ rzk.T


def world_to_camera(params: np.ndarray, forward_m: float, pose: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with p_C = R p_W + t for mount ``params`` (PARAMS order) and Karel at ``pose`` (x, y, θ rad)."""
    h, pitch, roll, yaw, lat = params
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    r_kw = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    r_ck = mount_rotation(pitch, roll, yaw)
    return r_ck @ r_kw, r_ck @ (-r_kw @ np.array([x, y, 0.0]) - np.array([forward_m, lat, h]))


@dataclass
class Observations:
    """Tape centres seen in the frames: ideal normalized points and the world line each belongs to."""
    xy: np.ndarray          # (N,2) normalized, undistorted
    frame: np.ndarray       # (N,) index of the frame (pose)
    line: np.ndarray        # (N,2) world line (beta, c): n·p = c, n = (cos beta, sin beta)

    def __len__(self) -> int:
        return len(self.xy)

    def line_count(self) -> tuple[int, int, int]:
        """(distinct tapes over all frames, of them along x = const, along y = const)."""
        keys = {(int(f), round(b, 3), round(c, 4)) for f, (b, c) in zip(self.frame, self.line)}
        return len(keys), sum(1 for k in keys if abs(k[1]) < 0.1), sum(1 for k in keys if abs(k[1]) >= 0.1)


def residuals_px(params: np.ndarray, obs: Observations, poses: Sequence[Sequence[float]], forward_m: float,
                 f: float) -> np.ndarray:
    """Signed distances (px, ideal image) of the observed centres from their projected world lines."""
    out = np.empty(len(obs))
    for i, pose in enumerate(poses):
        m = obs.frame == i
        if not np.any(m):
            continue
        R, t = world_to_camera(params, forward_m, pose)
        beta, c = obs.line[m, 0], obs.line[m, 1]
        n = np.column_stack([np.cos(beta), np.sin(beta), np.zeros_like(beta)])
        d = np.column_stack([-np.sin(beta), np.cos(beta), np.zeros_like(beta)])
        p0 = n * c[:, None]
        q1 = p0 @ R.T + t
        q2 = (p0 + d) @ R.T + t
        ln = np.cross(q1, q2)                             # image line (a, b, c): a x + b y + c = 0
        xy = obs.xy[m]
        out[m] = f * (ln[:, 0] * xy[:, 0] + ln[:, 1] * xy[:, 1] + ln[:, 2]) / np.hypot(ln[:, 0], ln[:, 1])
    return out


def _grid_tapes(grid) -> list[tuple[float, float, float, float]]:
    """(beta, c, s_min, s_max): tape centre lines n·p = c and their extent along d = (−sin β, cos β)."""
    out = []
    for beta, c in grid.lines():
        if abs(beta) < 0.1:   # x = c, running along +y (d = (0, 1))
            out.append((beta, c, grid.y_min_m, grid.y_max_m))
        else:                 # y = c, d = (−1, 0): s runs along −x
            out.append((beta, c, -grid.x_max_m, -grid.x_min_m))
    return out


def detect_centres(gray: np.ndarray, lens: Lens, params: np.ndarray, forward_m: float, pose: Sequence[float],
                   grid, search_px: float, *, far_m: float = 2.5, step_px: float = 4.0, min_width_px: float = 2.5,
                   min_contrast: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Tape centres (distorted pixels, (N,2)) near their predicted places, with their world lines (N,2)."""
    R, t = world_to_camera(params, forward_m, pose)
    w = grid.line_width_m
    h_img, w_img = gray.shape
    uv_all, lines_all = [], []
    img = gray.astype(np.float32)
    for beta, c, s0, s1 in _grid_tapes(grid):
        n = np.array([math.cos(beta), math.sin(beta), 0.0])
        d = np.array([-math.sin(beta), math.cos(beta), 0.0])
        s = np.arange(s0, s1 + 1e-9, 0.005)
        # skip the crossings with the perpendicular tapes (and a margin for the profiles' slant)
        perp = np.arange(math.ceil(s0 / grid.spacing_m - 1e-9), math.floor(s1 / grid.spacing_m + 1e-9) + 1) \
            * grid.spacing_m
        if len(perp):
            s = s[np.min(np.abs(s[:, None] - perp[None, :]), axis=1) > w / 2 + 0.06]
        centre = n * c + s[:, None] * d
        pc = centre @ R.T + t
        pe1 = (centre - n * w / 2) @ R.T + t
        pe2 = (centre + n * w / 2) @ R.T + t
        ok = (pc[:, 2] > 0.1) & (pc[:, 2] < far_m) & (pe1[:, 2] > 0.1) & (pe2[:, 2] > 0.1)
        if not np.any(ok):
            continue
        s, centre, pc = s[ok], centre[ok], pc[ok]
        uv_c = lens.to_pixels(pc)
        width = np.linalg.norm(lens.to_pixels(pe2[ok]) - lens.to_pixels(pe1[ok]), axis=1)
        ok = (width >= min_width_px) & (uv_c[:, 0] > search_px + 2) & (uv_c[:, 0] < w_img - search_px - 3) \
            & (uv_c[:, 1] > search_px + 2) & (uv_c[:, 1] < h_img - search_px - 3)
        if not np.any(ok):
            continue
        s, centre, uv_c, width = s[ok], centre[ok], uv_c[ok], width[ok]
        # thin the samples to about one per step_px along the tape's image
        keep = [0]
        for i in range(1, len(uv_c)):
            if np.linalg.norm(uv_c[i] - uv_c[keep[-1]]) >= step_px:
                keep.append(i)
        centre, uv_c, width = centre[keep], uv_c[keep], width[keep]
        # profiles across the tape, laid on the floor: ±(w/2 + margin), margin ≈ search_px in the image
        m_per_px = w / width
        half = np.minimum(w / 2 + search_px * m_per_px, 0.4 * grid.spacing_m)
        k = 121
        a = np.linspace(-1.0, 1.0, k)[None, :] * half[:, None]                 # (M,k) across-tape offsets (m)
        pts = centre[:, None, :] + a[..., None] * n[None, None, :]
        uv = lens.to_pixels(pts @ R.T + t)                                       # (M,k,2)
        prof = cv2.remap(img, uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)
        for j in range(len(centre)):
            hit = _dark_run(prof[j], min_contrast)
            if hit is None:
                continue
            lo, hi = hit
            p_lo, p_hi = _interp(uv[j], lo), _interp(uv[j], hi)
            run_px = float(np.linalg.norm(p_hi - p_lo))
            if not (0.5 * width[j] < run_px < 1.6 * width[j] + 1.0):
                continue
            uv_all.append(0.5 * (p_lo + p_hi))
            lines_all.append((beta, c))
    if not uv_all:
        return np.empty((0, 2)), np.empty((0, 2))
    return np.array(uv_all), np.array(lines_all, float)


def _interp(path: np.ndarray, x: float) -> np.ndarray:
    i = int(min(max(math.floor(x), 0), len(path) - 2))
    return path[i] + (x - i) * (path[i + 1] - path[i])


def _dark_run(p: np.ndarray, min_contrast: float) -> tuple[float, float] | None:
    """Fractional indices of the two 50 % crossings around the profile's darkest run, or None."""
    k = len(p)
    i0 = int(np.argmin(p))
    bright = float(np.percentile(p, 85))
    dark = float(p[max(i0 - 1, 0):i0 + 2].mean())
    if bright - dark < min_contrast or i0 < 2 or i0 > k - 3:
        return None
    level = 0.5 * (bright + dark)
    lo = i0
    while lo > 0 and p[lo] < level:
        lo -= 1
    hi = i0
    while hi < k - 1 and p[hi] < level:
        hi += 1
    if p[lo] < level or p[hi] < level:        # the run reaches the profile's end: not a whole tape
        return None
    # the far sides must be floor, not another dark thing
    if min(p[:max(lo - 2, 1)].max(), p[min(hi + 2, k - 1):].max()) < level:
        return None
    x_lo = lo + (p[lo] - level) / (p[lo] - p[lo + 1])
    x_hi = hi - (p[hi] - level) / (p[hi] - p[hi - 1])
    return x_lo, x_hi


@dataclass
class FloorResult:
    params: np.ndarray                      # PARAMS order
    std: np.ndarray                         # 1-sigma, PARAMS order
    rms_px: float
    n_points: int
    n_lines: int
    per_frame_px: list[float]
    names: list[str]
    rounds: int
    initial: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def values(self) -> dict:
        return dict(zip(PARAMS, (float(v) for v in self.params)))

    def snippet(self, forward_m: float | None = None) -> str:
        v = self.values()
        out = {"height_m": v["height_m"], "pitch_deg": v["pitch_deg"], "roll_deg": v["roll_deg"],
               "yaw_deg": v["yaw_deg"], "lateral_m": v["lateral_m"]}
        if forward_m is not None:
            out = {"offset_m": forward_m, **out}
        return toml_snippet(out, f"tandem calibrate floor: {self.n_lines} tapes, {self.n_points} points, "
                                 f"RMS {self.rms_px:.3f} px (intrinsics and distortion unchanged)")

    def report(self) -> str:
        units = {"height_m": (1000, "mm"), "lateral_m": (1000, "mm")}
        out = []
        for name, v0, v, s in zip(PARAMS, self.initial, self.params, self.std):
            scale, unit = units.get(name, (1, "deg"))
            out.append(f"{name:10s} = {v:+.5f}   (std {s * scale:.3f} {unit}; initial {v0:+.5f})")
        out.append(f"residual: {self.rms_px:.3f} px RMS over {self.n_points} tape points on {self.n_lines} tapes "
                   f"({self.rounds} rounds)")
        out += [f"  {n}: {e:.3f} px" for n, e in zip(self.names, self.per_frame_px)]
        return "\n".join(out)


def _lm(params: np.ndarray, obs: Observations, poses, forward_m: float, f: float, iterations: int = 30
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Levenberg–Marquardt with Huber weights; returns (params, weights, J) at the end."""
    lam = 1e-3
    x = params.astype(float).copy()

    def cost(r, wts):
        return float(np.sum(wts * r * r))

    def huber(r):
        s = max(1.4826 * np.median(np.abs(r)), 0.05)
        k = 2.0 * s
        a = np.abs(r)
        return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))

    r = residuals_px(x, obs, poses, forward_m, f)
    wts = huber(r)
    J = None
    for _ in range(iterations):
        J = np.empty((len(r), 5))
        for j in range(5):
            dx = np.zeros(5)
            dx[j] = _STEP[j]
            J[:, j] = (residuals_px(x + dx, obs, poses, forward_m, f)
                       - residuals_px(x - dx, obs, poses, forward_m, f)) / (2 * _STEP[j])
        A = J.T @ (wts[:, None] * J)
        g = J.T @ (wts * r)
        c0 = cost(r, wts)
        improved = False
        for _ in range(10):
            delta = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            r_new = residuals_px(x + delta, obs, poses, forward_m, f)
            if np.all(np.isfinite(r_new)) and cost(r_new, wts) < c0:
                x, r = x + delta, r_new
                lam = max(lam / 3, 1e-7)
                improved = True
                break
            lam *= 10
        wts = huber(r)
        if not improved or np.all(np.abs(delta) < _STEP * 1e-2):
            break
    return x, wts, J


def calibrate_floor(images: Sequence[np.ndarray], poses: Sequence[Sequence[float]], camera: Any, grid, *,
                    names: Sequence[str] | None = None, search_px: Sequence[float] = (14.0, 6.0, 4.0, 4.0),
                    max_rms_px: float = MAX_RMS_PX, far_m: float = 2.5) -> FloorResult:
    """Estimate (height, pitch, roll, yaw, lateral) from grey ``images`` taken at Karel ``poses`` (x, y, θ rad).

    ``camera``: the assumed [model.camera] (intrinsics, distortion, forward offset and the initial guess
    of the mount); ``grid``: the [model.floor] FloorGrid.
    """
    if len(images) == 0:
        raise CalibrationError("no floor frames given")
    if len(poses) != len(images):
        raise CalibrationError(f"{len(images)} frames but {len(poses)} poses (give one pose, or one per frame)")
    names = list(names) if names is not None else [f"frame {i}" for i in range(len(images))]
    lens = Lens.of(camera)
    if lens.f <= 0:
        raise CalibrationError("[model.camera] focal_px must be positive")
    forward = float(getattr(camera, "offset_m", 0.0))
    x0 = np.array([float(getattr(camera, n, 0.0) or 0.0) for n in PARAMS])
    grays = []
    for name, im in zip(names, images):
        im = np.asarray(im)
        if im.ndim == 3:
            im = cv2.cvtColor(im, cv2.COLOR_BGR2GRAY)
        if im.shape != (lens.height_px, lens.width_px):
            raise CalibrationError(f"{name}: frame is {im.shape[1]}x{im.shape[0]}, [model.camera] says "
                                   f"{lens.width_px}x{lens.height_px}")
        grays.append(im)
    x = x0.copy()
    rounds = 0
    for rounds, search in enumerate(search_px, start=1):
        uv, fr, ln = [], [], []
        for i, (g, pose) in enumerate(zip(grays, poses)):
            u, l_ = detect_centres(g, lens, x, forward, pose, grid, search, far_m=far_m)
            uv.append(u)
            ln.append(l_)
            fr.append(np.full(len(u), i))
        uv_a = np.concatenate(uv)
        obs = Observations(lens.normalized(uv_a) if len(uv_a) else np.empty((0, 2)), np.concatenate(fr),
                           np.concatenate(ln))
        n_lines, n_x, n_y = obs.line_count()
        if n_lines < MIN_LINES or n_x == 0 or n_y == 0 or len(obs) < 20:
            raise CalibrationError(
                f"too few floor tapes found ({n_lines} tapes: {n_x} along x, {n_y} along y, {len(obs)} points; "
                f"need >= {MIN_LINES} with both directions): check the pose, the [model.floor] grid and that "
                "the initial [model.camera] mount is within a few degrees and centimetres")
        x_new, wts, J = _lm(x, obs, poses, forward, lens.f)
        if not np.all(np.isfinite(x_new)) or x_new[0] <= 0 or np.any(np.abs(x_new[1:4]) > 60):
            raise CalibrationError(f"the floor fit diverged (estimate {np.round(x_new, 4).tolist()})")
        moved = np.abs(x_new - x)
        x = x_new
        if rounds >= 2 and np.all(moved < np.array([2e-4, 0.01, 0.01, 0.01, 2e-4])):
            break
    r = residuals_px(x, obs, poses, forward, lens.f)
    inl = np.abs(r) < max(3.0 * 1.4826 * np.median(np.abs(r)), 0.3)
    rms = float(np.sqrt(np.mean(r[inl] ** 2)))
    dof = max(int(inl.sum()) - 5, 1)
    sigma2 = float(np.sum(r[inl] ** 2)) / dof
    try:
        cov = np.linalg.inv(J[inl].T @ J[inl]) * sigma2
        std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        std = np.full(5, np.inf)
    per_frame = [float(np.sqrt(np.mean(r[inl & (obs.frame == i)] ** 2))) if np.any(inl & (obs.frame == i))
                 else float("nan") for i in range(len(grays))]
    if rms > max_rms_px or inl.mean() < 0.5:
        raise CalibrationError(f"the floor fit did not converge to the tapes: residual {rms:.2f} px RMS "
                               f"({100 * inl.mean():.0f} % inliers); check the pose, the grid and the lens")
    if not np.all(np.isfinite(std)) or std[0] > 0.005 or np.any(std[1:4] > 0.5) or std[4] > 0.01:
        raise CalibrationError("the mount is poorly determined by these frames (std "
                               f"{np.round(std, 4).tolist()}); take frames with more tapes in view, in "
                               "both directions, or from several poses")
    return FloorResult(params=x, std=std, rms_px=rms, n_points=int(inl.sum()), n_lines=obs.line_count()[0],
                       per_frame_px=per_frame, names=names, rounds=rounds, initial=x0)
