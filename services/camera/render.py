"""Synthetic camera frames for Karel's camera: a pure function of the poses.

:func:`render` draws the scene of :mod:`services.camera.scene` as seen by the
*true* camera on Karel (:class:`~services.world.lens.TrueCamera`: a 6-DOF
mount, pinhole and OpenCV lens distortion; by default the ideal camera
``TrueCamera.like(models.camera)``): a light floor with the dark floor-line
grid, obstacle boxes, and the humanoid's body with the light patch and the
dark rhombus on its back. Output: (height_px, width_px) uint8 grey. Only the
scene's sizes come from :class:`~shared.models.Models`; nothing is projected
through the assumed :class:`~shared.models.CameraModel`.

Frames. Poses are world (x, y, θ) in metres / radians (docs/thesis.md §2). World
points go to the camera frame C (x right, y down, z forward) with
``TrueCamera.world_to_camera`` and to ideal pinhole pixels with its K (pixel
centres at integer coordinates). The background is the floor where a pixel's
ray points down and the wall elsewhere: a half-plane bounded by the horizon
line, tilted by roll.

Lens. Without distortion the ideal image is the output. With it, the scene is
drawn on an ideal canvas large enough for everything the lens sees (barrel
distortion k1 < 0 sees more: :func:`camera_view`), then ``cv2.remap``-ped into
the output with a map computed once per camera from
``TrueCamera.ideal_pixels_of`` (bilinear; cached by camera).

Floor look (optional :class:`~services.camera.impairments.FloorLook`): tape
lines of uneven width and wear replace the model's strips; soft shadows of
both robots and the floor texture are world-frame rasters warped onto the
canvas and applied to the floor-plane part of each pixel (a second, coverage
canvas records where the floor shows).

Accuracy: the rasterizer (:mod:`services.camera.raster`) gives each pixel its
area coverage, to a few hundredths of a pixel.

Painter's algorithm: floor and wall, then floor lines, then boxes ordered back to front
by a separating-line test on their footprints (exact for disjoint convex
boxes), each box drawing only the faces that face the camera, decals last.

Noise: optional zero-mean Gaussian grey noise (std ``noise_std`` grey levels)
drawn from ``rng`` through a 256-entry inverse-CDF table (fast and seeded).
Exposure time, rolling shutter, auto-gain and vignetting need several instants
or a clock: :mod:`services.camera.exposure`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache
from statistics import NormalDist

import cv2
import numpy as np

from services.camera.impairments import FloorLook, FloorMap, TapeStrips, shadow_gain
from services.camera.raster import Canvas, StandingView, camera_view, over_layer, to_output
from services.camera.scene import (
    SHADES,
    Prism,
    back_to_front,
    floor_strips,
    humanoid_prism,
    obstacle_prism,
    prism_faces,
    swayed,
)
from services.world.lens import TrueCamera
from shared.models import Models

FAR_M = 6.0            # floor lines are drawn up to this camera depth (m)
_NOISE_TABLE = np.array([NormalDist().inv_cdf((i + 0.5) / 256.0) for i in range(256)])


def _true(camera) -> TrueCamera:
    return camera if isinstance(camera, TrueCamera) else TrueCamera.like(camera)


def world_to_camera(karel_pose: Sequence[float], camera) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with p_C = R @ p_W + t for world points p_W (metres).

    ``camera``: a :class:`TrueCamera`, or an assumed camera model whose numbers
    are taken as the true ones (``TrueCamera.like``).
    """
    return _true(camera).world_to_camera(karel_pose)


def camera_eye_world(karel_pose: Sequence[float], camera) -> np.ndarray:
    """(3,) world position of the camera centre."""
    return _true(camera).eye_world(karel_pose)


def add_noise(img: np.ndarray, noise_std: float, rng: np.random.Generator | int | None) -> np.ndarray:
    """Add zero-mean Gaussian grey noise (std in grey levels), saturating at 0 and 255.

    One random byte per pixel indexes a 256-entry inverse-CDF table of the
    normal distribution (a 256-level quantized Gaussian): ~10× faster than
    ``Generator.normal`` and reproducible from the seed.
    """
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng or 0)
    idx = np.frombuffer(gen.bytes(img.size), np.uint8).reshape(img.shape)
    pos, neg = _noise_tables(float(noise_std))
    # each pixel gets either a positive or a negative part, so saturation is exact
    return cv2.subtract(cv2.add(img, cv2.LUT(idx, pos)), cv2.LUT(idx, neg))


@lru_cache(maxsize=8)
def _noise_tables(noise_std: float) -> tuple[np.ndarray, np.ndarray]:
    """The positive and negative parts of the rounded noise table (uint8 LUTs) for one std."""
    table = np.round(_NOISE_TABLE * noise_std)
    return np.clip(table, 0, 255).astype(np.uint8), np.clip(-table, 0, 255).astype(np.uint8)


def as_prisms(obstacles) -> list[Prism]:
    """Obstacles as prisms (each (x0, x1, y0, y1[, height]) or a :class:`Prism` already)."""
    return [o if isinstance(o, Prism) else obstacle_prism(o) for o in (obstacles or ())]


def _paint_prism(canvas: Canvas, prism: Prism, eye: np.ndarray) -> None:
    for poly, shade, has_decals in prism_faces(prism, eye):
        canvas.fill(poly, shade)
        if has_decals:
            for decal, dshade in prism.decals:
                canvas.fill(decal, dshade)


def draw_scene(karel_pose: Sequence[float], humanoid_pose: Sequence[float] | None, obstacles, models: Models,
               camera: TrueCamera, supersample: int = 3, far_m: float = FAR_M, sway_m: float = 0.0,
               roll_rad: float = 0.0, tape: TapeStrips | None = None, mask: bool = False,
               standing: StandingView | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """The noiseless, unblurred ideal-pinhole canvas of ``camera`` and its floor-plane coverage.

    Returns (image, floor) on the canvas of :func:`camera_view` (the output
    image itself for a lens without distortion; :func:`to_output` maps it
    through the lens): image (Hc, Wc) uint8, floor (Hc, Wc) float32 in
    [0, 1] or None, the fraction of each pixel showing the floor plane (floor
    and tape), only with ``mask``. ``tape`` replaces the model grid's strips.
    ``standing``: a :class:`StandingView` kept between calls for one camera
    and scene (same result, faster while Karel stands).
    """
    view = camera_view(camera)
    r, t = camera.world_to_camera(karel_pose)
    eye = camera.eye_world(karel_pose)
    s = int(supersample)
    boxes = as_prisms(obstacles)
    human = None
    if humanoid_pose is not None:
        human = humanoid_prism(swayed(humanoid_pose, sway_m), models.humanoid, models.marker, roll_rad)
    order = back_to_front(boxes + ([human] if human is not None else []), eye)

    def paint(prisms: list[Prism], mask: bool) -> Canvas:
        canvas = Canvas(camera, view, r, t, s, far_m, mask)
        canvas.background(SHADES["floor"], SHADES["wall"])
        if tape is None:
            for strip in floor_strips(models.floor):
                canvas.fill(strip, SHADES["floor_line"], far=True, solid=False)
        else:
            for strip, shade in tape.visible(r, t, canvas.planes_far):
                canvas.fill(strip, shade, far=True, solid=False)
        for prism in prisms:
            _paint_prism(canvas, prism, eye)
        return canvas

    img = cover = None
    if standing is not None and (human is None or order[-1] is human):
        box_order = tuple(next(i for i, b in enumerate(boxes) if b is p) for p in order if p is not human)
        key = (tuple(map(float, karel_pose)), id(camera), id(tape), s, far_m, box_order)
        layer = standing.layer(key, lambda: paint([p for p in order if p is not human], True))
        if layer is not None:
            ops = []
            if human is not None:
                rec = Canvas(camera, view, r, t, s, far_m, record=True)
                _paint_prism(rec, human, eye)
                ops = rec.ops
            img, cover = over_layer(layer, ops, s, mask)
    if img is None:
        img, cover = paint(order, mask).pixels()
    if cover is None:
        return img, None
    floor = cover.astype(np.float32)
    floor *= np.float32(1 / 255)
    return img, np.subtract(np.float32(1.0), floor, out=floor)


def floor_light(camera: TrueCamera, karel_pose: Sequence[float], fmap: FloorMap,
                shadow: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The floor's (gain, added grey) on the camera's canvas: the world rasters warped to it.

    ``fmap.texture`` (grey levels) and ``shadow`` (brightness factors, same
    raster) are floor-plane rasters; the floor-to-canvas homography
    K_c [r1 r2 t] takes them to the canvas. Both are smooth, so they are
    warped at half the canvas resolution and interpolated up. Pixels that do
    not show the floor get meaningless values (the caller weighs them by the
    floor coverage).
    """
    has_tex = fmap.textured
    if shadow is None and not has_tex:
        return None, None
    view = camera_view(camera)
    r, t = camera.world_to_camera(karel_pose)
    kc = np.array([[camera.fx, 0.0, camera.cx - view.u0], [0.0, camera.fy, camera.cy - view.v0], [0.0, 0.0, 1.0]])
    half = np.array([[0.5, 0.0, -0.25], [0.0, 0.5, -0.25], [0.0, 0.0, 1.0]])   # canvas px -> half-resolution px
    hom = half @ kc @ np.column_stack([r[:, 0], r[:, 1], t]) @ fmap.to_world
    small = ((view.width + 1) // 2, (view.height + 1) // 2)
    out = []
    for raster, neutral in ((shadow, 1.0), (fmap.texture if has_tex else None, 0.0)):
        if raster is None:
            out.append(None)
            continue
        warped = cv2.warpPerspective(raster, hom, small, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                     borderValue=neutral)
        out.append(cv2.resize(warped, (view.width, view.height), interpolation=cv2.INTER_LINEAR))
    return out[0], out[1]


def light_floor(img: np.ndarray, floor: np.ndarray, gain: np.ndarray | None, grey: np.ndarray | None
                ) -> np.ndarray:
    """img with the floor-plane part of each pixel (coverage ``floor``) lit by gain and grey (float32).

    out = img · (1 + floor·(gain − 1)) + floor·grey, computed in place on a
    float32 copy (a float32 ``img`` is updated in place).
    """
    out = img if img.dtype == np.float32 else img.astype(np.float32)
    shows = np.flatnonzero(floor.max(axis=1) > 0)         # the rows that show floor (none above the horizon)
    if not len(shows):
        return out
    rows = np.s_[shows[0]:shows[-1] + 1]
    part, cover = out[rows], floor[rows]
    if gain is not None:
        g = gain[rows] - np.float32(1.0)
        g *= cover
        g += np.float32(1.0)
        part *= g
    if grey is not None:
        part += cover * grey[rows]
    return out


def robot_shadows(models: Models, karel_pose: Sequence[float] | None, humanoid_pose: Sequence[float] | None,
                  sway_m: float = 0.0) -> list[tuple[float, float, float, float, float]]:
    """Footprint ellipses (x, y, θ, half_length, half_width) (m, rad) of both robots, for the shadows."""
    out = []
    if karel_pose is not None:
        rk = models.karel.footprint_radius_m
        out.append((float(karel_pose[0]), float(karel_pose[1]), float(karel_pose[2]), rk, rk))
    if humanoid_pose is not None:
        x, y, th = swayed(humanoid_pose, sway_m)
        back = models.marker.back_offset_m
        d = models.humanoid.body_depth_m / 2 - back      # the body box's centre, ahead of the marker plane
        out.append((x + d * math.cos(th), y + d * math.sin(th), th, models.humanoid.body_depth_m / 2,
                    models.humanoid.body_width_m / 2))
    return out


def render(karel_pose: Sequence[float], humanoid_pose: Sequence[float] | None,
           obstacles: Sequence[Sequence[float]] | None = None, models: Models | None = None,
           rng: np.random.Generator | int | None = None, noise_std: float = 2.0, blur_px: float = 0.0,
           supersample: int = 3, far_m: float = FAR_M, *, camera: TrueCamera | None = None,
           sway_m: float = 0.0, roll_rad: float = 0.0, look: FloorLook | None = None) -> np.ndarray:
    """Render Karel's camera frame at one instant.

    karel_pose, humanoid_pose: world (x, y, θ) in m / rad; ``humanoid_pose``
    None leaves the humanoid out; ``sway_m`` moves the humanoid to its left
    (m), ``roll_rad`` rolls its marker (rad, see :mod:`services.camera.scene`).
    obstacles: (x0, x1, y0, y1[, height]) world rectangles in m (height 0.5 m
    by default). models: the scene's sizes (floor grid, marker, bodies;
    defaults if None). camera: the true camera (None: the ideal one,
    ``TrueCamera.like(models.camera)``). look: the run's floor (tape widths and
    wear, texture, shadow strength; None: the ideal floor, no shadows).
    rng: a numpy Generator or an int seed for the pixel noise (None: seed 0,
    so a call is deterministic); ``blur_px`` the sigma of a Gaussian lens blur
    in pixels (0: none); ``noise_std`` in grey levels, 0 for none. Returns a
    (height_px, width_px) uint8 grey image. (Exposure, rolling shutter, gain
    and vignetting: :mod:`services.camera.exposure`.)
    """
    models = models or Models()
    cam = camera if camera is not None else TrueCamera.like(models.camera)
    lit = look is not None and look.lights_floor
    img, floor = draw_scene(karel_pose, humanoid_pose, obstacles, models, cam, supersample, far_m, sway_m, roll_rad,
                            tape=look.tape if look is not None else None, mask=lit)
    if lit:
        shadow = shadow_gain(look.floor, robot_shadows(models, karel_pose, humanoid_pose, sway_m),
                             look.shadow_strength_frac)
        gain, grey = floor_light(cam, karel_pose, look.floor, shadow)
        img = np.clip(np.rint(light_floor(img, floor, gain, grey)), 0, 255).astype(np.uint8)
    img = to_output(img, camera_view(cam))
    if blur_px > 0:  # the lens's point spread (Gaussian, sigma in pixels)
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    if noise_std > 0:
        img = add_noise(img, noise_std, rng)
    return img
