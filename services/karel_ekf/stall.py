"""A stalled Karel: its wheels turn, its camera's view of the floor stands still.

Pushing against a box or a wall, Karel's wheels slip: the encoders count on, the
odometry moves the pose, and the floor lines, seen from where Karel truly stands,
no longer match the grid lines near the estimate: the filter gates them out and its
pose runs away (docs/estimators.md §3, a stalled Karel). The monitor compares what the camera sees
with what the wheels say it should see:

- a **reference** frame's detected lines (ρ, α) in Karel's frame, and the motion
  (dx, dy, dθ) the wheels integrate from there (the arc model, in the reference's
  frame): it moves a reference line's ρ by dx·cos α + dy·sin α and turns its α
  by −dθ;
- once that would move some reference line by ``check_m``, the newest frame's
  lines are compared with the reference's: a detection within ``tol_m`` and
  ``tol_deg`` of such a line where it was, or turned but *not moved* (a box stops
  a round robot's motion, maybe not its turn), counts as unmoved; one that close
  to it turned *and moved*, as moved. At least ``min_lines`` unmoved and
  none moved: the check votes "still"; some moved and none unmoved: "moving";
  neither: no vote. Then that frame is the next reference;
- ``votes`` votes "still" with no "moving" between: Karel is stalled, from the
  first of them on; a vote "moving" ends it.

Detections of things that move with Karel (the humanoid it follows) match
neither and are ignored; lines parallel to the motion say nothing and are not
counted. Pure: the node feeds it wheel increments and frames in stamp order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from services.karel_ekf.odometry import ArcOdometry, arc_step
from shared.config import Positive, PositiveInt, Range
from shared.geometry import wrap_scalar


@dataclass(frozen=True)
class StallConfig:
    enabled: bool = True
    check_m: Positive = 0.04                 # compare once the wheels would move a seen line this far
    tol_m: Positive = 0.012                  # a detection this close to a reference line (ρ) ...
    tol_deg: Positive = 1.5                  # ... and this close in angle matches it
    min_lines: PositiveInt = 1               # unmoved lines that should have moved, for a vote "still"
    votes: Annotated[int, Range(ge=1, le=20)] = 2    # votes "still" with no "moving" between: stalled
    # found stalled, the pose goes back to where the view stopped moving, with this much more uncertainty
    # (the stall may have begun before the view could tell): the lines, gated out meanwhile, pull it home
    reset_std_m: Positive = 0.10
    reset_std_deg: Positive = 5.0

    def validate(self) -> None:
        if self.tol_m >= self.check_m / 2:
            raise ValueError("the stall check's tol_m must be below half its check_m, or a moved line could "
                             "match where it was")


def _close(a: tuple[float, float], b: tuple[float, float], tol_m: float, tol_rad: float) -> bool:
    """Two lines (ρ, α) within tolerance, either of a line's two forms (ρ, α) ≡ (−ρ, α + π)."""
    for rho, alpha in ((b[0], b[1]), (-b[0], b[1] + math.pi)):
        if abs(a[0] - rho) <= tol_m and abs(wrap_scalar(a[1] - alpha)) <= tol_rad:
            return True
    return False


def moved_line(line: tuple[float, float], dx: float, dy: float, dth: float) -> tuple[float, float]:
    """Line (ρ, α) of a frame, seen from that frame moved by (dx, dy, dθ) (in its own axes)."""
    rho, alpha = line
    return rho - (dx * math.cos(alpha) + dy * math.sin(alpha)), wrap_scalar(alpha - dth)


def _across(lines: list[tuple[float, float]]) -> int:
    """How many of the lines lie across Karel's forward axis (within 60° of square to it): its drive moves them."""
    return sum(1 for _, alpha in lines if abs(math.cos(alpha)) >= 0.5)


class StallMonitor:
    """Votes on each frame whether Karel moved as its wheels say (see the module)."""

    def __init__(self, cfg: StallConfig, odometry: ArcOdometry):
        self.cfg, self.odo = cfg, odometry
        self._tol_rad = math.radians(cfg.tol_deg)
        self._ref: list[tuple[float, float]] | None = None
        self._motion = np.zeros(3)               # the wheels' motion since the reference, in its frame
        self._still = 0                          # votes "still" since the last "moving"
        self.since_ns: int | None = None         # the reference frame's stamp of the first of those votes
        self._ref_ns: int | None = None
        self.stalled = False
        self.stalls = 0                          # stalls detected
        self.checks = 0

    def wheels(self, dtheta_r: float, dtheta_l: float) -> None:
        self._motion = arc_step(self._motion, *self.odo.body(dtheta_r, dtheta_l))

    def frame(self, stamp_ns: int, lines) -> bool:
        """A frame's detected lines [(ρ m, α rad)] in Karel's frame; True when Karel has just been found stalled."""
        z = [(float(r), float(a)) for r, a in lines]
        if not self.cfg.enabled:
            return False
        if not self._ref:                       # the first frame with lines is the first reference
            self._reset_ref(stamp_ns, z)
            return False
        if not z:                               # nothing seen: wait for lines, the reference kept
            return False
        dx, dy, dth = self._motion
        c = self.cfg
        # each reference line where it was, turned as the wheels turned Karel, and also moved as they moved it;
        # telling: the lines the motion moves by more than check_m
        telling = [(line, moved_line(line, 0.0, 0.0, dth), moved_line(line, dx, dy, dth)) for line in self._ref]
        telling = [t for t in telling if abs(t[2][0] - t[1][0]) > c.check_m]
        if not telling:                         # the wheels have not moved the seen lines enough yet:
            if _across(z) > _across(self._ref):  # a frame seeing more lines across Karel's way is a better
                self._reset_ref(stamp_ns, z)    # reference (the lines along it never tell)
            return False
        self.checks += 1
        tol_m, tol = c.tol_m, self._tol_rad
        unmoved = sum(1 for d in z if any(_close(d, was, tol_m, tol) or _close(d, turned, tol_m, tol)
                                          for was, turned, _ in telling))
        moved = sum(1 for d in z if any(_close(d, new, tol_m, tol) for _, _, new in telling))
        found = False
        if unmoved >= c.min_lines and moved == 0:          # "still"
            if self._still == 0:
                self.since_ns = self._ref_ns
            self._still += 1
            if self._still >= c.votes and not self.stalled:
                self.stalled, found = True, True
                self.stalls += 1
        elif moved and not unmoved:                        # "moving"
            self._still, self.stalled, self.since_ns = 0, False, None
        self._reset_ref(stamp_ns, z)                       # (neither: the next check says)
        return found

    def _reset_ref(self, stamp_ns: int, z: list[tuple[float, float]]) -> None:
        self._ref, self._ref_ns, self._motion = z, stamp_ns, np.zeros(3)
