"""Floor-line detection on rendered frames: accuracy against the true grid, no false lines."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from services.camera.render import render
from services.vision.lines import (
    detect_floor_lines,
    line_from_floor_points,
    normalize_line,
    same_line,
    world_line_in_karel,
)
from services.vision.marker import detect_marker, exclusion_box
from shared.geometry import compose
from shared.models import Models

MODELS = Models()
CAM, GRID = MODELS.camera, MODELS.floor
OBSTACLES = [(2.0, 2.6, 0.0, 3.5), (3.8, 7.5, 2.4, 3.0), (1.0, 5.0, 4.8, 5.4)]
GATE_RHO, GATE_ALPHA = 0.05, math.radians(3)


def truth(karel):
    return [world_line_in_karel(beta, c, karel) for beta, c in GRID.lines()]


def nearest(lines, rho_alpha):
    """The true line nearest to a detection, and the (Δρ, Δα) to it (flip-aware)."""
    best, best_err = None, (math.inf, math.inf)
    for t in lines:
        for sign, shift in ((1, 0.0), (-1, math.pi)):
            dr = rho_alpha[0] - sign * t[0]
            da = math.remainder(rho_alpha[1] - t[1] - shift, 2 * math.pi)
            if abs(dr) / GATE_RHO + abs(da) / GATE_ALPHA < best_err[0] / GATE_RHO + best_err[1] / GATE_ALPHA:
                best, best_err = t, (abs(dr), abs(da))
    return best, best_err


def visible_length(karel, beta, c, max_range=1.5):
    """Metres of a grid line inside the image within max_range of the camera (occlusion ignored)."""
    s = np.linspace(GRID.y_min_m if beta == 0 else GRID.x_min_m, GRID.y_max_m if beta == 0 else GRID.x_max_m, 700)
    pts = np.column_stack([np.full_like(s, c), s]) if beta == 0 else np.column_stack([s, np.full_like(s, c)])
    x, y, th = karel
    d = pts - [x, y]
    pk = np.column_stack([d @ [math.cos(th), math.sin(th)], d @ [-math.sin(th), math.cos(th)], np.zeros(len(s))])
    pc = CAM.karel_to_camera(pk)
    ok = (pc[:, 2] > 0.05) & (np.hypot(pk[:, 0] - CAM.offset_m, pk[:, 1]) <= max_range)
    uv = CAM.camera_to_pixels(np.where(ok[:, None], pc, 1.0))
    ok &= (uv[:, 0] > 10) & (uv[:, 0] < CAM.width_px - 10) & (uv[:, 1] < CAM.height_px - 10)
    return ok.sum() * (s[1] - s[0])


def in_obstacle(x, y, margin=0.25):
    return any(o[0] - margin <= x <= o[1] + margin and o[2] - margin <= y <= o[3] + margin for o in OBSTACLES)


@pytest.fixture(scope="module")
def sweep():
    """Karel on the 10 m × 7 m grid (1 m cells, jittered, random headings); the humanoid
    ahead in every other frame, the three obstacles of the planner map present."""
    rng = np.random.default_rng(99)
    errors, false, expected, found, frames = [], [], 0, 0, 0
    for x in np.arange(0.5, 10.0, 1.0):
        for y in np.arange(0.5, 7.0, 1.0):
            karel = (x + rng.uniform(-0.4, 0.4), y + rng.uniform(-0.4, 0.4), rng.uniform(-math.pi, math.pi))
            if in_obstacle(karel[0], karel[1]):
                continue
            with_humanoid = frames % 2 == 0
            hp = compose(karel, (CAM.offset_m + rng.uniform(0.25, 0.55), rng.uniform(-0.2, 0.2),
                                 rng.uniform(-0.6, 0.6))) if with_humanoid else None
            frames += 1
            lines = detect_floor_lines(render(karel, hp, OBSTACLES, MODELS, rng=frames), CAM)
            tl = truth(karel)
            for ln in lines:
                _, (dr, da) = nearest(tl, ln.rho_alpha)
                if dr > GATE_RHO or da > GATE_ALPHA:
                    false.append((karel, ln))
                else:
                    errors.append((dr, da))
            if hp is None and not any(in_obstacle(*compose(karel, (d, 0.0, 0.0))[:2], 0.0) for d in (0.5, 1.0, 1.5)):
                for (beta, c), t in zip(GRID.lines(), tl, strict=True):
                    if visible_length(karel, beta, c) >= 0.5:
                        expected += 1
                        found += any(same_line(t, ln.rho_alpha, 0.03, math.radians(1)) for ln in lines)
    return {"frames": frames, "errors": np.array(errors), "false": false, "expected": expected, "found": found}


def test_lines_match_the_true_grid(sweep):
    e = sweep["errors"]
    med_rho, med_alpha = np.median(e[:, 0]), math.degrees(np.median(e[:, 1]))
    print(f"\nline sweep: {sweep['frames']} frames, {len(e)} lines, |Δρ| median {100 * med_rho:.3f} cm "
          f"p95 {100 * np.percentile(e[:, 0], 95):.3f} cm, |Δα| median {med_alpha:.4f}° "
          f"p95 {math.degrees(np.percentile(e[:, 1], 95)):.4f}°")
    assert len(e) >= 150
    assert med_rho <= 0.01 and med_alpha <= 0.5


def test_no_false_lines(sweep):
    assert sweep["false"] == []


def test_clearly_visible_lines_are_found(sweep):
    recall = sweep["found"] / sweep["expected"]
    print(f"\nrecall of lines with >= 0.5 m in view within 1.5 m: {sweep['found']}/{sweep['expected']}")
    assert sweep["expected"] >= 40 and recall >= 0.9


def test_rhombus_and_boxes_alone_give_no_lines():
    """Outside the grid, facing away from it: only the humanoid (marker low in view) and boxes."""
    rng = np.random.default_rng(3)
    for i in range(20):
        karel = (-3.0 + rng.uniform(-0.5, 0.5), -3.0 + rng.uniform(-0.5, 0.5), math.radians(225) + rng.uniform(-0.5, 0.5))
        hp = compose(karel, (CAM.offset_m + rng.uniform(0.2, 0.4), rng.uniform(-0.15, 0.15), rng.uniform(-0.6, 0.6)))
        box = compose(karel, (1.0, rng.uniform(-0.8, 0.8), 0.0))
        img = render(karel, hp, [(box[0] - 0.1, box[0] + 0.1, box[1] - 0.1, box[1] + 0.1)], MODELS, rng=i)
        assert detect_floor_lines(img, CAM) == []


def test_exclusion_box_and_bgr_input():
    karel = (3.3, 1.4, math.radians(60))
    hp = compose(karel, (CAM.offset_m + 0.35, 0.0, 0.2))
    img = render(karel, hp, None, MODELS, rng=4)
    det = detect_marker(img, CAM, MODELS.marker)
    box = exclusion_box(det, CAM, MODELS.marker, MODELS.humanoid)
    plain = detect_floor_lines(img, CAM)
    masked = detect_floor_lines(img, CAM, exclude=[box])
    assert detect_floor_lines(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), CAM) == plain
    tl = truth(karel)
    assert masked and all(nearest(tl, ln.rho_alpha)[1][0] < 0.01 for ln in masked)
    everything = detect_floor_lines(img, CAM, exclude=[(0, 0, CAM.width_px, CAM.height_px)])
    assert plain and everything == []


def test_line_helpers():
    assert normalize_line(-1.0, 0.25) == pytest.approx((1.0, 0.25 - math.pi))
    # Karel at (2, 3) facing +y: the world line x = 5 lies 3 m to its right
    assert world_line_in_karel(0.0, 5.0, (2.0, 3.0, math.pi / 2)) == pytest.approx((3.0, -math.pi / 2))
    assert line_from_floor_points(np.array([1.0, -1.0]), np.array([1.0, 1.0])) == pytest.approx((1.0, 0.0))
    assert same_line((0.01, 0.3), (0.01, 0.3 - math.pi), 0.03, 0.01)   # the flip through ρ = 0
    assert not same_line((1.0, 0.3), (1.2, 0.3), 0.05, 0.01)


def test_blurred_noisier_frames_still_meet_the_accuracy():
    """Gaussian blur σ = 1 px and grey noise σ = 6 on top of the renderer."""
    rng = np.random.default_rng(12)
    errors = []
    for i in range(25):
        karel = (rng.uniform(0.3, 9.7), rng.uniform(0.3, 6.7), rng.uniform(-math.pi, math.pi))
        img = cv2.GaussianBlur(render(karel, None, None, MODELS, rng=i, noise_std=6.0), (0, 0), 1.0)
        tl = truth(karel)
        for ln in detect_floor_lines(img, CAM):
            _, err = nearest(tl, ln.rho_alpha)
            assert err[0] <= GATE_RHO and err[1] <= GATE_ALPHA
            errors.append(err)
    e = np.array(errors)
    assert len(e) >= 50
    assert np.median(e[:, 0]) <= 0.01 and np.median(e[:, 1]) <= math.radians(0.5)
