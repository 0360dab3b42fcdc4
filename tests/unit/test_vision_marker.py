"""Marker detection on rendered frames: accuracy over the planner's domain, and no wrong markers."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from services.camera.render import render, world_to_camera
from services.camera.scene import marker_points_world
from services.vision.features import features_from_poses, relative_from_poses, viewing_angle
from services.vision.marker import detect_marker, exclusion_box
from shared.geometry import compose
from shared.models import Models

MODELS = Models()
CAM, MARKER = MODELS.camera, MODELS.marker
OBSTACLES = [(2.0, 2.6, 0.0, 3.5), (3.8, 7.5, 2.4, 3.0), (1.0, 5.0, 4.8, 5.4)]
MAX_VIEW = math.radians(60)


def place(karel, r, bearing, psi):
    """Humanoid at camera distance r (m), bearing (rad, + right), relative heading psi (rad)."""
    return compose(karel, (CAM.offset_m + r * math.cos(bearing), -r * math.sin(bearing), psi))


def true_points(karel, humanoid) -> np.ndarray:
    r, t = world_to_camera(karel, CAM)
    pts_c = marker_points_world(humanoid, MARKER) @ r.T + t
    return CAM.camera_to_pixels(pts_c) if np.all(pts_c[:, 2] > 0.05) else np.full((5, 2), np.nan)


def _domain_poses(rng):
    """Planner domain (§7): camera–marker distance 0.2–0.6 m, bearing and relative heading within ±45°.

    A jittered 5 × 7 × 7 grid (distance, bearing, heading) plus 150 uniform
    random draws: (r, bearing, psi) triples.
    """
    for r in np.linspace(0.2, 0.6, 5):
        for b in np.radians(np.arange(-45, 46, 15)):
            for psi in np.radians(np.arange(-45, 46, 15)):
                j = rng.uniform(-1, 1, 3) * [0.02, math.radians(3), math.radians(3)]
                yield (float(np.clip(r + j[0], 0.2, 0.6)), float(np.clip(b + j[1], -math.pi / 4, math.pi / 4)),
                       float(np.clip(psi + j[2], -math.pi / 4, math.pi / 4)))
    for _ in range(150):
        yield rng.uniform(0.2, 0.6), rng.uniform(-math.pi / 4, math.pi / 4), rng.uniform(-math.pi / 4, math.pi / 4)


@pytest.fixture(scope="module")
def sweep():
    """Detections over the planner domain, Karel at random places and headings on the floor grid.

    Poses whose marker face is seen more than 60° off its normal are left
    out and counted.
    """
    rng = np.random.default_rng(2024)
    errors, missed, excluded, n = [], [], 0, 0
    for r, b, psi in list(_domain_poses(rng)):
        karel = (rng.uniform(0.5, 9.5), rng.uniform(0.5, 6.5), rng.uniform(-math.pi, math.pi))
        hp = place(karel, r, b, psi)
        if viewing_angle(*relative_from_poses(karel, hp, CAM)) > MAX_VIEW:
            excluded += 1
            continue
        n += 1
        det = detect_marker(render(karel, hp, models=MODELS, rng=n), CAM, MARKER)
        if det is None:
            missed.append((r, b, psi))
            continue
        f = features_from_poses(karel, hp, CAM, MARKER)
        g = det.features
        errors.append([g.h_I - f.h_I, g.u_I - f.u_I, g.l1 - f.l1, g.l2 - f.l2])
    return {"n": n, "excluded": excluded, "missed": missed, "errors": np.abs(np.array(errors))}


def test_detection_rate_over_the_planner_domain(sweep):
    rate = 1.0 - len(sweep["missed"]) / sweep["n"]
    print(f"\nmarker sweep: {sweep['n']} frames, {sweep['excluded']} poses excluded (> 60° off normal), "
          f"detected {rate:.1%}, missed {sweep['missed']}")
    assert sweep["n"] >= 300
    assert 0 < sweep["excluded"] <= 0.2 * (sweep["n"] + sweep["excluded"])
    assert rate >= 0.99


def test_features_match_the_model(sweep):
    e = sweep["errors"]
    med, worst = np.median(e, axis=0), e.max(axis=0)
    print(f"\n|error| px (h_I, u_I, l1, l2): median {np.round(med, 3)}, max {np.round(worst, 3)}")
    assert np.all(med <= 1.0)
    assert np.all(worst <= 3.0)


def test_cut_by_the_border_or_absent_gives_none_never_a_wrong_marker():
    rng = np.random.default_rng(5)
    seen = {"inside": 0, "cut": 0, "outside": 0}
    for i in range(150):
        karel = (rng.uniform(1, 9), rng.uniform(1, 6), rng.uniform(-math.pi, math.pi))
        b = rng.choice([-1, 1]) * rng.uniform(0.75, 1.25)        # around the image's side borders
        hp = place(karel, rng.uniform(0.2, 0.7), b, -0.5 * b + rng.uniform(-0.3, 0.3))
        uv = true_points(karel, hp)[:4]
        if np.any(np.isnan(uv)):
            continue
        inside = (uv[:, 0] >= 0) & (uv[:, 0] <= CAM.width_px - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= CAM.height_px - 1)
        kind = "inside" if inside.all() else ("outside" if not inside.any() else "cut")
        seen[kind] += 1
        det = detect_marker(render(karel, hp, models=MODELS, rng=i), CAM, MARKER)
        if kind != "inside":
            assert det is None, f"{kind} marker reported at {det}"
        elif det is not None:
            assert np.abs(det.points()[:4] - uv).max() < 3.0
    assert seen["cut"] >= 20 and seen["outside"] >= 10 and seen["inside"] >= 20


def test_no_marker_in_frames_without_humanoid():
    rng = np.random.default_rng(6)
    for i in range(60):
        karel = (rng.uniform(0.3, 7.2), rng.uniform(0.3, 6.7), rng.uniform(-math.pi, math.pi))
        assert detect_marker(render(karel, None, OBSTACLES, MODELS, rng=i), CAM, MARKER) is None


def test_marker_seen_from_the_front_or_edge_on_is_rejected():
    karel = (4.0, 4.0, 0.0)
    for psi in (math.pi, math.radians(88), math.radians(-89)):
        hp = place(karel, 0.4, 0.0, psi)
        assert detect_marker(render(karel, hp, models=MODELS, rng=1), CAM, MARKER) is None


def test_partly_occluded_marker_is_rejected_or_right():
    rng = np.random.default_rng(8)
    outcomes = {"none": 0, "right": 0}
    for i in range(60):
        karel = (rng.uniform(1, 9), rng.uniform(1, 6), rng.uniform(-math.pi, math.pi))
        hp = place(karel, 0.5, rng.uniform(-0.3, 0.3), rng.uniform(-0.4, 0.4))
        # a thin post halfway, shifted across the line of sight
        mid = compose(karel, (CAM.offset_m + 0.25, rng.uniform(-0.06, 0.06), 0.0))
        post = [(mid[0] - 0.01, mid[0] + 0.01, mid[1] - 0.01, mid[1] + 0.01, 1.0)]
        det = detect_marker(render(karel, hp, post, MODELS, rng=i), CAM, MARKER)
        if det is None:
            outcomes["none"] += 1
        else:
            assert np.abs(det.points() - true_points(karel, hp)).max() < 3.0
            outcomes["right"] += 1
    assert outcomes["none"] > 0 and outcomes["right"] > 0


def test_bgr_input_and_exclusion_box():
    karel = (3.0, 3.0, 0.3)
    hp = place(karel, 0.45, 0.2, 0.1)
    grey = render(karel, hp, models=MODELS, rng=2)
    det = detect_marker(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), CAM, MARKER)
    assert det is not None and det == detect_marker(grey, CAM, MARKER)
    u0, v0, u1, v1 = exclusion_box(det, CAM, MARKER, MODELS.humanoid)
    dark = grey < 120                      # the body and the rhombus (no lines up there)
    rows, cols = np.nonzero(dark[: CAM.height_px - 1])
    body = (cols > 0.5 * (u0 + u1) - 200) & (cols < 0.5 * (u0 + u1) + 200) & (rows < 400)
    assert np.mean((cols[body] >= u0) & (cols[body] <= u1) & (rows[body] >= v0) & (rows[body] <= v1)) > 0.9


def test_blurred_noisier_frames_still_meet_the_accuracy():
    """A real lens blurs: Gaussian blur σ = 1 px and grey noise σ = 6 on top of the renderer."""
    rng = np.random.default_rng(11)
    errors, missed, n = [], 0, 0
    for r, b, psi in list(_domain_poses(rng))[::4]:
        karel = (rng.uniform(0.5, 9.5), rng.uniform(0.5, 6.5), rng.uniform(-math.pi, math.pi))
        hp = place(karel, r, b, psi)
        if viewing_angle(*relative_from_poses(karel, hp, CAM)) > MAX_VIEW:
            continue
        n += 1
        img = cv2.GaussianBlur(render(karel, hp, models=MODELS, rng=n, noise_std=6.0), (0, 0), 1.0)
        det = detect_marker(img, CAM, MARKER)
        if det is None:
            missed += 1
            continue
        f, g = features_from_poses(karel, hp, CAM, MARKER), det.features
        errors.append(np.abs([g.h_I - f.h_I, g.u_I - f.u_I, g.l1 - f.l1, g.l2 - f.l2]))
    assert n >= 70 and missed <= 0.01 * n
    assert np.all(np.median(errors, axis=0) <= 1.0) and np.all(np.max(errors, axis=0) <= 3.0)
