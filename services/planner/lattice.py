"""The discretization shared by both robots (docs/thesis.md §7, docs/planner.md §2):
positions on a triangular lattice, headings in steps of Δθ = 30° or 60°, and
each robot's straight step per heading, exactly along that heading.

Positions are ``p(i, j) = (x_min + (i − shift + j/2)·L, y_min + j·L·√3/2)``
with L = step_m: axial coordinates, i along +x and j along 60°, the columns
shifted by ``shift`` so that every row covers the map's width. The lattice is
the parallelogram i ∈ [0, nx), j ∈ [0, ny); its cells outside the map's border
(``inside`` False) are never free. Headings are ``θ_t = t·Δθ``
(counter-clockwise from +x, docs/thesis.md §2). A robot's lattice state is the
integer ``(i·ny + j)·nt + t``.

A forward step at heading θ_t moves by the lattice vector ``v_t = (a, b)``
(axial cells) that points exactly along θ_t: on multiples of 60° a neighbour,
length L ((1, 0) at 0°, (0, 1) at 60°); on odd multiples of 30° the nearest
lattice point in that direction, length √3·L ((1, 1) at 30°, (−1, 2) at 90°).
Backward steps are −v_t, turns are ±Δθ in place. A step's cost is K times its
length (thesis 3.8).

Costs are integers in units of COST_UNIT so that equal-cost paths tie exactly
(the search breaks ties on g) and the heuristics' consistency holds exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from services.planner.params import PlannerParams
from services.planner.scenario import Pose
from services.planner.shapes import point_rect_distance, segment_rect_distance
from shared.maps import WorldMap

COST_UNIT = 1e-9          # one integer cost unit, in thesis cost units (metres for K = 1)
EPS_M = 1e-9              # geometric slack: touching is allowed, overlap is not
ROW = math.sqrt(3) / 2    # a lattice row's height, in units of L


def heading_primitive(theta_rad: float) -> tuple[int, int]:
    """The axial lattice vector (a, b) of one straight step at heading theta, a multiple of 30°:
    length 1 on multiples of 60°, √3 on odd multiples of 30°, exactly along theta."""
    t = round(math.degrees(theta_rad) / 30.0)
    if abs(math.degrees(theta_rad) - 30.0 * t) > 1e-9:
        raise ValueError(f"no lattice step along heading {math.degrees(theta_rad):g}° (multiples of 30° only)")
    n = 1.0 if t % 2 == 0 else math.sqrt(3)
    b = round(n * math.sin(theta_rad) / ROW)                 # rows climbed
    a = round(n * math.cos(theta_rad) - b / 2)               # along +x, less the rows' shift
    return a, b


def axial_to_metres(a, b, step_m: float):
    """The offset (x, y) in metres of an axial lattice offset (a, b); arrays broadcast."""
    return (a + 0.5 * b) * step_m, b * (ROW * step_m)


class Lattice:
    """Lattice geometry and state encoding for one map and parameter set."""

    def __init__(self, world: WorldMap, params: PlannerParams):
        params.validate()
        self.world, self.params = world, params
        self.step_m = L = params.step_m
        self.row_m = ROW * L
        self.ny = int(math.floor((world.y_max_m - world.y_min_m) / self.row_m + 1e-9)) + 1
        self.shift = (self.ny - 1) // 2           # columns left of x_min in row 0, so the top row covers x_min
        self.nx = self.shift + int(math.floor((world.x_max_m - world.x_min_m) / L + 1e-9)) + 1
        self.nt = params.headings
        self.n_states = self.nx * self.ny * self.nt
        self.heading_rad = [t * params.step_rad for t in range(self.nt)]
        self.primitives = [heading_primitive(th) for th in self.heading_rad]
        self.step_length_m = [math.hypot(*axial_to_metres(a, b, L)) for a, b in self.primitives]
        i, j = np.meshgrid(np.arange(self.nx), np.arange(self.ny), indexing="ij")
        self.x = world.x_min_m + (i - self.shift + 0.5 * j) * L       # (nx, ny)
        self.y = world.y_min_m + j * self.row_m
        self.inside = (self.x >= world.x_min_m - EPS_M) & (self.x <= world.x_max_m + EPS_M)

    @cached_property
    def obstacle_distance(self) -> list[np.ndarray]:
        """Per obstacle of the map, (nx, ny): the distance of each lattice position to it (0 inside)."""
        return [point_rect_distance(self.x, self.y, _rect(o)) for o in self.world.obstacles]

    def encode(self, i: int, j: int, t: int) -> int:
        return (i * self.ny + j) * self.nt + t

    def decode(self, state: int) -> tuple[int, int, int]:
        p, t = divmod(state, self.nt)
        i, j = divmod(p, self.ny)
        return i, j, t

    def offset_m(self, di, dj):
        """(x, y) in metres of a lattice offset (di, dj) in axial cells; arrays broadcast."""
        return axial_to_metres(di, dj, self.step_m)

    def nearest_cell(self, x_m: float, y_m: float) -> tuple[int, int]:
        """The lattice position (i, j) inside the map nearest to a point (ties: the lower j, then i)."""
        jf = (y_m - self.world.y_min_m) / self.row_m
        best = None
        for j in range(math.floor(jf) - 1, math.floor(jf) + 3):
            if not 0 <= j < self.ny:
                continue
            i0 = round((x_m - self.world.x_min_m) / self.step_m + self.shift - 0.5 * j)
            for i in (i0 - 1, i0, i0 + 1):
                if 0 <= i < self.nx and self.inside[i, j]:
                    d2 = (float(self.x[i, j]) - x_m) ** 2 + (float(self.y[i, j]) - y_m) ** 2
                    if best is None or d2 < best[0] - 1e-18:
                        best = (d2, i, j)
        if best is None:
            raise ValueError(f"({x_m:g}, {y_m:g}) is not near the lattice of the {self.world.describe()}")
        return best[1], best[2]

    def snap(self, pose: Pose) -> int:
        """The lattice state nearest to a pose (which must lie inside the border)."""
        i, j = self.nearest_cell(pose.x_m, pose.y_m)
        t = round(pose.theta_deg / self.params.step_deg) % self.nt
        return self.encode(i, j, t)

    def pose(self, state: int) -> Pose:
        """The pose of a lattice state, heading in degrees wrapped to (−180, 180]."""
        i, j, t = self.decode(state)
        deg = t * self.params.step_deg
        return Pose(float(self.x[i, j]), float(self.y[i, j]), deg - 360.0 if deg > 180.0 else deg)

    def position_m(self, state: int) -> tuple[float, float]:
        i, j, _ = self.decode(state)
        return float(self.x[i, j]), float(self.y[i, j])

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(nx, ny) arrays of the x and y of every lattice position."""
        return self.x, self.y


@dataclass(frozen=True)
class StepCosts:
    """One robot's step costs (thesis 3.8) in integer COST_UNITs; per heading for steps."""
    forward: tuple[int, ...]
    backward: tuple[int, ...]
    turn: int

    @classmethod
    def of(cls, lattice: Lattice, k_forward: float, k_backward: float, k_turn: float, length_m: float) -> StepCosts:
        """forward K·ΔL, backward K·ΔL, turn K·Δθ·L/2 (Δθ in radians)."""
        def units(cost: float) -> int:
            return round(cost / COST_UNIT)
        return cls(tuple(units(k_forward * dl) for dl in lattice.step_length_m),
                   tuple(units(k_backward * dl) for dl in lattice.step_length_m),
                   units(k_turn * lattice.params.step_rad * length_m / 2))


class SoloSpace:
    """Where one robot, a disc of ``radius_m``, may stand and step alone on the map.

    ``free[i, j]``: the disc at lattice position (i, j) lies inside the border and
    overlaps no obstacle. ``step_ok[i, j, t]``: the forward step from (i, j) at
    heading t is allowed: both end discs free and the swept capsule (the disc
    moved along the segment) overlaps no obstacle, so no obstacle thinner than
    a step is jumped over. The backward step into (i, j) is the same segment.
    Turns happen in place and sweep nothing: allowed wherever ``free``.
    The flat byte masks ``forward_ok``/``backward_ok`` are indexed by lattice state.
    """

    def __init__(self, lattice: Lattice, radius_m: float):
        world, lat = lattice.world, lattice
        self.lattice, self.radius_m = lattice, radius_m
        x, y = lattice.grid()
        self.free = ((x - radius_m >= world.x_min_m - EPS_M) & (x + radius_m <= world.x_max_m + EPS_M)
                     & (y - radius_m >= world.y_min_m - EPS_M) & (y + radius_m <= world.y_max_m + EPS_M))
        clearance = lattice.obstacle_distance
        for c in clearance:
            self.free &= c >= radius_m - EPS_M
        self.step_ok = np.zeros((lat.nx, lat.ny, lat.nt), dtype=bool)
        for t, (a, b) in enumerate(lat.primitives):
            src = (slice(max(0, -a), lat.nx - max(0, a)), slice(max(0, -b), lat.ny - max(0, b)))
            dst = (slice(max(0, a), lat.nx - max(0, -a)), slice(max(0, b), lat.ny - max(0, -b)))
            self.step_ok[src + (t,)] = self.free[src] & self.free[dst]
        for o, c in zip(world.obstacles, clearance, strict=True):
            # only a step starting within radius + step length of the obstacle can sweep into it
            i0, j0 = np.nonzero(c < radius_m + max(lat.step_length_m))
            for t, (a, b) in enumerate(lat.primitives):
                near = (c[i0, j0] < radius_m + lat.step_length_m[t]) & self.step_ok[i0, j0, t]
                i, j = i0[near], j0[near]           # the step's end (i + a, j + b) is free, so on the lattice
                swept = segment_rect_distance(x[i, j], y[i, j], x[i + a, j + b], y[i + a, j + b], _rect(o))
                self.step_ok[i, j, t] = swept >= radius_m - EPS_M
        back = np.zeros_like(self.step_ok)
        for t, (a, b) in enumerate(lat.primitives):
            src = (slice(max(0, a), lat.nx - max(0, -a)), slice(max(0, b), lat.ny - max(0, -b)))
            dst = (slice(max(0, -a), lat.nx - max(0, a)), slice(max(0, -b), lat.ny - max(0, b)))
            back[src + (t,)] = self.step_ok[dst + (t,)]
        self.forward_ok = bytes(self.step_ok.ravel())
        self.backward_ok = bytes(back.ravel())

    def collisions(self, state: int) -> list[str]:
        """What the disc at this lattice state overlaps: 'the map border' and/or obstacle names."""
        world = self.lattice.world
        x, y = self.lattice.position_m(state)
        r = self.radius_m
        out = []
        if not (x - r >= world.x_min_m - EPS_M and x + r <= world.x_max_m + EPS_M
                and y - r >= world.y_min_m - EPS_M and y + r <= world.y_max_m + EPS_M):
            out.append("the map border")
        out += [f"obstacle {o.name}" for o in world.obstacles
                if float(point_rect_distance(x, y, _rect(o))) < r - EPS_M]
        return out


def _rect(o) -> tuple[float, float, float, float]:
    return (o.x_min_m, o.x_max_m, o.y_min_m, o.y_max_m)
