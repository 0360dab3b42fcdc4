"""The §6 marker feature model: exact against projection, sign conventions, inversion."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from services.camera.render import world_to_camera
from services.camera.scene import marker_points_world
from services.vision.features import (
    MarkerFeatures,
    features_from_poses,
    features_from_relative,
    invert_features,
    relative_from_poses,
    viewing_angle,
)
from shared.geometry import compose
from shared.models import CameraModel, MarkerModel

CAM = CameraModel()
MARKER = MarkerModel()


def measured(karel, humanoid, cam, marker) -> np.ndarray:
    """(h_I, u_I, l1, l2) measured on the exact projection of the rhombus, as the detector defines them."""
    r, t = world_to_camera(karel, cam)
    top, bottom, left, right, _ = cam.camera_to_pixels(marker_points_world(humanoid, marker) @ r.T + t)
    d1, d2 = bottom - top, right - left
    s = np.linalg.solve(np.column_stack([d1, -d2]), left - top)
    centre = top + s[0] * d1
    return np.array([np.hypot(*d1), centre[0] - cam.cu_px, centre[0] - left[0], right[0] - centre[0]])


def as_array(f: MarkerFeatures) -> np.ndarray:
    return np.array([f.h_I, f.u_I, f.l1, f.l2])


relative = st.tuples(st.floats(0.2, 0.6), st.floats(-0.78, 0.78), st.floats(-0.78, 0.78))
karel_pose = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi))


def place(karel, r, bearing, psi, cam=CAM):
    return compose(karel, (cam.offset_m + r * math.cos(bearing), -r * math.sin(bearing), psi))


def test_relative_pose_signs():
    karel = (1.0, 2.0, math.pi / 2)                     # facing +y
    d, e, psi = relative_from_poses(karel, (1.3, 2.9, math.pi / 2 + 0.2), CAM)
    assert d == pytest.approx(0.9 - CAM.offset_m)
    assert e == pytest.approx(0.3)                     # +x is Karel's right when it faces +y
    assert psi == pytest.approx(0.2)
    f = features_from_relative(d, e, psi, CAM, MARKER)
    assert f.u_I > 0                                   # right of the principal point
    assert f.l1 > f.l2                                 # turned left: its right half recedes


@settings(max_examples=150, deadline=None)
@given(karel_pose, relative)
def test_model_is_exact_for_the_level_camera(karel, rel):
    hp = place(karel, *rel)
    model = as_array(features_from_poses(karel, hp, CAM, MARKER))
    assert np.allclose(model, measured(karel, hp, CAM, MARKER), atol=1e-9, rtol=1e-9)


@settings(max_examples=50, deadline=None)
@given(karel_pose, relative, st.floats(0.1, 0.5), st.floats(-0.05, 0.05))
def test_model_is_exact_for_any_marker_height_and_back_offset(karel, rel, height, back):
    marker = replace(MARKER, centre_height_m=height, back_offset_m=back)
    hp = place(karel, *rel)
    # the planner's ranges allow a face seen nearly edge-on (bearing and heading both near 45°):
    # the model then rightly refuses; this test is about the faces the camera can see
    assume(viewing_angle(*relative_from_poses(karel, hp, CAM)) < math.radians(75))
    model = as_array(features_from_poses(karel, hp, CAM, marker))
    assert np.allclose(model, measured(karel, hp, CAM, marker), atol=1e-9, rtol=1e-9)


@settings(max_examples=150, deadline=None)
@given(st.floats(0.15, 1.0), st.floats(-0.8, 0.8), st.floats(-1.4, 1.4), st.floats(-0.05, 0.05))
def test_thesis_ratios_and_inversion(d, e, psi, back):
    marker = replace(MARKER, back_offset_m=back)
    dm, em = d - back * math.cos(psi), e + back * math.sin(psi)   # the marker's centre
    if dm * math.cos(psi) - em * math.sin(psi) <= 0:              # seen edge-on or from behind
        with pytest.raises(ValueError):
            features_from_relative(d, e, psi, CAM, marker)
        return
    f = features_from_relative(d, e, psi, CAM, marker)
    assert f.u_I / f.h_I == pytest.approx(em / marker.diag_v_m)
    assert f.l1 / f.l_I == pytest.approx((dm + marker.diag_h_m / 2 * math.sin(psi)) / (2 * dm))
    assert f.z == pytest.approx((f.h_I, f.u_I / f.h_I, f.l1 / f.l_I))
    assert invert_features(f, CAM, marker) == pytest.approx((d, e, psi), abs=1e-9)


def test_pitched_camera_is_only_approximate():
    """Documented in docs/vision.md: at 5° pitch h_I is off by up to ~2 px over the planner's domain."""
    cam = replace(CAM, pitch_deg=5.0)
    worst = 0.0
    for r in (0.2, 0.4, 0.6):
        for b in (-0.7, 0.0, 0.7):
            for psi in (-0.7, 0.0, 0.7):
                hp = place((0.0, 0.0, 0.0), r, b, psi, cam)
                err = as_array(features_from_poses((0, 0, 0), hp, cam, MARKER)) - measured((0, 0, 0), hp, cam, MARKER)
                worst = max(worst, float(np.abs(err).max()))
    assert 0.5 < worst < 3.0


def test_viewing_angle_and_invalid_depth():
    assert viewing_angle(0.5, 0.0, 0.0) == pytest.approx(0.0)
    # to the right and turned right (ψ < 0): its back faces the camera
    assert viewing_angle(0.4, 0.4, -math.pi / 4) == pytest.approx(0.0, abs=1e-12)
    assert viewing_angle(0.4, 0.4, math.pi / 4) == pytest.approx(math.pi / 2)
    with pytest.raises(ValueError):
        features_from_relative(-0.1, 0.0, 0.0, CAM, MARKER)
    with pytest.raises(ValueError):
        invert_features(MarkerFeatures(0.0, 0.0, 1.0, 1.0), CAM, MARKER)
