"""The renderer projects through the true camera: lens distortion, a mount unlike the model, sway and roll."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np

from services.camera.render import render
from services.camera.scene import SHADES, marker_points_world, swayed
from services.world.lens import TrueCamera
from shared.geometry import compose
from shared.models import FloorGrid, Models

# one line (x = 0) across the view; the others (x = ±5, y = 0, ±5) stay out of the measured window
MODELS = replace(Models(), floor=FloorGrid(x_min_m=-5.0, x_max_m=5.0, y_min_m=-5.0, y_max_m=5.0, spacing_m=5.0))
IDEAL = TrueCamera.like(MODELS.camera)
WIDE = TrueCamera.like(MODELS.camera, k1=-0.30, k2=0.08)       # the realistic profile's lens
KAREL = (-0.98, 2.5, 0.0)                                       # the camera 0.9 m before the line x = 0
COLS = np.arange(60, 581, 20)


def line_rows(img: np.ndarray, expected: np.ndarray, half: int = 8) -> np.ndarray:
    """Centroid row of the dark strip in each column of COLS, within ±half rows of ``expected``."""
    out = []
    for u, v0 in zip(COLS, expected):
        rows = np.arange(int(round(v0)) - half, int(round(v0)) + half + 1)
        dark = np.clip(SHADES["floor"] - img[rows, u].astype(float), 0, None)
        out.append((dark * rows).sum() / dark.sum())
    return np.array(out)


def projected_rows(camera: TrueCamera, karel, distort: bool = True) -> np.ndarray:
    """Row of the line x = 0 at each column of COLS through ``camera``, by inverting the projection."""
    ys = np.linspace(-3, 8, 20001) + karel[1]
    uv = camera.project_world(karel, np.column_stack([np.zeros_like(ys), ys, np.zeros_like(ys)]), distort)
    order = np.argsort(uv[:, 0])
    return np.interp(COLS, uv[order, 0], uv[order, 1])


def test_a_straight_floor_line_is_curved_by_the_lens_and_straight_once_undistorted():
    img = render(KAREL, None, models=MODELS, noise_std=0, camera=WIDE)
    expected = projected_rows(WIDE, KAREL)
    rows = line_rows(img, expected)
    # where the true lens puts it, column by column (a known world line)
    assert np.max(np.abs(rows - expected)) < 0.3
    # curved: a straight line through the ends misses the middle by many pixels
    chord = np.interp(COLS, [COLS[0], COLS[-1]], [rows[0], rows[-1]])
    assert np.max(np.abs(rows - chord)) > 10.0
    # straight again after cv2.undistort with the true coefficients, at the pinhole's row
    flat = cv2.undistort(img, WIDE.K, WIDE.distortion)
    pinhole = projected_rows(WIDE, KAREL, distort=False)
    rows_u = line_rows(flat, pinhole)
    assert np.ptp(pinhole) < 1e-6                                # the pinhole row is one row
    assert np.max(np.abs(rows_u - pinhole)) < 0.3


def test_ideal_camera_renders_the_pinhole_row():
    img = render(KAREL, None, models=MODELS, noise_std=0)
    expected = IDEAL.cy + IDEAL.fy * IDEAL.height_m / (-KAREL[0] - IDEAL.forward_m)
    assert np.max(np.abs(line_rows(img, np.full(len(COLS), expected)) - expected)) < 0.1


def test_a_mount_unlike_the_model_moves_the_grid_as_the_geometry_says():
    true = TrueCamera.like(MODELS.camera, pitch_deg=2.0, height_m=0.32, roll_deg=1.5, yaw_deg=1.0, lateral_m=0.01)
    img = render(KAREL, None, models=MODELS, noise_std=0, camera=true)
    expected = projected_rows(true, KAREL)
    assumed = projected_rows(IDEAL, KAREL)
    rows = line_rows(img, expected)
    assert np.max(np.abs(rows - expected)) < 0.25               # a tilted edge: 1/9-coverage steps at 3x
    assert np.max(np.abs(expected - assumed)) > 5.0             # the model would be far off


def test_roll_turns_the_image_about_the_principal_point():
    """Roll about the optical axis (right-handed about z_C, y down): the scene turns clockwise."""
    roll = math.radians(3.0)
    true = TrueCamera.like(MODELS.camera, roll_deg=3.0)
    img = render(KAREL, None, models=MODELS, noise_std=0, camera=true)
    rows = line_rows(img, projected_rows(true, KAREL))
    assert abs(np.polyfit(COLS, rows, 1)[0] - math.tan(roll)) < 0.002      # the floor line
    for u in (20, 620):                                                    # the horizon
        v = IDEAL.cy + (u - IDEAL.cx) * math.tan(roll)
        assert img[int(v) - 3, u] == SHADES["wall"] and img[int(v) + 3, u] == SHADES["floor"]


def test_marker_sway_and_roll():
    models = Models()
    karel = (2.0, 2.0, 0.3)
    hp = compose(karel, (0.5, 0.0, 0.0))
    sway, roll = 0.03, 0.25
    img = render(karel, hp, models=models, noise_std=0, sway_m=sway, roll_rad=roll)
    pts = IDEAL.project_world(karel, marker_points_world(swayed(hp, sway), models.marker, roll))
    top, bottom, _, _, centre = pts
    x0, y0 = np.floor(pts[:4].min(axis=0)).astype(int) - 3
    x1, y1 = np.ceil(pts[:4].max(axis=0)).astype(int) + 3
    patch = img[y0:y1, x0:x1].astype(float)
    ink = np.clip(SHADES["patch"] - patch, 0, None) / (SHADES["patch"] - SHADES["rhombus"])
    vv, uu = np.mgrid[y0:y1, x0:x1]
    cu, cv = (ink * uu).sum() / ink.sum(), (ink * vv).sum() / ink.sum()
    assert math.hypot(cu - centre[0], cv - centre[1]) < 0.2
    # swayed to the humanoid's left = the image's left, by f·sway/depth
    upright = IDEAL.project_world(karel, marker_points_world(hp, models.marker))[4]
    assert upright[0] - centre[0] > 0.8 * IDEAL.fx * sway / 0.42
    # rolled: the long axis of the ink leans clockwise (top to the right) by the roll
    du, dv = uu - cu, vv - cv
    cov = np.array([[(ink * du * du).sum(), (ink * du * dv).sum()], [(ink * du * dv).sum(), (ink * dv * dv).sum()]])
    w, vec = np.linalg.eigh(cov)
    axis = vec[:, 1] * np.sign(vec[1, 1])                         # pointing down the image
    lean = math.atan2(-axis[0], axis[1])                          # top to the right: positive
    assert top[0] > bottom[0]
    assert abs(lean - roll) < 0.03
