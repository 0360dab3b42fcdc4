"""Vectorized distances between points, segments and axis-aligned rectangles.

All inputs are numpy arrays (broadcast together) in metres; a rectangle is
``(x_min, x_max, y_min, y_max)``, closed. Used to build the planner's lattice
masks; the independent checker (check.py) has its own scalar versions.
"""

from __future__ import annotations

import numpy as np

Rect = tuple[float, float, float, float]


def point_rect_distance(px, py, rect: Rect) -> np.ndarray:
    """Euclidean distance from points to a rectangle, 0 inside it."""
    x0, x1, y0, y1 = rect
    dx = np.maximum(np.maximum(x0 - px, px - x1), 0.0)
    dy = np.maximum(np.maximum(y0 - py, py - y1), 0.0)
    return np.hypot(dx, dy)


def point_segment_distance(px, py, ax, ay, bx, by) -> np.ndarray:
    """Distance from points p to segments a→b (a == b allowed)."""
    ux, uy = bx - ax, by - ay
    uu = ux * ux + uy * uy
    t = np.where(uu > 0, ((px - ax) * ux + (py - ay) * uy) / np.where(uu > 0, uu, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.hypot(px - (ax + t * ux), py - (ay + t * uy))


def segment_meets_rect(ax, ay, bx, by, rect: Rect) -> np.ndarray:
    """True where the segment a→b has a point in the closed rectangle (Liang–Barsky)."""
    x0, x1, y0, y1 = rect
    t_in = np.zeros(np.broadcast(ax, ay, bx, by).shape)
    t_out = np.ones_like(t_in)
    for p, q, lo, hi in ((ax, bx, x0, x1), (ay, by, y0, y1)):
        dp = np.broadcast_to(q - p, t_in.shape)
        p = np.broadcast_to(p, t_in.shape)
        moving = dp != 0
        safe = np.where(moving, dp, 1.0)
        t_lo, t_hi = (lo - p) / safe, (hi - p) / safe
        enter = np.where(moving, np.minimum(t_lo, t_hi), np.where((lo <= p) & (p <= hi), -np.inf, np.inf))
        leave = np.where(moving, np.maximum(t_lo, t_hi), np.where((lo <= p) & (p <= hi), np.inf, -np.inf))
        t_in, t_out = np.maximum(t_in, enter), np.minimum(t_out, leave)
    return t_in <= t_out


def segment_rect_distance(ax, ay, bx, by, rect: Rect) -> np.ndarray:
    """Distance between segments a→b and a rectangle: 0 if they meet, else the
    least of the endpoint-to-rectangle and corner-to-segment distances (for two
    disjoint convex sets the closest pair has a vertex of one of them)."""
    x0, x1, y0, y1 = rect
    d = np.minimum(point_rect_distance(ax, ay, rect), point_rect_distance(bx, by, rect))
    for cx, cy in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
        d = np.minimum(d, point_segment_distance(cx, cy, ax, ay, bx, by))
    return np.where(segment_meets_rect(ax, ay, bx, by, rect), 0.0, d)
