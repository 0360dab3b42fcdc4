"""Overlay of the vision detections on a camera frame (for the recorder and the docs)."""

from __future__ import annotations

import math
from collections.abc import Iterable

import cv2
import numpy as np

from services.vision.lines import FloorLine
from services.vision.marker import MarkerDetection

LINE_COLOUR = (0, 200, 0)        # BGR: floor lines
VERTEX_COLOUR = (0, 0, 255)      # the rhombus's four vertices
CENTRE_COLOUR = (255, 128, 0)    # the diagonals' intersection
_SHIFT = 4                       # sub-pixel drawing


def _pt(p) -> tuple[int, int]:
    return int(round(p[0] * (1 << _SHIFT))), int(round(p[1] * (1 << _SHIFT)))


def draw_detections(image: np.ndarray, lines: Iterable[FloorLine] = (),
                    marker: MarkerDetection | None = None, label: bool = True) -> np.ndarray:
    """A BGR copy of ``image`` (grey or BGR) with the detections drawn on it.

    Floor lines: their image segments in green, labelled with (ρ m, α °) in
    Karel's frame when ``label``. Marker: the two diagonals, the four vertices
    (red circles) and the diagonals' intersection (orange cross), plus h_I,
    u_I, l1, l2 in pixels written in the top-left corner.
    """
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    for ln in lines:
        u0, v0, u1, v1 = ln.segment_px
        cv2.line(out, _pt((u0, v0)), _pt((u1, v1)), LINE_COLOUR, 2, cv2.LINE_AA, _SHIFT)
        if label:
            mid = (int((u0 + u1) / 2) + 4, int((v0 + v1) / 2) - 4)
            cv2.putText(out, f"{ln.rho_m:.2f}m {math.degrees(ln.alpha_rad):.0f}d", mid,
                        cv2.FONT_HERSHEY_PLAIN, 0.9, LINE_COLOUR, 1, cv2.LINE_AA)
    if marker is not None:
        cv2.line(out, _pt(marker.top), _pt(marker.bottom), VERTEX_COLOUR, 1, cv2.LINE_AA, _SHIFT)
        cv2.line(out, _pt(marker.left), _pt(marker.right), VERTEX_COLOUR, 1, cv2.LINE_AA, _SHIFT)
        for p in (marker.top, marker.bottom, marker.left, marker.right):
            cv2.circle(out, _pt(p), 4 << _SHIFT, VERTEX_COLOUR, 2, cv2.LINE_AA, _SHIFT)
        cx, cy = marker.centre
        for a, b in (((cx - 6, cy), (cx + 6, cy)), ((cx, cy - 6), (cx, cy + 6))):
            cv2.line(out, _pt(a), _pt(b), CENTRE_COLOUR, 2, cv2.LINE_AA, _SHIFT)
        if label:
            f = marker.features
            text = f"hI {f.h_I:.1f} uI {f.u_I:.1f} l1 {f.l1:.1f} l2 {f.l2:.1f} px"
            cv2.putText(out, text, (8, 18), cv2.FONT_HERSHEY_PLAIN, 1.0, CENTRE_COLOUR, 1, cv2.LINE_AA)
    return out
