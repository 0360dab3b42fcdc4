"""Planar geometry: angle wrapping and SE(2) poses.

A pose is ``(x, y, theta)`` in metres and radians, ``theta`` counter-clockwise
from +x (docs/thesis.md §2). Functions accept anything array-like of length 3 and
return ``numpy`` arrays of float64.
"""

from __future__ import annotations

import math

import numpy as np


def wrap(angle):
    """Wrap an angle (scalar or array) to [-pi, pi)."""
    return (np.asarray(angle, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


def wrap_scalar(angle: float) -> float:
    """Wrap a float angle to [-pi, pi) without numpy overhead."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def compose(a, b) -> np.ndarray:
    """a ⊕ b: the pose b, given in a's frame, expressed in a's parent frame."""
    ax, ay, at = a
    bx, by, bt = b
    c, s = math.cos(at), math.sin(at)
    return np.array([ax + c * bx - s * by, ay + s * bx + c * by, wrap_scalar(at + bt)])


def inverse(a) -> np.ndarray:
    """⊖a: the pose such that compose(a, inverse(a)) is the identity."""
    ax, ay, at = a
    c, s = math.cos(at), math.sin(at)
    return np.array([-c * ax - s * ay, s * ax - c * ay, wrap_scalar(-at)])


def relative(a, b) -> np.ndarray:
    """(⊖a) ⊕ b: pose b expressed in the frame of pose a."""
    return compose(inverse(a), b)


def compose_jacobians(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of compose(a, b) with respect to a and to b (3x3 each)."""
    _, _, at = a
    bx, by, _ = b
    c, s = math.cos(at), math.sin(at)
    ja = np.array([[1.0, 0.0, -s * bx - c * by], [0.0, 1.0, c * bx - s * by], [0.0, 0.0, 1.0]])
    jb = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return ja, jb


def rot(theta: float) -> np.ndarray:
    """2x2 rotation matrix."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])
