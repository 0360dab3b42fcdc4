"""The synthetic camera: geometry against the camera model, occlusion, clipping, noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.camera.render import render, world_to_camera
from services.camera.scene import SHADES, marker_points_world
from services.vision.marker import detect_marker
from services.vision.subpixel import sample
from shared.geometry import compose
from shared.models import Models

MODELS = Models()
CAM = MODELS.camera


def project_world(karel_pose, pts_w):
    r, t = world_to_camera(karel_pose, CAM)
    return CAM.camera_to_pixels(np.asarray(pts_w) @ r.T + t)


def humanoid_at(karel_pose, r, bearing, psi):
    """Humanoid pose at camera distance r, bearing (+ right) and relative heading psi."""
    return compose(karel_pose, (CAM.offset_m + r * math.cos(bearing), -r * math.sin(bearing), psi))


POSES = [((4.3, 3.2, 0.4), 0.35, 0.0, 0.0), ((2.2, 5.1, -2.0), 0.5, 0.4, -0.3),
         ((7.7, 1.6, 2.9), 0.25, -0.5, 0.6), ((5.5, 4.4, 1.2), 0.6, 0.2, 0.4)]


def test_frame_shape_type_and_seeded_noise():
    kp = (3.0, 2.0, 0.5)
    a = render(kp, None, models=MODELS, rng=7)
    b = render(kp, None, models=MODELS, rng=np.random.default_rng(7))
    c = render(kp, None, models=MODELS, rng=8)
    clean = render(kp, None, models=MODELS, noise_std=0)
    assert a.shape == (CAM.height_px, CAM.width_px) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    noise = a.astype(float) - clean
    assert abs(noise.mean()) < 0.1 and 1.8 < noise.std() < 2.2


@pytest.mark.parametrize("karel, r, bearing, psi", POSES)
def test_rhombus_edges_lie_on_the_projected_edges(karel, r, bearing, psi):
    """Each rendered edge's 50 % grey level sits on the camera model's projection of it."""
    hp = humanoid_at(karel, r, bearing, psi)
    img = render(karel, hp, models=MODELS, noise_std=0)
    top, bottom, left, right, _ = project_world(karel, marker_points_world(hp, MODELS.marker))
    quad = np.array([top, right, bottom, left])
    centre = quad.mean(axis=0)
    level = (SHADES["rhombus"] + SHADES["patch"]) / 2.0
    errors = []
    for i in range(4):
        a, b = quad[i], quad[(i + 1) % 4]
        normal = np.array([(b - a)[1], -(b - a)[0]]) / np.hypot(*(b - a))
        normal *= np.sign(normal @ (a - centre))
        s = np.arange(-3.0, 3.01, 0.25)
        for t in np.linspace(0.3, 0.7, 9):
            p = a + t * (b - a)
            prof = sample(img, p[0] + s * normal[0], p[1] + s * normal[1])
            k = int(np.flatnonzero((prof[:-1] < level) & (prof[1:] >= level))[0])
            errors.append(s[k] + 0.25 * (level - prof[k]) / (prof[k + 1] - prof[k]))
    assert np.median(np.abs(errors)) < 0.1
    assert np.max(np.abs(errors)) < 0.3


@pytest.mark.parametrize("karel, r, bearing, psi", POSES)
def test_marker_centre_is_where_the_camera_model_projects_it(karel, r, bearing, psi):
    hp = humanoid_at(karel, r, bearing, psi)
    img = render(karel, hp, models=MODELS, rng=3)
    det = detect_marker(img, CAM, MODELS.marker)
    expected = project_world(karel, marker_points_world(hp, MODELS.marker))
    assert det is not None
    assert np.max(np.abs(det.points() - expected)) < 1.0


def test_floor_line_across_the_view_is_at_its_projected_row():
    karel = (0.5, 0.3, 0.0)                 # facing +x; the world line x = 1 crosses ahead
    img = render(karel, None, models=MODELS, noise_std=0).astype(float)
    depth = 1.0 - karel[0] - CAM.offset_m
    w = MODELS.floor.line_width_m
    edges = [CAM.cv_px + CAM.focal_px * CAM.height_m / (depth + k * w / 2) for k in (-1, 1)]
    v_expected = sum(edges) / 2                  # centroid of the strip's image (its two edges' midpoint)
    col = img[:, 300]
    rows = np.arange(len(col))
    window = np.abs(rows - v_expected) < 8
    dark = np.clip(SHADES["floor"] - col, 0, None) * window
    assert abs((dark * rows).sum() / dark.sum() - v_expected) < 0.1
    # width: a 2 cm strip spans f·h·w/(depth² − w²/4) rows
    width = dark.sum() / (SHADES["floor"] - SHADES["floor_line"])
    assert width == pytest.approx(CAM.focal_px * CAM.height_m * w / (depth ** 2 - w ** 2 / 4), rel=0.03)


def test_line_running_under_the_camera_is_clipped_not_folded():
    """x = 1 runs along Karel's heading right under the camera and behind it."""
    karel = (1.0, 0.5, math.pi / 2)
    img = render(karel, None, models=MODELS, noise_std=0).astype(float)
    bottom = img[-1]
    dark = np.clip(SHADES["floor"] - bottom, 0, None)
    cols = np.arange(len(bottom))
    assert abs((dark * cols).sum() / dark.sum() - CAM.cu_px) < 0.1
    depth = CAM.focal_px * CAM.height_m / (CAM.height_px - 1 - CAM.cv_px)
    width = dark.sum() / (SHADES["floor"] - SHADES["floor_line"])
    assert width == pytest.approx(CAM.focal_px * MODELS.floor.line_width_m / depth, rel=0.03)
    assert np.all(img[: int(CAM.horizon_v_px)] == SHADES["wall"])  # nothing folded above the horizon


def test_humanoid_behind_the_camera_is_not_drawn():
    karel = (5.0, 3.0, 0.0)
    behind = (4.4, 3.0, 0.0)
    assert np.array_equal(render(karel, behind, models=MODELS, rng=1), render(karel, None, models=MODELS, rng=1))


def test_marker_is_painted_only_on_the_back():
    karel = (5.0, 3.0, 0.0)
    facing_karel = (5.5, 3.0, math.pi)
    img = render(karel, facing_karel, models=MODELS, noise_std=0)
    u, v = project_world(karel, [[5.5, 3.0, MODELS.marker.centre_height_m]])[0]
    assert abs(int(img[int(round(v)), int(round(u))]) - SHADES["body"]) < 20
    assert detect_marker(img, CAM, MODELS.marker) is None


def test_occlusion_order_between_boxes_and_humanoid():
    karel = (5.0, 3.0, 0.0)
    hp = (5.6, 3.0, 0.0)
    u, v = np.round(project_world(karel, [[5.6, 3.0, MODELS.marker.centre_height_m]])[0]).astype(int)
    in_front = [(5.3, 5.35, 2.9, 3.1)]                # a post between camera and marker
    behind = [(6.5, 6.8, 2.0, 4.0, 1.0)]              # a wall behind the humanoid
    img_front = render(karel, hp, in_front, MODELS, noise_std=0)
    img_behind = render(karel, hp, behind, MODELS, noise_std=0)
    assert abs(int(img_front[v, u]) - SHADES["obstacle"]) < 20
    assert img_behind[v, u] == SHADES["rhombus"]
    # the order must not depend on the order of the list
    both = render(karel, hp, in_front + behind, MODELS, noise_std=0)
    assert np.array_equal(both, render(karel, hp, behind + in_front, MODELS, noise_std=0))
    assert abs(int(both[v, u]) - SHADES["obstacle"]) < 20


def test_obstacle_formats():
    karel = (1.0, 1.0, 0.0)
    four = render(karel, None, [(2.0, 2.6, 0.0, 3.5)], MODELS, noise_std=0)
    five = render(karel, None, [(2.0, 2.6, 0.0, 3.5, 0.5)], MODELS, noise_std=0)
    assert np.array_equal(four, five)
    assert not np.array_equal(four, render(karel, None, None, MODELS, noise_std=0))
    with pytest.raises(ValueError):
        render(karel, None, [(2.0, 2.6, 0.0)], MODELS)
