"""One simulated webcam frame as the true camera forms it: exposure, readout, optics, sensor.

:class:`Exposure` holds a run's true camera (``services.world.truth``:
the realized :class:`~services.world.lens.TrueCamera` and the
:class:`~services.world.truth.CameraTruth` magnitudes) and turns the scene's
motion into a frame (:meth:`Exposure.frame`):

1. the scene is rendered through the true lens at ``samples`` instants
   spanning [t0, t0 + readout·(H−1)/H + exposure] (one instant when both are
   0), from poses the caller interpolates (:class:`TruthHistory`);
2. each row r integrates them over its own window [t0 + r/H·readout,
   + exposure] (:func:`~services.camera.impairments.row_weights`): motion
   blur and rolling-shutter skew;
3. the floor is lit: soft robot shadows and the floor texture, at the
   middle instant (both are smooth, so their motion during one frame is
   neglected);
4. lens blur (``blur_px``, Gaussian sigma in px), vignetting
   (``vignetting_frac``), auto-gain at the middle instant
   (``gain_change_frac``, ``gain_period_s``), then sensor noise
   (``noise_std`` grey levels) and 8-bit quantization.

Times: ``t0_ns`` is the host clock in ns (the instant the first row starts
exposing); the gain process runs on seconds of that clock. Everything is
seeded by the run's seed (the floor, the gain) and by ``rng`` (pixel noise),
so a run is reproducible.
"""

from __future__ import annotations

import bisect
import collections
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache

import cv2
import numpy as np

from services.camera.impairments import (
    FloorLook,
    exposure_instants,
    gain_at,
    row_weights,
    shadow_gain,
    vignetting_map,
)
from services.camera.raster import StandingView, camera_view, to_output
from services.camera.render import add_noise, as_prisms, draw_scene, floor_light, light_floor, robot_shadows
from services.world.lens import TrueCamera
from services.world.truth import CameraTruth, truth_seed
from shared.models import Models


@dataclass(frozen=True)
class ScenePoses:
    """The moving parts of the scene at one instant: world poses (m, rad), sway (m), roll (rad)."""
    karel: tuple[float, float, float]
    humanoid: tuple[float, float, float] | None = None
    sway_m: float = 0.0
    roll_rad: float = 0.0


def _lerp_pose(a: Sequence[float], b: Sequence[float], w: float) -> tuple[float, float, float]:
    dth = math.atan2(math.sin(b[2] - a[2]), math.cos(b[2] - a[2]))
    return (a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]), a[2] + w * dth)


class _Track:
    """Stamped samples of one body, interpolated linearly (held beyond the ends)."""

    def __init__(self) -> None:
        self.t: collections.deque[int] = collections.deque()
        self.v: collections.deque[tuple] = collections.deque()

    def add(self, stamp_ns: int, value: tuple, keep_ns: int) -> None:
        if self.t and stamp_ns <= self.t[-1]:
            if stamp_ns < self.t[-1]:
                return                       # out of order: the world publishes in time order
            self.v[-1] = value
            return
        self.t.append(stamp_ns)
        self.v.append(value)
        while len(self.t) > 2 and self.t[0] < stamp_ns - keep_ns:
            self.t.popleft()
            self.v.popleft()

    def at(self, t_ns: int) -> tuple | None:
        if not self.t:
            return None
        if t_ns <= self.t[0]:
            return self.v[0]
        if t_ns >= self.t[-1]:
            return self.v[-1]
        ts = list(self.t)
        i = bisect.bisect_right(ts, t_ns)
        w = (t_ns - ts[i - 1]) / (ts[i] - ts[i - 1])
        a, b = self.v[i - 1], self.v[i]
        pose = _lerp_pose(a[0], b[0], w)
        return (pose,) + tuple(x + w * (y - x) for x, y in zip(a[1:], b[1:]))


class TruthHistory:
    """The last ``keep_s`` seconds of true poses, so a frame can show the scene as it was.

    Karel: (stamp_ns, pose). The humanoid: (stamp_ns, pose, sway_m,
    roll_rad). :meth:`at` interpolates both linearly (heading along the
    shorter arc) and holds the first / last sample outside the history.
    """

    def __init__(self, keep_s: float = 3.0):
        self.keep_ns = int(keep_s * 1e9)
        self._karel, self._humanoid = _Track(), _Track()

    def add_karel(self, stamp_ns: int, pose: Sequence[float]) -> None:
        self._karel.add(int(stamp_ns), (tuple(float(v) for v in pose),), self.keep_ns)

    def add_humanoid(self, stamp_ns: int, pose: Sequence[float], sway_m: float = 0.0, roll_rad: float = 0.0) -> None:
        self._humanoid.add(int(stamp_ns), (tuple(float(v) for v in pose), float(sway_m), float(roll_rad)),
                           self.keep_ns)

    def newest_ns(self) -> int | None:
        """The newest Karel truth instant (ns), None before the first."""
        return self._karel.t[-1] if self._karel.t else None

    def at(self, t_ns: int) -> ScenePoses | None:
        k = self._karel.at(t_ns)
        if k is None:
            return None
        h = self._humanoid.at(t_ns)
        if h is None:
            return ScenePoses(k[0])
        return ScenePoses(k[0], h[0], h[1], h[2])


class Exposure:
    """A run's true camera: renders frames from the scene's motion (see the module docstring).

    camera: the realized lens and mount; truth: the profile's magnitudes;
    seed: the run's seed (floor look and gain); obstacles as for
    :func:`~services.camera.render.render`; ``samples``: render instants per
    frame when exposure or readout is > 0; ``supersample``: anti-aliasing
    factor of each render.
    """

    def __init__(self, models: Models, camera: TrueCamera, truth: CameraTruth, seed: int,
                 obstacles: Sequence[Sequence[float]] | None = None, samples: int = 3, supersample: int = 3):
        self.models, self.camera, self.truth = models, camera, truth
        self.obstacles = as_prisms(obstacles)          # built once: the boxes stand still
        self.samples, self.supersample = max(1, int(samples)), max(1, int(supersample))
        self.gain_seed = truth_seed(seed, "camera.gain")
        self.standing = StandingView()      # Karel's view without the humanoid, while Karel stands
        self._floor_seed = truth_seed(seed, "camera.floor")

    @cached_property
    def look(self) -> FloorLook:
        """The run's floor (tape, texture, shadow strength), built when the first frame is rendered."""
        t = self.truth
        return FloorLook.build(self.models.floor, self._floor_seed, t.tape_width_std_m, t.tape_wear_frac,
                               t.floor_texture_grey, t.shadow_strength_frac)

    @property
    def span_ns(self) -> int:
        """First row's exposure start to the last row's end (ns)."""
        h = self.camera.height_px
        return int(round((self.truth.readout_ms * (h - 1) / h + self.truth.exposure_ms) * 1e6))

    def instants_ns(self, t0_ns: int) -> list[int]:
        t = self.truth
        s = exposure_instants(0.0, t.exposure_ms * 1e-3, t.readout_ms * 1e-3, self.samples, self.camera.height_px)
        return [t0_ns + int(round(x * 1e9)) for x in s]

    def frame(self, poses_at: Callable[[int], ScenePoses], t0_ns: int,
              rng: np.random.Generator | int | None = None) -> np.ndarray:
        """The (H, W) uint8 frame whose first row starts exposing at ``t0_ns`` (host ns)."""
        return self.render(self.scene(poses_at, t0_ns), t0_ns, rng)

    def scene(self, poses_at: Callable[[int], ScenePoses], t0_ns: int) -> list[ScenePoses]:
        """The scene at each render instant of the frame starting at ``t0_ns`` (all :meth:`render` needs)."""
        return [poses_at(tk) for tk in self.instants_ns(t0_ns)]

    def render(self, scene: list[ScenePoses], t0_ns: int, rng: np.random.Generator | int | None = None
               ) -> np.ndarray:
        """The frame of :meth:`frame` from its :meth:`scene` (a pure function of them and ``rng``)."""
        t, cam = self.truth, self.camera
        instants = self.instants_ns(t0_ns)
        mid = len(instants) // 2
        lit = self.look.lights_floor
        moved = any(not _same(scene[0], p) for p in scene[1:])
        images, floor = [], None
        for k in (range(len(scene)) if moved else [mid]):     # a still scene: one render is exact
            p = scene[k]
            img, fl = draw_scene(p.karel, p.humanoid, self.obstacles, self.models, cam, self.supersample,
                                 sway_m=p.sway_m, roll_rad=p.roll_rad, tape=self.look.tape, mask=lit and k == mid,
                                 standing=self.standing)
            images.append(img)
            floor = fl if fl is not None else floor
        if len(images) > 1:           # on the canvas: each pixel weighs the instants of its sensor row
            out = _blend(images, _canvas_weights(cam, t.exposure_ms, t.readout_ms, tuple(x - t0_ns for x in instants)))
        else:
            out = images[0].astype(np.float32)
        if lit:
            pm = scene[mid]
            shadow = shadow_gain(self.look.floor, robot_shadows(self.models, pm.karel, pm.humanoid, pm.sway_m),
                                 self.look.shadow_strength_frac)
            gain, grey = floor_light(cam, pm.karel, self.look.floor, shadow)
            out = light_floor(out, floor, gain, grey)
        out = to_output(out, camera_view(cam))
        if t.blur_px > 0:
            out = cv2.GaussianBlur(out, (0, 0), t.blur_px)
        level = gain_at(instants[mid] * 1e-9, t.gain_change_frac, t.gain_period_s, self.gain_seed)
        if t.vignetting_frac > 0:
            out = cv2.multiply(out, vignetting_map(cam.width_px, cam.height_px, t.vignetting_frac), scale=level)
        elif level != 1.0:
            out = out * np.float32(level)
        img = cv2.convertScaleAbs(cv2.max(out, 0.0, dst=out))       # rounded to nearest even, saturated at 255
        if t.noise_std > 0:
            img = add_noise(img, t.noise_std, rng)
        return img


def _blend(images: list[np.ndarray], weights: np.ndarray) -> np.ndarray:
    """Σ_k weights[k] · images[k] (float32), computed only in the box where the images differ.

    Elsewhere every image has the same value and the weights sum to 1, so the
    sum is that value (while Karel stands, only the humanoid's box moves).
    """
    first = images[0]
    diff = cv2.absdiff(images[1], first)
    for img in images[2:]:
        diff = cv2.bitwise_or(diff, cv2.absdiff(img, first))
    u, v, w, h = cv2.boundingRect(diff)                               # of the pixels that differ
    out = first.astype(np.float32)
    if w:
        box = np.s_[v:v + h, u:u + w]
        wbox = box if weights.shape[2] > 1 else box[:1]             # per-pixel weights, or per row
        acc = first[box] * weights[0][wbox]
        for img, wk in zip(images[1:], weights[1:]):
            acc += img[box] * wk[wbox]
        out[box] = acc
    return out


STILL_TOL = 1e-5     # m, rad: poses this close render the same image (< 0.05 px at 0.2 m, f = 600 px)


def _same(a: ScenePoses, b: ScenePoses) -> bool:
    """Whether two instants' poses differ by less than ``STILL_TOL`` everywhere (the image would not change)."""
    if (a.humanoid is None) != (b.humanoid is None):
        return False
    va = [*a.karel, *(a.humanoid if a.humanoid is not None else ()), a.sway_m, a.roll_rad]
    vb = [*b.karel, *(b.humanoid if b.humanoid is not None else ()), b.sway_m, b.roll_rad]
    return all(abs(x - y) <= STILL_TOL for x, y in zip(va, vb))


@lru_cache(maxsize=8)
def _canvas_weights(camera: TrueCamera, exposure_ms: float, readout_ms: float,
                    instants_ns: tuple[int, ...]) -> np.ndarray:
    """(N, Hc, Wc) (or (N, Hc, 1) without distortion) weights of the render instants on the canvas.

    Row weights belong to sensor rows; through a distorting lens a canvas
    pixel lands on the output row its distorted projection has.
    """
    h = camera.height_px
    rows = row_weights(np.array(instants_ns, float) * 1e-9, 0.0, exposure_ms * 1e-3, readout_ms * 1e-3, h)
    view = camera_view(camera)
    if view.map_x is None:
        return rows[:, :, None].copy()
    u, v = np.meshgrid(view.u0 + np.arange(view.width, dtype=float), view.v0 + np.arange(view.height, dtype=float))
    rays = np.column_stack([(u.ravel() - camera.cx) / camera.fx, (v.ravel() - camera.cy) / camera.fy,
                            np.ones(u.size)])
    out_v = np.clip(camera.camera_to_pixels(rays)[:, 1], 0, h - 1)
    grid = np.arange(h, dtype=float)
    return np.stack([np.interp(out_v, grid, rk).reshape(view.height, view.width) for rk in rows]).astype(np.float32)
