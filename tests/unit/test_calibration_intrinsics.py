"""Lens calibration on rendered photos of planar targets with a known, distorted camera."""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from calibration import CalibrationError
from calibration.intrinsics import Target, calibrate
from services.world.lens import TrueCamera

LENS = TrueCamera(width_px=640, height_px=480, fx=520.0, fy=520.0, cx=327.4, cy=236.8,
                  k1=-0.28, k2=0.11, p1=0.0012, p2=-0.0008)
CHESS = Target("chessboard", 9, 6, 0.025)       # 10x7 squares of 25 mm
CIRCLES = Target("acircles", 4, 11, 0.015)      # centres 30 mm apart in a row
CHARUCO = Target("charuco", 8, 6, 0.03)          # 8x6 squares of 30 mm, 22.5 mm markers
TEXELS_PER_SQUARE = 60                           # the printed board's raster (square edges on texel edges)


# --- a small target renderer: inverse mapping through the true lens, supersampled ------------------
def _rot(ax: float, ay: float, az: float) -> np.ndarray:
    rx = cv2.Rodrigues(np.array([ax, 0.0, 0.0]))[0]
    ry = cv2.Rodrigues(np.array([0.0, ay, 0.0]))[0]
    rz = cv2.Rodrigues(np.array([0.0, 0.0, az]))[0]
    return rz @ ry @ rx


def _shade(target: Target, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Grey level of the printed target at target-plane points (m); paper white, ink dark."""
    s = target.spacing_m
    out = np.full(x.shape, 90.0)                      # the table behind the paper
    if target.pattern == "chessboard":
        # squares from -s..cols*s (cols+1 squares) with a one-square white margin
        inside = (x > -2 * s) & (x < (target.cols + 1) * s) & (y > -2 * s) & (y < (target.rows + 1) * s)
        out[inside] = 225.0
        sq = (x > -s) & (x < target.cols * s) & (y > -s) & (y < target.rows * s)
        black = ((np.floor(x / s) + np.floor(y / s)) % 2 == 0) & sq
        out[black] = 25.0
        return out
    if target.pattern == "charuco":
        # the board as OpenCV draws it (origin at its top-left corner, x right, y down), a white margin
        board = _charuco_raster(target)
        inside = (x > -s) & (x < (target.cols + 1) * s) & (y > -s) & (y < (target.rows + 1) * s)
        out[inside] = 225.0
        j, i = np.floor(x / s * TEXELS_PER_SQUARE), np.floor(y / s * TEXELS_PER_SQUARE)
        on = (j >= 0) & (j < board.shape[1]) & (i >= 0) & (i < board.shape[0])
        out[on] = np.where(board[i[on].astype(int), j[on].astype(int)] > 127, 225.0, 25.0)
        return out
    w, h = (2 * target.cols - 1) * s, (target.rows - 1) * s
    inside = (x > -2 * s) & (x < w + 2 * s) & (y > -2 * s) & (y < h + 2 * s)
    out[inside] = 225.0
    r = 0.6 * s          # dots at ((2j + i % 2) s, i s): a point can only be in the nearest dot of the rows round it
    below = np.floor(y / s)
    for i in (below, below + 1):
        off = np.mod(i, 2) * s
        j = np.round((x - off) / (2 * s))
        hit = (i >= 0) & (i < target.rows) & (j >= 0) & (j < target.cols)
        out[hit & ((x - (2 * j * s + off)) ** 2 + (y - i * s) ** 2 < r * r)] = 25.0
    return out


@functools.lru_cache(maxsize=2)
def _charuco_raster(target: Target) -> np.ndarray:
    size = (target.cols * TEXELS_PER_SQUARE, target.rows * TEXELS_PER_SQUARE)
    return target.charuco_board().generateImage(size, marginSize=0, borderBits=1)


@functools.lru_cache(maxsize=4)
def _rays(lens: TrueCamera, ss: int) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted rays (x, y, 1) through the centres of the ss×ss sub-pixels of every pixel."""
    w, h = lens.width_px, lens.height_px
    u, v = np.meshgrid((np.arange(w * ss) + 0.5) / ss - 0.5, (np.arange(h * ss) + 0.5) / ss - 0.5)
    ideal = lens.ideal_pixels_of(np.column_stack([u.ravel(), v.ravel()]), iterations=30)
    return (ideal[:, 0] - lens.cx) / lens.fx, (ideal[:, 1] - lens.cy) / lens.fy


def render_target(lens: TrueCamera, target: Target, R: np.ndarray, t: np.ndarray, rng: np.random.Generator,
                  ss: int = 4, blur: float = 0.8, noise: float = 2.0) -> np.ndarray:
    """Photo of ``target`` (plane z = 0 in its frame, p_C = R p_T + t) through ``lens``."""
    w, h = lens.width_px, lens.height_px
    xn, yn = _rays(lens, ss)
    tt = R.T @ t                                       # camera centre in the target frame is −tt
    # ray d = (xn, yn, 1) in the target frame: R^T d; it meets z_T = 0 at lam = tt_z / (R^T d)_z
    dz = xn * R[0, 2] + yn * R[1, 2] + R[2, 2]
    lam = tt[2] / dz
    px = lam * (xn * R[0, 0] + yn * R[1, 0] + R[2, 0]) - tt[0]
    py = lam * (xn * R[0, 1] + yn * R[1, 1] + R[2, 1]) - tt[1]
    pts = (px, py)
    img = _shade(target, pts[0], pts[1]).reshape(h * ss, w * ss).astype(np.float32)
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _visible(lens: TrueCamera, target: Target, R, t, margin: float = 25.0) -> bool:
    s = target.spacing_m
    pts = target.object_points()
    lo, hi = pts.min(axis=0) - 1.5 * s, pts.max(axis=0) + 1.5 * s
    corners = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]])
    pc = corners @ R.T + t
    if np.any(pc[:, 2] < 0.1):
        return False
    uv = lens.camera_to_pixels(pc)
    return bool(np.all((uv[:, 0] > margin) & (uv[:, 0] < lens.width_px - margin)
                       & (uv[:, 1] > margin) & (uv[:, 1] < lens.height_px - margin)))


def view_poses(lens: TrueCamera, target: Target, n: int, rng: np.random.Generator, tilt_deg: float = 35.0):
    """n random, fully visible poses: tilted up to ``tilt_deg`` about x and y, anywhere in the image."""
    centre = target.object_points().mean(axis=0)
    out = []
    while len(out) < n:
        R = _rot(math.radians(rng.uniform(-tilt_deg, tilt_deg)), math.radians(rng.uniform(-tilt_deg, tilt_deg)),
                 math.radians(rng.uniform(-20, 20)))
        z = rng.uniform(0.24, 0.38)
        aim = np.array([rng.uniform(-0.25, 0.25) * z, rng.uniform(-0.2, 0.2) * z, z])
        t = aim - R @ centre
        if _visible(lens, target, R, t):
            out.append((R, t))
    return out


def photos(lens, target, n, seed, tilt_deg=40.0):
    rng = np.random.default_rng(seed)
    return [render_target(lens, target, R, t, rng) for R, t in view_poses(lens, target, n, rng, tilt_deg)]


def field_rms_px(true: TrueCamera, est: TrueCamera, n: int = 17) -> float:
    """RMS over the image of where the two cameras put the same ray (intrinsics and distortion together)."""
    u, v = np.meshgrid(np.linspace(0, true.width_px - 1, n), np.linspace(0, true.height_px - 1, n))
    ideal = true.ideal_pixels_of(np.column_stack([u.ravel(), v.ravel()]), iterations=30)
    rays = np.column_stack([(ideal[:, 0] - true.cx) / true.fx, (ideal[:, 1] - true.cy) / true.fy,
                            np.ones(len(ideal))])
    diff = true.camera_to_pixels(rays) - est.camera_to_pixels(rays)
    return float(np.sqrt(np.mean(np.sum(diff ** 2, axis=1))))


def _as_lens(res) -> TrueCamera:
    k1, k2, p1, p2, k3 = res.dist
    return replace(LENS, fx=res.focal_px, fy=res.focal_px, cx=res.cu_px, cy=res.cv_px,
                   k1=k1, k2=k2, p1=p1, p2=p2, k3=k3)


@pytest.fixture(scope="module")
def chess_photos():
    return photos(LENS, CHESS, 24, seed=3)


def test_renderer_puts_corners_where_the_lens_projects_them():
    rng = np.random.default_rng(0)
    (R, t), = view_poses(LENS, CHESS, 1, rng)
    img = render_target(LENS, CHESS, R, t, rng, noise=0.0)
    ok, corners = cv2.findChessboardCornersSB(img, (CHESS.cols, CHESS.rows), flags=cv2.CALIB_CB_ACCURACY)
    assert ok
    truth = LENS.camera_to_pixels(CHESS.object_points() @ R.T + t)
    found = corners.reshape(-1, 2)
    if np.linalg.norm(found[0] - truth[0]) > np.linalg.norm(found[-1] - truth[0]):
        found = found[::-1]                            # the detector may number the board from either end
    err = np.linalg.norm(found - truth, axis=1)
    assert np.median(err) < 0.1 and err.max() < 0.3


def test_chessboard_recovers_lens(chess_photos):
    res = calibrate(chess_photos, CHESS)
    print(res.report())
    assert abs(res.focal_px / LENS.fx - 1) < 0.005
    assert abs(res.cu_px - LENS.cx) < 0.3 and abs(res.cv_px - LENS.cy) < 0.3
    assert res.rms_px < 0.3
    assert field_rms_px(LENS, _as_lens(res)) < 0.5     # whole image, corners included (extrapolated)
    assert len(res.per_view_px) == len(chess_photos) and not res.missing
    snippet = res.snippet()
    assert "[model.camera]" in snippet and "focal_px" in snippet and "k2" in snippet


def test_target_missing_in_some_images_is_listed_and_skipped(chess_photos):
    blank = np.full((480, 640), 128, np.uint8)
    imgs = list(chess_photos[:8]) + [blank]
    res = calibrate(imgs, CHESS, names=[f"v{i}.png" for i in range(len(imgs))])
    assert res.missing == ["v8.png"]
    assert len(res.used) == 8


def test_too_few_views_is_an_error(chess_photos):
    blank = np.full((480, 640), 128, np.uint8)
    with pytest.raises(CalibrationError, match=r"only 3 usable.*not found in: b0, b1"):
        calibrate(list(chess_photos[:3]) + [blank, blank], CHESS, names=["a", "b", "c", "b0", "b1"])


def test_no_target_anywhere_is_an_error():
    blank = np.full((480, 640), 128, np.uint8)
    with pytest.raises(CalibrationError, match="only 0 usable"):
        calibrate([blank] * 6, CHESS)


def test_views_all_at_one_angle_are_degenerate():
    imgs = photos(LENS, CHESS, 8, seed=5, tilt_deg=2.0)
    with pytest.raises(CalibrationError, match="degenerate|poorly conditioned"):
        calibrate(imgs, CHESS)


def test_unreadable_file_is_an_error(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    with pytest.raises(CalibrationError, match="not a readable image"):
        calibrate([bad], CHESS)
    with pytest.raises(CalibrationError, match="no such file"):
        calibrate([tmp_path / "missing.png"], CHESS)


def test_asymmetric_circles_recover_lens():
    imgs = photos(LENS, CIRCLES, 14, seed=11)
    res = calibrate(imgs, CIRCLES)
    print(res.report())
    assert abs(res.focal_px / LENS.fx - 1) < 0.005
    assert abs(res.cu_px - LENS.cx) < 0.5 and abs(res.cv_px - LENS.cy) < 0.5
    assert field_rms_px(LENS, _as_lens(res)) < 0.5


def test_charuco_board_recovers_lens():
    """A ChArUco board, drawn by OpenCV and photographed through the lens (partial views are fine).

    Its corners sit a few pixels from the markers' edges, which limits their
    refinement: 0.17 px RMS against the chessboard's 0.06, and the principal
    point within a pixel rather than 0.3 px, and (the board seen less far into
    the image's corners) the whole-image field within 1.5 px rather than 0.5."""
    imgs = photos(LENS, CHARUCO, 24, seed=13)
    res = calibrate(imgs, CHARUCO)
    print(res.report())
    assert not res.missing
    assert abs(res.focal_px / LENS.fx - 1) < 0.005
    assert abs(res.cu_px - LENS.cx) < 1.0 and abs(res.cv_px - LENS.cy) < 1.0
    assert res.rms_px < 0.25
    assert field_rms_px(LENS, _as_lens(res)) < 1.5
