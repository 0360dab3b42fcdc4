"""Lens calibration from photos of a planar target (OpenCV's calibrateCamera).

One focal length (``CALIB_FIX_ASPECT_RATIO`` with fx/fy = 1, as
:class:`shared.models.CameraModel` has a single ``focal_px``), the principal
point and OpenCV's distortion (k1, k2, p1, p2 and, on request, k3).

Targets (``grid`` = (cols, rows) of *detected points*, ``spacing_m``):

* ``chessboard``: the inner corners, (cols, rows) = squares − 1 each way;
  spacing = the square's side.
* ``acircles``: OpenCV's asymmetric circle grid, (cols, rows) = circles per
  row and number of rows (e.g. 4x11); point (i, j) (row i, column j) lies at
  ((2j + i mod 2)·s, i·s), so s is *half* the distance between two circle
  centres of a row (OpenCV's sample convention).
* ``charuco``: a ChArUco board of (cols, rows) *squares*, square side =
  spacing, markers ``marker_m`` (default 0.75·spacing) from ``dictionary``.

Bad input raises :class:`calibration.CalibrationError`: unreadable files, too
few views with the target, a degenerate set of views (all at about one
angle) or a poorly conditioned result. Images without the target are listed
in the result and skipped while enough remain.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from calibration import CalibrationError, toml_snippet

PATTERNS = ("chessboard", "acircles", "charuco")
MIN_VIEWS = 5
MIN_TILT_SPREAD_DEG = 15.0     # the target's normals must spread at least this much (max pairwise angle)
MAX_REL_STD_F = 0.01           # reject if std(f)/f exceeds this ...
MAX_STD_C_PX = 5.0             # ... or std(cx), std(cy) exceeds this (pixels)
#: the [model.camera] keys this calibration gives (its snippet's, in order)
LENS_KEYS = ("width_px", "height_px", "focal_px", "cu_px", "cv_px", "k1", "k2", "p1", "p2", "k3")


@dataclass(frozen=True)
class Target:
    pattern: str
    cols: int
    rows: int
    spacing_m: float
    marker_m: float = 0.0                 # ChArUco only (0: 0.75·spacing)
    dictionary: str = "DICT_5X5_100"     # ChArUco only

    def validate(self) -> None:
        if self.pattern not in PATTERNS:
            raise CalibrationError(f"unknown pattern {self.pattern!r} (known: {', '.join(PATTERNS)})")
        if self.cols < 2 or self.rows < 2:
            raise CalibrationError(f"grid {self.cols}x{self.rows} too small (need at least 2x2)")
        if not self.spacing_m > 0:
            raise CalibrationError("spacing must be positive")

    def object_points(self) -> np.ndarray:
        """(N,3) target points in the detector's order (chessboard, acircles), z = 0."""
        s = self.spacing_m
        if self.pattern == "acircles":
            pts = [((2 * j + i % 2) * s, i * s, 0.0) for i in range(self.rows) for j in range(self.cols)]
        else:
            pts = [(j * s, i * s, 0.0) for i in range(self.rows) for j in range(self.cols)]
        return np.array(pts, np.float64)

    def charuco_board(self):
        if not hasattr(cv2, "aruco") or not hasattr(cv2.aruco, "CharucoBoard"):
            raise CalibrationError("this OpenCV build has no cv2.aruco.CharucoBoard; use chessboard or acircles")
        if not hasattr(cv2.aruco, self.dictionary):
            raise CalibrationError(f"unknown ArUco dictionary {self.dictionary!r}")
        dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        marker = self.marker_m or 0.75 * self.spacing_m
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.spacing_m, marker, dic)


@dataclass
class IntrinsicsResult:
    focal_px: float
    cu_px: float
    cv_px: float
    dist: np.ndarray                     # k1, k2, p1, p2, k3
    rms_px: float
    image_size: tuple[int, int]          # (width, height)
    used: list[str]
    per_view_px: list[float]
    missing: list[str] = field(default_factory=list)
    std_focal_px: float = 0.0
    std_c_px: tuple[float, float] = (0.0, 0.0)
    tilt_spread_deg: float = 0.0
    rvecs: list[np.ndarray] = field(default_factory=list)
    tvecs: list[np.ndarray] = field(default_factory=list)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.focal_px, 0, self.cu_px], [0, self.focal_px, self.cv_px], [0, 0, 1.0]])

    def camera_values(self) -> dict:
        values = (int(self.image_size[0]), int(self.image_size[1]), self.focal_px, self.cu_px, self.cv_px,
                  *(float(v) for v in self.dist))
        return dict(zip(LENS_KEYS, values, strict=True))

    def snippet(self) -> str:
        return toml_snippet(self.camera_values(),
                            f"tandem calibrate intrinsics: {len(self.used)} views, RMS {self.rms_px:.3f} px")

    def report(self) -> str:
        k1, k2, p1, p2, k3 = self.dist
        out = [f"views used: {len(self.used)}" + (f"  (target not found in {len(self.missing)}: "
                                                  f"{', '.join(self.missing)})" if self.missing else ""),
               f"image size: {self.image_size[0]}x{self.image_size[1]}",
               f"f  = {self.focal_px:.3f} px  (std {self.std_focal_px:.3f})",
               f"cx = {self.cu_px:.3f} px  (std {self.std_c_px[0]:.3f})",
               f"cy = {self.cv_px:.3f} px  (std {self.std_c_px[1]:.3f})",
               f"k1 = {k1:.6f}  k2 = {k2:.6f}  p1 = {p1:.6f}  p2 = {p2:.6f}  k3 = {k3:.6f}",
               f"RMS reprojection error: {self.rms_px:.3f} px",
               f"spread of the target's tilt: {self.tilt_spread_deg:.1f} deg",
               "per image:"]
        out += [f"  {name}: {err:.3f} px" for name, err in zip(self.used, self.per_view_px)]
        return "\n".join(out)


def read_gray(path: str | Path) -> np.ndarray:
    p = Path(path)
    if not p.is_file():
        raise CalibrationError(f"{p}: no such file")
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise CalibrationError(f"{p}: not a readable image")
    return img


def _gray(img: np.ndarray) -> np.ndarray:
    img = np.asarray(img)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    return img


def detect(img: np.ndarray, target: Target) -> tuple[np.ndarray, np.ndarray] | None:
    """(object points (N,3), image points (N,2)) of the target in ``img``, or None if not found."""
    gray = _gray(img)
    size = (target.cols, target.rows)
    if target.pattern == "chessboard":
        # the sector-based detector finds the board; the classic gradient refinement then measured
        # 25 % more accurate on rendered boards (0.076 vs 0.10 px RMS)
        ok, corners = cv2.findChessboardCornersSB(gray, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE
                                                  | cv2.CALIB_CB_EXHAUSTIVE)
        if not ok:
            ok, corners = cv2.findChessboardCorners(gray, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                                    | cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not ok:
                return None
        corners = cv2.cornerSubPix(gray, corners.astype(np.float32), (5, 5), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4))
        return target.object_points(), corners.reshape(-1, 2).astype(np.float64)
    if target.pattern == "acircles":
        # dark circles on white (the printed target); try the inverted image too
        for g in (gray, 255 - gray):
            ok, centres = cv2.findCirclesGrid(g, size, flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
            if ok:
                return target.object_points(), centres.reshape(-1, 2).astype(np.float64)
        return None
    board = target.charuco_board()
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if ids is None or len(ids) < 6:
        return None
    obj = np.asarray(board.getChessboardCorners(), np.float64).reshape(-1, 3)[ids.ravel()]
    corners = cv2.cornerSubPix(gray, corners.astype(np.float32), (3, 3), (-1, -1),      # a marker is near
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4))
    return obj, corners.reshape(-1, 2).astype(np.float64)


def _tilt_spread_deg(rvecs: Sequence[np.ndarray]) -> float:
    """Largest angle between the target's normals over the views (degrees)."""
    normals = np.array([cv2.Rodrigues(np.asarray(r, np.float64))[0][:, 2] for r in rvecs])
    cos = np.clip(np.abs(normals @ normals.T), -1.0, 1.0)   # the sign of a normal does not matter
    return float(math.degrees(math.acos(cos.min())))


def calibrate(images: Sequence[np.ndarray] | Sequence[str | Path], target: Target, *,
              names: Sequence[str] | None = None, k3: bool = False,
              min_views: int = MIN_VIEWS, min_tilt_spread_deg: float = MIN_TILT_SPREAD_DEG
              ) -> IntrinsicsResult:
    """Calibrate from ``images`` (arrays or file paths) of ``target``.

    ``k3``: estimate the sixth-order radial term too (else k3 = 0). Raises
    CalibrationError for unreadable files, fewer than ``min_views`` usable
    views, views all at one angle, or a poorly determined result.
    """
    target.validate()
    if names is None:
        names = [str(im) if isinstance(im, (str, Path)) else f"image {i}" for i, im in enumerate(images)]
    names = list(names)
    if len(names) != len(images):
        raise CalibrationError("one name per image")
    obj_pts, img_pts, used, missing = [], [], [], []
    size = None
    for name, im in zip(names, images):
        gray = read_gray(im) if isinstance(im, (str, Path)) else _gray(im)
        s = (gray.shape[1], gray.shape[0])
        if size is None:
            size = s
        elif s != size:
            raise CalibrationError(f"{name}: image size {s[0]}x{s[1]} differs from the first image's "
                                   f"{size[0]}x{size[1]} (one camera, one resolution)")
        found = detect(gray, target)
        if found is None:
            missing.append(name)
            continue
        obj_pts.append(found[0].astype(np.float32))
        img_pts.append(found[1].astype(np.float32))
        used.append(name)
    if size is None:
        raise CalibrationError("no images given")
    if len(used) < min_views:
        why = f"; target ({target.pattern} {target.cols}x{target.rows}) not found in: {', '.join(missing)}" \
            if missing else ""
        raise CalibrationError(f"only {len(used)} usable view(s) of {len(names)}, need at least {min_views}{why}")

    flags = cv2.CALIB_FIX_ASPECT_RATIO | (0 if k3 else cv2.CALIB_FIX_K3)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, dist, rvecs, tvecs, std_in, _, per_view = cv2.calibrateCameraExtended(
        obj_pts, img_pts, size, np.eye(3), np.zeros(5), flags=flags, criteria=crit)
    dist = np.zeros(5) if dist is None else np.asarray(dist, float).ravel()[:5]
    std_in = np.asarray(std_in, float).ravel()
    spread = _tilt_spread_deg(rvecs)
    f, cx, cy = float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    if not (np.isfinite(rms) and np.all(np.isfinite(K)) and np.all(np.isfinite(dist))) or f <= 0:
        raise CalibrationError("the calibration diverged (non-finite result); check the target size and grid")
    if spread < min_tilt_spread_deg:
        raise CalibrationError(
            f"degenerate set of views: the target's tilt varies by only {spread:.1f} deg over the "
            f"{len(used)} views (need >= {min_tilt_spread_deg:.0f}); photograph it tilted 20-45 deg "
            "left, right, up and down")
    std_f = float(std_in[1]) if len(std_in) > 1 else 0.0
    std_c = (float(std_in[2]), float(std_in[3])) if len(std_in) > 3 else (0.0, 0.0)
    if not np.all(np.isfinite(std_in[:4])) or std_f > MAX_REL_STD_F * f or max(std_c) > MAX_STD_C_PX:
        raise CalibrationError(
            f"poorly conditioned calibration: std(f) = {std_f:.2f} px, std(cx, cy) = ({std_c[0]:.2f}, "
            f"{std_c[1]:.2f}) px; take more photos at varied angles and covering the image corners")
    return IntrinsicsResult(focal_px=f, cu_px=cx, cv_px=cy, dist=dist, rms_px=float(rms), image_size=size,
                            used=used, per_view_px=[float(e) for e in np.ravel(per_view)], missing=missing,
                            std_focal_px=std_f, std_c_px=std_c, tilt_spread_deg=spread,
                            rvecs=[np.ravel(r) for r in rvecs], tvecs=[np.ravel(t) for t in tvecs])
