"""The true camera's impairments on real rendered frames: each one alone, with its configured magnitude."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from services.camera.exposure import Exposure, ScenePoses, _blend
from services.camera.impairments import FloorLook, gain_at, row_weights, tape_strips
from services.camera.raster import StandingView
from services.camera.render import draw_scene, render
from services.camera.scene import SHADES
from services.world.lens import TrueCamera
from services.world.truth import CameraTruth, load_truth, realize
from shared.geometry import compose
from shared.models import FloorGrid, Models

MODELS = Models()
IDEAL = TrueCamera.like(MODELS.camera)
CLEAN = CameraTruth(noise_std=0.0, blur_px=0.0)                  # every impairment off
WALL = [(1.0, 1.5, -2.0, 0.0, 3.0)]                               # its left edge x = 1, y = 0 is ahead of Karel
EDGE_Z = 0.6


def expose(truth: CameraTruth, poses, t0_ns: int = 0, samples: int = 5, seed: int = 1, obstacles=WALL,
           camera: TrueCamera = IDEAL) -> np.ndarray:
    return Exposure(MODELS, camera, truth, seed, obstacles, samples=samples, supersample=3).frame(poses, t0_ns, 1)


def turning(omega: float, karel=(0.0, 0.0, 0.0)):
    return lambda t_ns: ScenePoses((karel[0], karel[1], karel[2] + omega * t_ns * 1e-9))


def edge_u(karel, z: float = EDGE_Z) -> float:
    return float(IDEAL.project_world(karel, [[1.0, 0.0, z]])[0, 0])


def edge_profile(img: np.ndarray, row: int, u0: float, half: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """0..1 step across the wall's left edge along ``row`` (0 background, 1 the box)."""
    cols = np.arange(int(u0) - half, int(u0) + half + 1)
    prof = img[row, cols].astype(float)
    lo, hi = prof[:4].mean(), prof[-4:].mean()
    return cols, (prof - lo) / (hi - lo)


def spread(cols: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """(centroid, variance) of the step's derivative, px."""
    d = np.diff(p)
    c = 0.5 * (cols[1:] + cols[:-1])
    m = (d * c).sum() / d.sum()
    return m, (d * (c - m) ** 2).sum() / d.sum()


def test_motion_blur_spreads_an_edge_over_omega_f_exposure():
    omega, exposure_ms = 1.0, 40.0
    truth = replace(CLEAN, exposure_ms=exposure_ms)
    row = int(IDEAL.cy - IDEAL.fy * (EDGE_Z - IDEAL.height_m) / (1.0 - IDEAL.forward_m))
    still = expose(truth, turning(0.0))
    moving = expose(truth, turning(omega))
    _, var0 = spread(*edge_profile(still, row, edge_u((0, 0, 0))))
    start, end = edge_u((0, 0, 0)), edge_u((0, 0, omega * exposure_ms * 1e-3))
    centre, var1 = spread(*edge_profile(moving, row, (start + end) / 2))
    length = math.sqrt(12 * (var1 - var0))          # a box blur of length L has variance L²/12
    assert abs(end - start) == pytest.approx(IDEAL.fx * omega * exposure_ms * 1e-3, rel=0.1)   # ≈ ω·f·T
    assert length == pytest.approx(abs(end - start), rel=0.2)
    assert centre == pytest.approx((start + end) / 2, abs=0.3)


def test_rolling_shutter_skews_a_vertical_edge_while_turning():
    omega, readout_ms = 3.0, 30.0
    truth = replace(CLEAN, readout_ms=readout_ms)
    h = IDEAL.height_px

    def edge_rows(img):
        rows = np.arange(10, 231, 10)                             # above the horizon: no floor lines
        us = []
        for r in rows:
            z = IDEAL.height_m + (IDEAL.cy - r) / IDEAL.fy * (1.0 - IDEAL.forward_m)
            th = omega * r / h * readout_ms * 1e-3
            us.append(spread(*edge_profile(img, r, edge_u((0, 0, th), z)))[0])
        return rows, np.array(us)

    rows, us = edge_rows(expose(truth, turning(omega)))
    slope = np.polyfit(rows, us, 1)[0]
    expected = [edge_u((0, 0, omega * r / h * readout_ms * 1e-3), IDEAL.height_m) for r in (0, h)]
    assert slope == pytest.approx((expected[1] - expected[0]) / h, rel=0.15)
    assert abs(slope * h) > 10.0                                   # ≈ 12 px over the frame's height
    rows, us = edge_rows(expose(truth, turning(0.0)))
    assert abs(np.polyfit(rows, us, 1)[0] * h) < 0.2               # standing still: straight


def test_row_weights_are_the_rows_exposure_windows():
    t = np.linspace(0.0, 0.055, 5)
    w = row_weights(t, 0.0, 0.025, 0.030, 480)
    assert np.allclose(w.sum(axis=0), 1.0)
    mean_t = (w * t[:, None]).sum(axis=0)                         # each row's mean instant
    rows = np.arange(480)
    assert np.allclose(mean_t, rows / 480 * 0.030 + 0.0125, atol=2e-4)


def test_vignetting_darkens_the_corners_by_the_configured_fraction():
    poses = turning(0.0, (3.0, 2.0, 0.3))
    plain = expose(CLEAN, poses, samples=1, obstacles=[]).astype(float)
    dark = expose(replace(CLEAN, vignetting_frac=0.4), poses, samples=1, obstacles=[]).astype(float)
    for v, u in ((0, 0), (0, 639), (479, 0), (479, 639)):
        assert dark[v, u] / plain[v, u] == pytest.approx(0.6, abs=0.01)
    assert dark[240, 320] / plain[240, 320] == pytest.approx(1.0, abs=0.01)


def test_auto_gain_scales_the_mean_level_and_varies_slowly():
    truth = replace(CLEAN, gain_change_frac=0.2, gain_period_s=4.0)
    poses = turning(0.0, (3.0, 2.0, 0.3))
    frames = {t: expose(truth, poses, t0_ns=int(t * 1e9), samples=1, obstacles=[]).astype(float) for t in (0.0, 7.0)}
    plain = expose(CLEAN, poses, samples=1, obstacles=[]).astype(float)
    seed = Exposure(MODELS, IDEAL, truth, 1).gain_seed
    for t, img in frames.items():
        assert img.mean() / plain.mean() == pytest.approx(gain_at(t, 0.2, 4.0, seed), rel=0.01)
    g = np.array([gain_at(t, 0.2, 4.0, seed) for t in np.arange(0.0, 20000.0, 0.5)])
    assert g.std() == pytest.approx(0.2, rel=0.25)
    lag = lambda k: np.corrcoef(g[:-k], g[k:])[0, 1]               # noqa: E731  (k × 0.5 s)
    assert lag(1) > 0.8 and abs(lag(40)) < 0.3                     # 0.5 s vs 20 s, correlation time 4 s
    assert abs(frames[0.0].mean() - frames[7.0].mean()) > 1.0       # the level did change


def test_shadows_darken_the_floor_under_the_humanoid():
    karel = (3.0, 2.5, 0.0)
    hp = compose(karel, (0.6, 0.0, 0.0))
    look = FloorLook.build(MODELS.floor, 1, shadow_strength_frac=0.35)
    lit = render(karel, hp, models=MODELS, noise_std=0, look=look).astype(float)
    plain = render(karel, hp, models=MODELS, noise_std=0).astype(float)

    def patch(img, pt):
        u, v = np.round(IDEAL.project_world(karel, [pt])[0]).astype(int)
        return img[v - 2:v + 3, u - 2:u + 3].mean()

    near = [hp[0] - 0.01, hp[1], 0.0]                               # 1 cm behind the marker plane
    far = [hp[0] - 0.01, hp[1] + 0.35, 0.0]                         # 35 cm to the humanoid's left
    ratio = patch(lit, near) / patch(plain, near)
    assert 0.65 - 0.01 < ratio < 1 - 0.35 * 0.5
    assert patch(lit, far) / patch(plain, far) == pytest.approx(1.0, abs=0.01)


def test_floor_texture_is_fixed_to_the_floor_per_run():
    a = FloorLook.build(MODELS.floor, 1, floor_texture_grey=6.0)
    b = FloorLook.build(MODELS.floor, 2, floor_texture_grey=6.0)
    assert a.floor.texture.std() == pytest.approx(6.0, rel=0.01)
    karel = (3.5, 2.5, 0.0)
    img = render(karel, None, models=MODELS, noise_std=0, look=a).astype(float)
    floor = img[300:470, 20:620][np.abs(img[300:470, 20:620] - SHADES["floor"]) < 30]
    assert 2.0 < floor.std() < 10.0
    assert np.array_equal(img, render(karel, None, models=MODELS, noise_std=0, look=a))
    assert not np.array_equal(img, render(karel, None, models=MODELS, noise_std=0, look=b))


def test_tape_widths_vary_and_a_fraction_is_worn():
    grid = FloorGrid(x_min_m=0, x_max_m=100, y_min_m=0, y_max_m=100, spacing_m=1.0)
    tape = tape_strips(grid, 56, 186, width_std_m=0.003, wear_frac=0.15, seed=3)
    lines = len(grid.lines())
    whole, worn = tape.polys[:lines], tape.polys[lines:]
    widths = np.minimum(np.ptp(whole[:, :, 0], axis=1), np.ptp(whole[:, :, 1], axis=1))
    assert widths.mean() == pytest.approx(0.02, abs=0.001)
    assert widths.std() == pytest.approx(0.003, rel=0.2)
    length = lambda p: np.maximum(np.ptp(p[:, :, 0], axis=1), np.ptp(p[:, :, 1], axis=1)).sum()   # noqa: E731
    assert length(worn) / length(whole) == pytest.approx(0.15, abs=0.02)
    assert np.all((tape.shades[lines:] > 56) & (tape.shades[lines:] < 186))


def test_realistic_frames_are_deterministic_for_a_seed():
    truth = load_truth({"profile": "realistic"})
    real = realize(truth, 5)
    poses = lambda t: ScenePoses((3.0, 2.0, 0.5 + 0.5 * t * 1e-9), compose((3.0, 2.0, 0.5), (0.5, 0.0, 0.1)),  # noqa: E731
                                 0.01, 0.05)
    ex = Exposure(MODELS, real.camera, truth.camera, 5, WALL, samples=3, supersample=2)
    a, b = ex.frame(poses, 10**9, 7), ex.frame(poses, 10**9, 7)
    assert np.array_equal(a, b)
    other = Exposure(MODELS, realize(truth, 6).camera, truth.camera, 6, WALL, samples=3, supersample=2)
    assert np.mean(np.abs(a.astype(int) - other.frame(poses, 10**9, 7))) > 1.0


def test_a_still_scene_renders_once_and_matches_the_full_exposure():
    """No motion during the exposure: one render is taken, and it is the image the weighted instants give."""
    truth = replace(load_truth({"profile": "realistic"}).camera, noise_std=0.0)
    real = realize(load_truth({"profile": "realistic"}), 5)
    ex = Exposure(MODELS, real.camera, truth, 5, WALL, samples=3, supersample=1)
    human = compose((3.0, 2.0, 0.5), (0.5, 0.0, 0.1))
    drawn = []

    def counted(t_ns, karel=(3.0, 2.0, 0.5)):
        drawn.append(t_ns)
        return ScenePoses(karel, human, 0.01, 0.05)

    still = ex.frame(counted, 10**9)
    creeping = ex.frame(lambda t: ScenePoses((3.0, 2.0, 0.5 + 1e-12 * (t - 10**9)), human, 0.01, 0.05), 10**9)
    assert len(drawn) == 3                      # all instants are asked for, to see that nothing moved
    diff = np.abs(still.astype(int) - creeping)   # 0.03 px of motion: only aliased edge pixels may flip
    assert np.mean(diff > 1) < 0.002 and diff.mean() < 0.05
    moving = ex.frame(lambda t: ScenePoses((3.0, 2.0, 0.5 + 5e-9 * (t - 10**9)), human, 0.01, 0.05), 10**9)
    assert np.mean(np.abs(still.astype(int) - moving)) > 0.5     # 5 rad/s: the shortcut is not taken


def test_the_standing_view_gives_the_frames_a_full_render_gives():
    """While Karel stands the humanoid is painted over the kept view: every pixel as a full render has it."""
    real = realize(load_truth({"profile": "realistic"}), 5)
    look = FloorLook.build(MODELS.floor, 3, 0.003, 0.2, 6.0, 0.3)
    boxes = WALL + [(3.6, 3.9, 2.3, 2.6, 0.5)]
    rng = np.random.default_rng(4)
    hits = 0
    for _ in range(6):
        karel = (rng.uniform(2.0, 4.0), rng.uniform(1.0, 3.0), rng.uniform(-math.pi, math.pi))
        standing = StandingView()
        for k in range(4):                      # the humanoid walks, Karel stands
            human = compose(karel, (0.45 + 0.02 * k, rng.uniform(-0.15, 0.15), rng.uniform(-0.6, 0.6)))
            for mask in (k % 2 == 0, True):
                args = (karel, human, boxes, MODELS, real.camera, 2)
                kw = dict(sway_m=0.01 * k, roll_rad=0.03, tape=look.tape, mask=mask)
                full, kept = draw_scene(*args, **kw), draw_scene(*args, **kw, standing=standing)
                assert np.array_equal(full[0], kept[0])
                assert (full[1] is None and kept[1] is None) or np.array_equal(full[1], kept[1])
        hits += standing.hits
    assert hits >= 6 * 5          # the view is built on the second render and used for the rest


def test_the_blend_weighs_the_instants_only_where_they_differ():
    rng = np.random.default_rng(2)
    base = rng.integers(0, 256, (40, 30), dtype=np.uint8)
    images = [base.copy() for _ in range(3)]
    for k, img in enumerate(images):
        img[10:14, 5 + k:9 + k] = 200 - 40 * k                 # something moves in one box
    weights = rng.uniform(0.1, 1.0, (3, 40, 30)).astype(np.float32)
    weights /= weights.sum(axis=0)
    full = sum(img.astype(np.float32) * w for img, w in zip(images, weights))
    out = _blend(images, weights)
    assert np.allclose(out, full, atol=1e-4)
    assert np.array_equal(out[20:], base[20:].astype(np.float32))     # untouched rows are the image itself
    rows = weights[:, :, :1]                                             # per-row weights, as without a lens
    assert np.allclose(_blend(images, rows), sum(i.astype(np.float32) * w for i, w in zip(images, rows)), atol=1e-4)
