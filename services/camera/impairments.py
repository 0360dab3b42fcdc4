"""What a cheap webcam and a real floor add to the ideal picture: pure, seeded functions.

Every function here is a pure function of its arguments (randomness comes
from an explicit seed), so a run is reproducible and each effect can be
tested alone. The magnitudes come from :class:`services.world.truth.CameraTruth`
(sources: ``docs/realism.md``); :mod:`services.camera.exposure` puts them
together into a frame. Modelled:

* **Exposure and rolling shutter** (:func:`exposure_instants`,
  :func:`row_weights`; summed in :func:`services.camera.exposure._blend`): row r of an H-row sensor is
  exposed over [t0 + r/H·readout, t0 + r/H·readout + exposure] (seconds).
  The scene is rendered at a few instants spanning that whole interval and
  each row integrates the piecewise-linear interpolation between them over
  its own exposure window: motion blur and the rolling-shutter skew together.
* **Auto-gain** (:func:`gain_at`): a slowly varying multiplicative gain
  1 + g(t), g a stationary Gaussian-like process of std ``std_frac`` and
  exponential correlation time ``period_s`` (a sum of random cosines whose
  frequencies follow that correlation's Cauchy spectrum): a pure function of
  time, the same in every process of a run.
* **Vignetting** (:func:`vignetting_map`): brightness × (1 − frac·(ρ/ρ_c)²),
  ρ the distance from the image centre, ρ_c that of the corner pixels: the
  corners lose exactly ``frac``.
* **Tape lines** (:func:`tape_strips`): each floor line is ``line_width_m`` +
  N(0, ``width_std_m``) wide (one draw per line and run), and a fraction
  ``wear_frac`` of its length (pieces of 0.2–1.0 m) is faded 30–80 % toward
  the floor's shade.
* **Floor texture** (:class:`FloorMap`): a low-frequency additive grey
  pattern fixed to the floor (correlation length ``TEXTURE_CORR_M``), std
  ``std_grey`` grey levels, drawn once per run.
* **Soft shadows** (:func:`shadow_gain`): diffuse overhead light; each robot
  darkens the floor by up to ``strength_frac`` inside an ellipse a little
  larger than its footprint (``SHADOW_MARGIN_M``) with a soft edge
  (``SHADOW_SOFT_M``, the std of the penumbra), in the world frame.

Units: metres, seconds, grey levels (0–255), fractions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from services.camera.scene import SHADES
from shared.models import FloorGrid

TEXTURE_CORR_M = 0.15        # correlation length of the floor texture (m)
FLOOR_MAP_RES_M = 0.02       # texel size of the floor maps (m)
FLOOR_MAP_MARGIN_M = 1.0     # the floor maps extend this far beyond the grid (m)
SHADOW_MARGIN_M = 0.03       # a shadow's ellipse reaches this far beyond the footprint (m)
SHADOW_SOFT_M = 0.04         # std of the shadow's penumbra (m)
WEAR_PIECE_M = (0.2, 1.0)    # length range of the tape pieces that wear independently (m)
WEAR_FADE = (0.3, 0.8)       # a worn piece's shade moves this fraction toward the floor's
GAIN_COMPONENTS = 24         # cosines in the auto-gain process


# --- exposure and rolling shutter ------------------------------------------------------------------
def exposure_instants(t0_s: float, exposure_s: float, readout_s: float, n: int, height_px: int) -> np.ndarray:
    """The n render instants (s) spanning the frame's exposure, first row's start to last row's end.

    A global shutter with zero exposure (both 0) needs one instant, t0.
    """
    span = readout_s * (height_px - 1) / height_px + exposure_s
    if span <= 0 or n <= 1:
        return np.array([t0_s + span / 2])
    return t0_s + np.linspace(0.0, span, n)


def row_weights(instants_s: np.ndarray, t0_s: float, exposure_s: float, readout_s: float,
                height_px: int, samples_per_row: int = 32) -> np.ndarray:
    """(N, H) weights: row r's exposure-averaged share of each render instant.

    The image between two instants is their linear interpolation (hat
    functions over the instants); each row averages them over its window
    [t0 + r/H·readout, + exposure]. Rows sum to 1.
    """
    t = np.asarray(instants_s, float)
    n = len(t)
    if n == 1:
        return np.ones((1, height_px), np.float32)
    start = t0_s + np.arange(height_px) / height_px * readout_s
    offsets = (np.arange(samples_per_row) + 0.5) / samples_per_row * exposure_s if exposure_s > 0 else np.zeros(1)
    ts = start[:, None] + offsets[None, :]                          # (H, S) instants of each row
    ts = np.clip(ts, t[0], t[-1])
    w = np.stack([np.interp(ts, t, np.eye(n)[k]) for k in range(n)])  # hat function k at every instant
    w = w.mean(axis=2)
    return (w / w.sum(axis=0, keepdims=True)).astype(np.float32)


# --- auto-gain and vignetting ----------------------------------------------------------------------
@lru_cache(maxsize=16)
def _gain_components(seed: int, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng([seed, 0x6A1])
    u = rng.uniform(0.0, 1.0, GAIN_COMPONENTS)
    omega = np.tan(math.pi * (u - 0.5)) / period_s                  # Cauchy: E cos(ωτ) = exp(−|τ|/period)
    omega = np.clip(omega, -10.0 / period_s, 10.0 / period_s)       # no flicker faster than period/10
    phase = rng.uniform(0.0, 2 * math.pi, GAIN_COMPONENTS)
    return omega, phase


def gain_at(t_s: float, std_frac: float, period_s: float, seed: int) -> float:
    """The auto-gain at time ``t_s`` (s): 1 + g(t), std(g) = ``std_frac``, correlation time ``period_s``."""
    if std_frac <= 0:
        return 1.0
    omega, phase = _gain_components(int(seed), float(period_s))
    g = std_frac * math.sqrt(2.0 / GAIN_COMPONENTS) * float(np.sum(np.cos(omega * t_s + phase)))
    return max(0.05, 1.0 + g)


@lru_cache(maxsize=8)
def vignetting_map(width_px: int, height_px: int, frac: float) -> np.ndarray:
    """(H, W) float32 brightness factor 1 − frac·(ρ/ρ_corner)²; the corner pixels get exactly 1 − frac."""
    cu, cv = (width_px - 1) / 2.0, (height_px - 1) / 2.0
    u, v = np.meshgrid(np.arange(width_px) - cu, np.arange(height_px) - cv)
    m = 1.0 - frac * (u * u + v * v) / (cu * cu + cv * cv)
    m.setflags(write=False)
    return m.astype(np.float32)


# --- the floor: tape and texture -------------------------------------------------------------------
@dataclass(frozen=True)
class TapeStrips:
    """Floor polygons to draw in order: (K, 4, 3) world corners (m), (K,) shades (grey levels)."""
    polys: np.ndarray
    shades: np.ndarray

    def visible(self, r: np.ndarray, t: np.ndarray, planes: Sequence[Sequence[float]]) -> list[tuple[np.ndarray, int]]:
        """The strips not entirely outside one of the clip ``planes`` (camera frame, p_C = r p_W + t).

        A vectorized pre-cull, so that only the few strips in view reach the
        per-polygon clipping; drawing order is kept.
        """
        pc = self.polys @ np.asarray(r).T + np.asarray(t)               # (K, 4, 3)
        keep = np.ones(len(pc), bool)
        for a, b, c, d in planes:
            keep &= (pc @ np.array([a, b, c]) + d).max(axis=1) >= 0.0
        return [(self.polys[i], int(self.shades[i])) for i in np.flatnonzero(keep)]


def _rect(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])


def tape_strips(grid: FloorGrid, line_shade: int, floor_shade: int, width_std_m: float = 0.0,
                wear_frac: float = 0.0, seed: int = 0) -> TapeStrips:
    """Each grid line as a strip of its own width, then its worn pieces over it (faded shades).

    With ``width_std_m`` = ``wear_frac`` = 0 these are exactly the strips of
    :func:`services.camera.scene.floor_strips`.
    """
    rng = np.random.default_rng([seed, 0x7A9E])
    polys, shades = [], []
    worn = []
    for beta, c in grid.lines():
        w = grid.line_width_m
        if width_std_m > 0:
            w = max(0.3 * grid.line_width_m, w + float(rng.normal(0.0, width_std_m)))
        hw = w / 2.0
        along_x = abs(beta) >= 1e-9                  # y = c, spanning x
        lo, hi = (grid.x_min_m, grid.x_max_m) if along_x else (grid.y_min_m, grid.y_max_m)
        lo, hi = lo - hw, hi + hw
        polys.append(_rect(lo, hi, c - hw, c + hw) if along_x else _rect(c - hw, c + hw, lo, hi))
        shades.append(line_shade)
        if wear_frac <= 0:
            continue
        a = lo
        while a < hi:
            b = min(hi, a + float(rng.uniform(*WEAR_PIECE_M)))
            if rng.random() < wear_frac:
                fade = float(rng.uniform(*WEAR_FADE))
                shade = int(round(line_shade + fade * (floor_shade - line_shade)))
                worn.append((_rect(a, b, c - hw, c + hw) if along_x else _rect(c - hw, c + hw, a, b), shade))
            a = b
    for p, s in worn:                                # worn pieces are drawn over the whole strips
        polys.append(p)
        shades.append(s)
    return TapeStrips(np.array(polys, float).reshape(-1, 4, 3), np.array(shades, int))


@dataclass(frozen=True)
class FloorMap:
    """A world-frame raster over the floor: texel (i, j) is at (x0 + j·res, y0 + i·res)."""
    x0: float
    y0: float
    res: float
    texture: np.ndarray        # (rows, cols) float32 additive grey levels
    textured: bool = False     # whether any texel is non-zero

    @classmethod
    def build(cls, grid: FloorGrid, std_grey: float = 0.0, seed: int = 0,
              res_m: float = FLOOR_MAP_RES_M, margin_m: float = FLOOR_MAP_MARGIN_M) -> FloorMap:
        """The run's floor texture: smoothed white noise scaled to std ``std_grey`` (grey levels)."""
        x0, y0 = grid.x_min_m - margin_m, grid.y_min_m - margin_m
        cols = int(math.ceil((grid.x_max_m - grid.x_min_m + 2 * margin_m) / res_m)) + 1
        rows = int(math.ceil((grid.y_max_m - grid.y_min_m + 2 * margin_m) / res_m)) + 1
        tex = np.zeros((rows, cols), np.float32)
        if std_grey > 0:
            rng = np.random.default_rng([seed, 0x7E47])
            tex = rng.standard_normal((rows, cols)).astype(np.float32)
            tex = cv2.GaussianBlur(tex, (0, 0), TEXTURE_CORR_M / res_m)
            tex *= np.float32(std_grey / max(float(tex.std()), 1e-9))
        return cls(x0, y0, res_m, tex, bool(np.any(tex)))

    @property
    def to_world(self) -> np.ndarray:
        """3×3: texel (col, row, 1) → world (x, y, 1)."""
        return np.array([[self.res, 0.0, self.x0], [0.0, self.res, self.y0], [0.0, 0.0, 1.0]])


def shadow_gain(fmap: FloorMap, robots: Sequence[tuple[float, float, float, float, float]],
                strength_frac: float) -> np.ndarray | None:
    """(rows, cols) float32 brightness factor of the floor under the robots' soft shadows, or None.

    ``robots``: (x, y, θ, half_length_m, half_width_m) footprint ellipses in
    the world (m, rad). Inside an ellipse grown by ``SHADOW_MARGIN_M`` the
    floor keeps 1 − ``strength_frac`` of its light; the edge is a penumbra of
    std ``SHADOW_SOFT_M``. Overlapping shadows multiply.
    """
    if strength_frac <= 0 or not robots:
        return None
    rows, cols = fmap.texture.shape
    out = np.ones((rows, cols), np.float32)
    for x, y, th, a, b in robots:
        a, b = a + SHADOW_MARGIN_M, b + SHADOW_MARGIN_M
        reach = max(a, b) + 4 * SHADOW_SOFT_M
        j0 = max(0, int((x - reach - fmap.x0) / fmap.res))
        j1 = min(cols, int((x + reach - fmap.x0) / fmap.res) + 2)
        i0 = max(0, int((y - reach - fmap.y0) / fmap.res))
        i1 = min(rows, int((y + reach - fmap.y0) / fmap.res) + 2)
        if j0 >= j1 or i0 >= i1:
            continue
        gx, gy = np.meshgrid(fmap.x0 + np.arange(j0, j1) * fmap.res - x, fmap.y0 + np.arange(i0, i1) * fmap.res - y)
        c, s = math.cos(th), math.sin(th)
        along, across = c * gx + s * gy, -s * gx + c * gy
        rho = np.sqrt((along / a) ** 2 + (across / b) ** 2)
        dist = (rho - 1.0) * math.sqrt(a * b)                         # ≈ signed distance to the ellipse (m)
        dark = 1.0 / (1.0 + np.exp(np.clip(1.702 * dist / SHADOW_SOFT_M, -30, 30)))   # ≈ Φ(−dist/σ)
        out[i0:i1, j0:j1] *= (1.0 - strength_frac * dark).astype(np.float32)
    return out


@dataclass(frozen=True)
class FloorLook:
    """One run's floor: its tape strips, its texture raster and how dark the robots' shadows are."""
    tape: TapeStrips
    floor: FloorMap
    shadow_strength_frac: float = 0.0

    @property
    def lights_floor(self) -> bool:
        """Whether shadows or texture change the floor's brightness."""
        return self.shadow_strength_frac > 0 or self.floor.textured

    @classmethod
    def build(cls, grid: FloorGrid, seed: int, tape_width_std_m: float = 0.0, tape_wear_frac: float = 0.0,
              floor_texture_grey: float = 0.0, shadow_strength_frac: float = 0.0) -> FloorLook:
        tape = tape_strips(grid, SHADES["floor_line"], SHADES["floor"], tape_width_std_m, tape_wear_frac, seed)
        return cls(tape, FloorMap.build(grid, floor_texture_grey, seed), shadow_strength_frac)
