"""A stalled Karel: its wheels turn, its camera's view of the floor stands still.

Pushing against a box or a wall, Karel's wheels slip: the encoders count on, the
odometry moves the pose, and the floor lines, seen from where Karel truly stands,
no longer match the grid lines near the estimate: the filter gates them out and its
pose runs away (docs/estimators.md §6). The monitor compares what the camera sees
with what the wheels say it should see:

- a **reference** frame's detected lines (ρ, α) in Karel's frame, and the motion
  (dx, dy, dθ) the wheels integrate from there (the arc model, in the reference's
  frame);
- once that motion would move some reference line by ``check_m`` (its
  ρ by dx·cos α + dy·sin α) or turn it by ``check_deg``, the newest frame's lines
  are compared with the reference's: a detection within ``tol_m`` and ``tol_deg``
  of a reference line *where it was* counts as unmoved, and one that close to a
  reference line *where the wheels moved it* counts as moved. With at least
  ``min_lines`` unmoved lines that the wheels said should have moved, and none
  moved, the check votes "still"; otherwise "moving". Then that frame is the
  next reference;
- ``votes`` checks in a row voting still: Karel is stalled, from the first of
  them on; one voting moving ends it.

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
    check_m: Positive = 0.04                 # compare once the wheels would move a seen line this far ...
    check_deg: Positive = 4.0                # ... or turn it this much
    tol_m: Positive = 0.012                  # a detection this close to a reference line (ρ) ...
    tol_deg: Positive = 1.5                  # ... and this close in angle matches it
    min_lines: PositiveInt = 2               # unmoved lines that should have moved, for a vote "still"
    votes: Annotated[int, Range(ge=1, le=20)] = 2    # votes "still" in a row: stalled

    def validate(self) -> None:
        if self.tol_m >= self.check_m / 2 or self.tol_deg >= self.check_deg / 2:
            raise ValueError("the stall check's tolerances must be below half its check_m and check_deg, "
                             "or a moved line could match where it was")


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


class StallMonitor:
    """Votes on each frame whether Karel moved as its wheels say (see the module)."""

    def __init__(self, cfg: StallConfig, odometry: ArcOdometry):
        self.cfg, self.odo = cfg, odometry
        self._tol_rad, self._check_rad = math.radians(cfg.tol_deg), math.radians(cfg.check_deg)
        self._ref: list[tuple[float, float]] | None = None
        self._motion = np.zeros(3)               # the wheels' motion since the reference, in its frame
        self._still = 0                          # votes "still" in a row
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
        predicted = [moved_line(line, dx, dy, dth) for line in self._ref]
        telling = [(ref, new) for ref, new in zip(self._ref, predicted)
                   if abs(new[0] - ref[0]) > c.check_m or abs(wrap_scalar(new[1] - ref[1])) > self._check_rad]
        if not telling:                         # the wheels have not moved the seen lines enough yet
            return False
        self.checks += 1
        unmoved = sum(1 for d in z if any(_close(d, ref, c.tol_m, self._tol_rad) for ref, _ in telling))
        moved = sum(1 for d in z if any(_close(d, new, c.tol_m, self._tol_rad) for _, new in telling))
        found = False
        if unmoved >= c.min_lines and moved == 0:
            if self._still == 0:
                self.since_ns = self._ref_ns
            self._still += 1
            if self._still >= c.votes and not self.stalled:
                self.stalled, found = True, True
                self.stalls += 1
        else:
            self._still, self.stalled, self.since_ns = 0, False, None
        self._reset_ref(stamp_ns, z)
        return found

    def _reset_ref(self, stamp_ns: int, z: list[tuple[float, float]]) -> None:
        self._ref, self._ref_ns, self._motion = z, stamp_ns, np.zeros(3)
