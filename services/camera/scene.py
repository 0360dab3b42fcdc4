"""The simulated camera's 3-D scene, in the world frame W (metres, radians).

W: x, y on the floor (docs/thesis.md §2), z up, floor at z = 0. The scene holds

- the floor-line grid of :class:`~shared.models.FloorGrid` as thin floor strips,
- the humanoid as a vertical box (:class:`~shared.models.HumanoidModel` sizes)
  whose back face is the marker plane, with the light patch and the dark
  rhombus of :class:`~shared.models.MarkerModel` painted on it,
- obstacles as vertical boxes over axis-aligned rectangles.

Everything here is geometry only; :mod:`services.camera.render` clips,
projects and rasterizes it. The same functions give the ground truth used by
the vision tests (e.g. :func:`marker_points_world`).

Marker geometry (docs/thesis.md §6): the rhombus lies in a vertical plane through
the humanoid's centre (moved ``back_offset_m`` backwards, 0 by default), its
normal along −heading, so it faces a camera that follows the humanoid. Its
centre is at ``centre_height_m``; the vertical diagonal ``diag_v_m`` and the
horizontal diagonal ``diag_h_m``. "Left" and "right" are the humanoid's own
left and right, which are the image's left and right seen from behind.

Gait. A walking Robosapien sways: ``sway_m`` moves the whole body sideways
(+ = to the humanoid's left) and ``roll_rad`` rolls the marker about its
normal, right-handed about the humanoid's forward axis (+ tips the marker's
top toward the humanoid's right, i.e. clockwise in a following camera's
image). Both are 0 by default (the world publishes them as ``sway_m`` and
``roll_rad`` in the humanoid's truth message).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np

from shared.models import FloorGrid, HumanoidModel, MarkerModel

#: Grey levels of the rendered materials (uint8). Dark marker on a light patch,
#: dark lines on a light floor, a mid-grey body so the patch stands out.
SHADES = {
    "wall": 150,
    "floor": 186,
    "floor_line": 56,
    "body": 92,
    "patch": 236,
    "rhombus": 22,
    "obstacle": 128,
}

#: Default obstacle height (m) when an obstacle is given as (x0, x1, y0, y1).
OBSTACLE_HEIGHT_M = 0.5

# Order of the rows returned by marker_points_world.
MARKER_POINT_NAMES = ("top", "bottom", "left", "right", "centre")


@dataclass(frozen=True)
class Prism:
    """A vertical convex prism standing on the floor.

    ``footprint`` is (N, 2) world x, y, counter-clockwise; the prism spans
    z ∈ [0, height]. ``decals`` are planar convex polygons (each (M, 3) world
    points, with a shade) painted on the face ``decal_face`` (index i is the
    face between footprint vertices i and i+1); they are drawn over that face
    when it faces the camera.
    """
    footprint: np.ndarray
    height: float
    shade: int
    decals: tuple[tuple[np.ndarray, int], ...] = field(default_factory=tuple)
    decal_face: int = -1

    @cached_property
    def sides(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, int, bool]]:
        """Each side face: (its first footprint vertex, outward normal, polygon (4, 3), shade, has_decals).

        Side faces get a slight shade variation by orientation so box edges show.
        """
        fp, h = self.footprint, self.height
        n = len(fp)
        out = []
        for i in range(n):
            a, b = fp[i], fp[(i + 1) % n]
            normal = np.array([b[1] - a[1], a[0] - b[0]])  # outward for a CCW footprint
            ang = math.atan2(normal[1], normal[0])
            shade = int(np.clip(self.shade + 14.0 * math.cos(ang - 0.6), 0, 255))
            poly = np.array([[a[0], a[1], 0.0], [b[0], b[1], 0.0], [b[0], b[1], h], [a[0], a[1], h]])
            out.append((a, normal, poly, shade, i == self.decal_face))
        return out

    @cached_property
    def top(self) -> tuple[np.ndarray, int]:
        """The top face (polygon (N, 3)) and its shade."""
        return np.column_stack([self.footprint, np.full(len(self.footprint), self.height)]), int(min(255, self.shade + 25))


def heading(theta: float) -> np.ndarray:
    return np.array([math.cos(theta), math.sin(theta)])


def swayed(humanoid_pose: Sequence[float], sway_m: float = 0.0) -> tuple[float, float, float]:
    """The humanoid's pose moved ``sway_m`` (m) to its own left."""
    x, y, th = (float(v) for v in humanoid_pose)
    return (x - sway_m * math.sin(th), y + sway_m * math.cos(th), th)


def _marker_axes(th: float, roll_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """(right, up) unit vectors of the marker plane, rolled by ``roll_rad`` about the forward axis."""
    right = np.array([math.sin(th), -math.cos(th), 0.0])  # the humanoid's right hand
    up = np.array([0.0, 0.0, 1.0])
    if roll_rad:
        c, s = math.cos(roll_rad), math.sin(roll_rad)
        right, up = c * right - s * up, c * up + s * right
    return right, up


def marker_centre_world(humanoid_pose: Sequence[float], marker: MarkerModel) -> np.ndarray:
    """(3,) world position of the rhombus centre."""
    x, y, th = humanoid_pose
    c = np.array([x, y]) - marker.back_offset_m * heading(th)
    return np.array([c[0], c[1], marker.centre_height_m])


def marker_points_world(humanoid_pose: Sequence[float], marker: MarkerModel, roll_rad: float = 0.0) -> np.ndarray:
    """(5, 3) world points of the rhombus: top, bottom, left, right, centre (rolled by ``roll_rad``)."""
    c = marker_centre_world(humanoid_pose, marker)
    right, up = _marker_axes(humanoid_pose[2], roll_rad)
    hv, hh = marker.diag_v_m / 2.0, marker.diag_h_m / 2.0
    return np.array([c + hv * up, c - hv * up, c - hh * right, c + hh * right, c])


def marker_patch_world(humanoid_pose: Sequence[float], marker: MarkerModel, roll_rad: float = 0.0) -> np.ndarray:
    """(4, 3) world corners of the light patch around the rhombus (rolled by ``roll_rad``)."""
    c = marker_centre_world(humanoid_pose, marker)
    right, up = _marker_axes(humanoid_pose[2], roll_rad)
    w, h = marker.patch_width_m / 2.0, marker.patch_height_m / 2.0
    return np.array([c - w * right - h * up, c + w * right - h * up,
                     c + w * right + h * up, c - w * right + h * up])


def humanoid_prism(humanoid_pose: Sequence[float], humanoid: HumanoidModel,
                   marker: MarkerModel, roll_rad: float = 0.0) -> Prism:
    """The humanoid's body: a box whose back face is the marker plane.

    The box spans ``body_depth_m`` forward from the marker plane and
    ``body_width_m`` across, so the marker is painted on its back face and the
    §6 geometry (marker plane through the humanoid's centre) holds exactly.
    ``roll_rad`` rolls the patch and the rhombus within that face (pass a
    :func:`swayed` pose for the sway).
    """
    x, y, th = humanoid_pose
    fwd, left = heading(th), heading(th + math.pi / 2)
    back = np.array([x, y]) - marker.back_offset_m * fwd
    w = humanoid.body_width_m / 2.0
    dpt = humanoid.body_depth_m
    # CCW seen from above: back-right, front-right, front-left, back-left
    fp = np.array([back - w * left, back + dpt * fwd - w * left,
                   back + dpt * fwd + w * left, back + w * left])
    rh = marker_points_world(humanoid_pose, marker, roll_rad)[:4]
    rhombus = rh[[0, 3, 1, 2]]  # top, right, bottom, left: a closed outline
    decals = ((marker_patch_world(humanoid_pose, marker, roll_rad), SHADES["patch"]),
              (rhombus, SHADES["rhombus"]))
    # face 3 runs from back-left (vertex 3) to back-right (vertex 0): the back face
    return Prism(footprint=fp, height=humanoid.body_height_m, shade=SHADES["body"],
                 decals=decals, decal_face=3)


def obstacle_prism(rect: Sequence[float]) -> Prism:
    """An obstacle box from (x0, x1, y0, y1) or (x0, x1, y0, y1, height)."""
    if len(rect) not in (4, 5):
        raise ValueError(f"obstacle must be (x0, x1, y0, y1[, height]), got {rect!r}")
    x0, x1, y0, y1 = (float(v) for v in rect[:4])
    x0, x1 = min(x0, x1), max(x0, x1)
    y0, y1 = min(y0, y1), max(y0, y1)
    h = float(rect[4]) if len(rect) == 5 else OBSTACLE_HEIGHT_M
    fp = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    return Prism(footprint=fp, height=h, shade=SHADES["obstacle"])


def floor_strips(grid: FloorGrid) -> list[np.ndarray]:
    """Each grid line as a (4, 3) floor rectangle ``line_width_m`` wide."""
    hw = grid.line_width_m / 2.0
    out = []
    for beta, c in grid.lines():
        if abs(beta) < 1e-9:  # x = c, spanning y
            x0, x1, y0, y1 = c - hw, c + hw, grid.y_min_m - hw, grid.y_max_m + hw
        else:                 # y = c, spanning x
            x0, x1, y0, y1 = grid.x_min_m - hw, grid.x_max_m + hw, c - hw, c + hw
        out.append(np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]]))
    return out


def prism_faces(prism: Prism, eye: np.ndarray) -> list[tuple[np.ndarray, int, bool]]:
    """Faces of ``prism`` that face the point ``eye`` (3,): (polygon (4,3), shade, has_decals) (the faces
    are built once per prism: an obstacle's stay, only which of them face the eye changes)."""
    faces = [(poly, shade, decals) for a, normal, poly, shade, decals in prism.sides
             if float(normal @ (eye[:2] - a)) > 0.0]
    if eye[2] > prism.height:
        faces.append((*prism.top, False))
    return faces


def _separating_side(a: np.ndarray, b: np.ndarray, eye_xy: np.ndarray) -> int:
    """+1 if footprint a may occlude b from eye, −1 if b may occlude a, 0 if unknown.

    Uses a separating axis of the two convex footprints: the one of them on the
    eye's side of a separating line is the nearer (it can hide the other, never
    the reverse).
    """
    found = _separating_axis(np.ascontiguousarray(a, float).tobytes(), np.ascontiguousarray(b, float).tobytes())
    if found is None:
        return 0
    axis, mid, low_is_a = found
    eye_low = float(eye_xy @ axis) < mid
    return 1 if eye_low == low_is_a else -1


@lru_cache(maxsize=256)
def _separating_axis(a_bytes: bytes, b_bytes: bytes) -> tuple[np.ndarray, float, bool] | None:
    """The first edge normal of footprint a, then b, that separates them: (axis, the middle of the gap along
    it, whether a lies below it); None if they overlap. Kept for the footprints that stay (the obstacles):
    only the eye's side of it changes from frame to frame."""
    a, b = np.frombuffer(a_bytes).reshape(-1, 2), np.frombuffer(b_bytes).reshape(-1, 2)
    for poly in (a, b):
        for i in range(len(poly)):
            e = poly[(i + 1) % len(poly)] - poly[i]
            axis = np.array([-e[1], e[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() <= pb.min() or pb.max() <= pa.min():
                low_is_a = pa.max() <= pb.min()
                mid = (pa.max() + pb.min()) / 2 if low_is_a else (pb.max() + pa.min()) / 2
                return axis, mid, low_is_a
    return None


def back_to_front(prisms: Iterable[Prism], eye: np.ndarray) -> list[Prism]:
    """Order prisms so that drawing in that order gives correct occlusion."""
    remaining = list(prisms)
    n = len(remaining)
    side = np.zeros((n, n), int)
    for i in range(n):
        for j in range(i + 1, n):
            s = _separating_side(remaining[i].footprint, remaining[j].footprint, eye[:2])
            side[i, j], side[j, i] = s, -s
    dist = [float(np.min(np.linalg.norm(p.footprint - eye[:2], axis=1))) for p in remaining]
    order, left = [], list(range(n))
    while left:
        # an object may be drawn now if it is in front of none of the others left
        free = [i for i in left if not any(side[i, j] == 1 for j in left if j != i)]
        pick = max(free or left, key=lambda i: dist[i])
        order.append(pick)
        left.remove(pick)
    return [remaining[i] for i in order]
