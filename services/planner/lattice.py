"""The discretization shared by both robots (docs/thesis.md §7): positions on a square
lattice, headings in steps of Δθ, and each robot's straight step per heading.

Positions are ``x_i = x_min + i·step_m``, ``y_j = y_min + j·step_m``; headings
``θ_t = t·Δθ`` (counter-clockwise from +x, docs/thesis.md §2). A robot's lattice
state is the integer ``(i·ny + j)·nt + t``.

A forward step at heading θ_t moves by the lattice vector ``v_t = (a, b)``
(in cells): the rounding of ``n·(cos θ, sin θ)`` for the least n ≥ 1 whose
direction is within Δθ/8 of θ. On axis headings that is one cell, exactly
ΔL = step_m; at 30° it is (2, 1): 0.0447 m at 26.6°, since no square lattice
holds a 0.02 m step at 30° [reconstructed, see docs/planner.md]. The heading
stays θ_t; the step's cost is its true length times K (thesis 3.8).

Costs are integers in units of COST_UNIT so that equal-cost paths tie exactly
(the search breaks ties on g) and the heuristics' consistency holds exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.planner.params import PlannerParams
from services.planner.scenario import Pose
from services.planner.shapes import point_rect_distance, segment_rect_distance
from shared.maps import WorldMap

COST_UNIT = 1e-9          # one integer cost unit, in thesis cost units (metres for K = 1)
EPS_M = 1e-9              # geometric slack: touching is allowed, overlap is not


def round_half_away(x: float) -> int:
    """Round to the nearest integer, halves away from zero (symmetric in sign)."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


def heading_primitive(theta_rad: float, step_rad: float) -> tuple[int, int]:
    """The lattice vector (a, b) of one straight step at heading theta (see module doc)."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    for n in range(1, 64):
        a, b = round_half_away(n * c), round_half_away(n * s)
        if (a, b) != (0, 0):
            error = abs(math.remainder(math.atan2(b, a) - theta_rad, 2 * math.pi))
            if error <= step_rad / 8 + 1e-12:
                return a, b
    raise ValueError(f"no lattice step within {math.degrees(step_rad) / 8:g}° of heading {math.degrees(theta_rad):g}°")


class Lattice:
    """Lattice geometry and state encoding for one map and parameter set."""

    def __init__(self, world: WorldMap, params: PlannerParams):
        self.world, self.params = world, params
        self.step_m = params.step_m
        self.nx = int(math.floor((world.x_max_m - world.x_min_m) / self.step_m + 1e-9)) + 1
        self.ny = int(math.floor((world.y_max_m - world.y_min_m) / self.step_m + 1e-9)) + 1
        self.nt = params.headings
        self.n_states = self.nx * self.ny * self.nt
        self.heading_rad = [t * params.step_rad for t in range(self.nt)]
        self.primitives = [heading_primitive(th, params.step_rad) for th in self.heading_rad]
        self.step_length_m = [math.hypot(a, b) * self.step_m for a, b in self.primitives]
        self.xs = world.x_min_m + self.step_m * np.arange(self.nx)
        self.ys = world.y_min_m + self.step_m * np.arange(self.ny)

    def encode(self, i: int, j: int, t: int) -> int:
        return (i * self.ny + j) * self.nt + t

    def decode(self, state: int) -> tuple[int, int, int]:
        p, t = divmod(state, self.nt)
        i, j = divmod(p, self.ny)
        return i, j, t

    def snap(self, pose: Pose) -> int:
        """The lattice state nearest to a pose (which must lie inside the border)."""
        i = round((pose.x_m - self.world.x_min_m) / self.step_m)
        j = round((pose.y_m - self.world.y_min_m) / self.step_m)
        t = round(pose.theta_deg / self.params.step_deg) % self.nt
        return self.encode(min(max(i, 0), self.nx - 1), min(max(j, 0), self.ny - 1), t)

    def pose(self, state: int) -> Pose:
        """The pose of a lattice state, heading in degrees wrapped to (−180, 180]."""
        i, j, t = self.decode(state)
        deg = t * self.params.step_deg
        return Pose(float(self.xs[i]), float(self.ys[j]), deg - 360.0 if deg > 180.0 else deg)

    def position_m(self, state: int) -> tuple[float, float]:
        i, j, _ = self.decode(state)
        return float(self.xs[i]), float(self.ys[j])

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(nx, ny) arrays of the x and y of every lattice position."""
        return np.meshgrid(self.xs, self.ys, indexing="ij")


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
        clearance = [point_rect_distance(x, y, _rect(o)) for o in world.obstacles]
        for c in clearance:
            self.free &= c >= radius_m - EPS_M
        self.step_ok = np.zeros((lat.nx, lat.ny, lat.nt), dtype=bool)
        for t, (a, b) in enumerate(lat.primitives):
            src = (slice(max(0, -a), lat.nx - max(0, a)), slice(max(0, -b), lat.ny - max(0, b)))
            dst = (slice(max(0, a), lat.nx - max(0, -a)), slice(max(0, b), lat.ny - max(0, -b)))
            ok = self.free[src] & self.free[dst]
            for o, c in zip(world.obstacles, clearance, strict=True):
                # only a step starting within radius + step length of the obstacle can sweep into it
                near = ok & (c[src] < radius_m + lat.step_length_m[t])
                ok[near] = segment_rect_distance(x[src][near], y[src][near], x[dst][near], y[dst][near],
                                                 _rect(o)) >= radius_m - EPS_M
            self.step_ok[src + (t,)] = ok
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
