"""The team constraints between the two robots (docs/thesis.md §2 and §7, thesis 3.2).

With Δx, Δy the humanoid's centre minus Karel's centre (metres, frame W), the
humanoid relative to Karel's camera is

    d = Δx·cos θ_R + Δy·sin θ_R − D_C      (depth along Karel's heading)
    e = Δx·sin θ_R − Δy·cos θ_R            (lateral, positive to Karel's right)
    ψ = wrap(θ_H − θ_R)

and the marker (at the humanoid's centre) must satisfy

    distance       D_min ≤ √(d² + e²) ≤ D_max
    field of view  |atan2(e, d)| ≤ α_cam_max
    marker angle   |ψ| ≤ α_mar_max
    view angle     |wrap(ψ + atan2(e, d))| ≤ view_angle_max   (optional, see PlannerParams)
    no overlap     √(Δx² + Δy²) ≥ r_H + r_K

These depend on the lattice offset and the two headings only, so PairTable
tabulates them once. Line of sight depends on where the team is and is
computed lazily (LineOfSight).
"""

from __future__ import annotations

import math
from array import array

import numpy as np

from services.planner.actions import (
    HUMANOID_BACKWARD,
    HUMANOID_FORWARD,
    HUMANOID_LEFT,
    HUMANOID_RIGHT,
    KAREL_BACKWARD,
    KAREL_FORWARD,
    KAREL_LEFT,
    KAREL_RIGHT,
)
from services.planner.lattice import EPS_M, Lattice
from services.planner.params import PlannerParams
from services.planner.shapes import point_segment_distance
from shared.geometry import wrap

EPS_RAD = 1e-9
CACHE_LIMIT = 2_000_000     # line-of-sight results kept (~200 MB); then the cache starts afresh


def pair_conditions(dx_m, dy_m, theta_h, theta_r, params: PlannerParams) -> dict[str, np.ndarray]:
    """Each team constraint between the robots, True where satisfied (arrays broadcast)."""
    d = dx_m * np.cos(theta_r) + dy_m * np.sin(theta_r) - params.camera_offset_m
    e = dx_m * np.sin(theta_r) - dy_m * np.cos(theta_r)
    psi = wrap(theta_h - theta_r)
    bearing = np.arctan2(e, d)
    distance = np.hypot(d, e)
    conditions = {
        "distance": (distance >= params.d_min_m - EPS_M) & (distance <= params.d_max_m + EPS_M),
        "field of view": np.abs(bearing) <= math.radians(params.cam_fov_max_deg) + EPS_RAD,
        "marker angle": np.abs(psi) <= math.radians(params.marker_angle_max_deg) + EPS_RAD,
        "no overlap": np.hypot(dx_m, dy_m) >= params.humanoid_radius_m + params.karel_radius_m - EPS_M,
    }
    if params.view_angle_max_deg is not None:
        conditions["view angle"] = np.abs(wrap(psi + bearing)) <= math.radians(params.view_angle_max_deg) + EPS_RAD
    return conditions


class PairTable:
    """Validity of every relative placement and of every action from it.

    A placement is the humanoid's lattice offset (dx, dy) axial cells from Karel and
    the two headings (t_h, t_r), encoded as ``key(dx, dy, t_h, t_r)``.
    ``ok[key]`` is 1 when it satisfies all constraints of :func:`pair_conditions`.
    ``moves[key]`` has bit a (actions.py) set when action a from that
    placement leads to a placement that is ok, and, for a straight step, the
    moving disc stays clear of the other all along the step, not only at its
    ends. What depends on where the team is (the map) is not in this table.
    """

    def __init__(self, lattice: Lattice, params: PlannerParams):
        self.lattice, self.params = lattice, params
        # an axial offset (dx, dy) is at least max(|dx|, |dy|)·L·√3/2 long, so this radius holds every
        # offset within reach of the camera, plus one step's margin for the moves
        self.pad = max(max(abs(a), abs(b)) for a, b in lattice.primitives)
        reach = (params.d_max_m + params.camera_offset_m) / lattice.row_m
        self.radius = math.ceil(reach + 1e-9) + self.pad
        self.width = w = 2 * self.radius + 1
        nt = lattice.nt
        cells = np.arange(-self.radius, self.radius + 1)
        dx_m, dy_m = lattice.offset_m(cells[:, None], cells[None, :])
        theta = np.array(lattice.heading_rad)
        conditions = pair_conditions(dx_m[:, :, None, None], dy_m[:, :, None, None],
                                     theta[None, None, :, None], theta[None, None, None, :], params)
        ok = np.logical_and.reduce([np.broadcast_to(c, (w, w, nt, nt)) for c in conditions.values()])
        self.ok = bytes(ok.ravel())
        self.moves = bytes(self._moves(ok).ravel())

    def _moves(self, ok: np.ndarray) -> np.ndarray:
        lat, p, r, w, pad = self.lattice, self.params, self.radius, self.width, self.pad
        padded = np.pad(ok, ((pad, pad), (pad, pad), (0, 0), (0, 0)))        # False beyond the table
        cells = np.arange(w) - r
        px, py = lat.offset_m(cells[:, None], cells[None, :])
        clearance = p.humanoid_radius_m + p.karel_radius_m - EPS_M

        def ok_shifted(sx: int, sy: int) -> np.ndarray:
            """ok at the offset shifted by (sx, sy) cells, all headings."""
            return padded[pad + sx:pad + sx + w, pad + sy:pad + sy + w]

        def apart(sx: int, sy: int) -> np.ndarray:
            """(W, W): moving the offset by (sx, sy) cells keeps the discs apart all along the step."""
            sx_m, sy_m = lat.offset_m(sx, sy)
            return point_segment_distance(0.0, 0.0, px, py, px + sx_m, py + sy_m) >= clearance

        bits = np.zeros(ok.shape, dtype=np.uint8)
        for t, (a, b) in enumerate(lat.primitives):
            # humanoid steps at heading t move the offset by ±v_t, Karel's by ∓v_t
            bits[:, :, t, :] |= _bits(ok_shifted(a, b)[:, :, t, :] & apart(a, b)[:, :, None], HUMANOID_FORWARD)
            bits[:, :, t, :] |= _bits(ok_shifted(-a, -b)[:, :, t, :] & apart(-a, -b)[:, :, None], HUMANOID_BACKWARD)
            bits[:, :, :, t] |= _bits(ok_shifted(-a, -b)[:, :, :, t] & apart(-a, -b)[:, :, None], KAREL_FORWARD)
            bits[:, :, :, t] |= _bits(ok_shifted(a, b)[:, :, :, t] & apart(a, b)[:, :, None], KAREL_BACKWARD)
        # turns: heading t − 1 (right, clockwise) or t + 1 (left)
        bits |= _bits(np.roll(ok, 1, axis=2), HUMANOID_RIGHT)
        bits |= _bits(np.roll(ok, -1, axis=2), HUMANOID_LEFT)
        bits |= _bits(np.roll(ok, 1, axis=3), KAREL_RIGHT)
        bits |= _bits(np.roll(ok, -1, axis=3), KAREL_LEFT)
        return bits

    def key(self, dx: int, dy: int, t_h: int, t_r: int) -> int:
        nt = self.lattice.nt
        return (((dx + self.radius) * self.width + (dy + self.radius)) * nt + t_h) * nt + t_r

    def failed(self, dx: int, dy: int, t_h: int, t_r: int) -> list[str]:
        """Names of the constraints the placement violates, with the offending values."""
        p, lat = self.params, self.lattice
        th, tr = lat.heading_rad[t_h], lat.heading_rad[t_r]
        dxm, dym = lat.offset_m(dx, dy)
        d = dxm * math.cos(tr) + dym * math.sin(tr) - p.camera_offset_m
        e = dxm * math.sin(tr) - dym * math.cos(tr)
        psi = float(wrap(th - tr))
        bearing = math.atan2(e, d)
        detail = {
            "distance": f"camera–marker distance {math.hypot(d, e):.3f} m outside [{p.d_min_m:g}, {p.d_max_m:g}] m",
            "field of view": f"marker bearing {math.degrees(bearing):.1f}° beyond cam_fov_max "
                             f"{p.cam_fov_max_deg:g}°",
            "marker angle": f"marker angle θ_H − θ_R = {math.degrees(psi):.1f}° beyond marker_angle_max "
                            f"{p.marker_angle_max_deg:g}°",
            "no overlap": f"humanoid and Karel overlap (centres {math.hypot(dxm, dym):.3f} m apart)",
            "view angle": f"view angle {math.degrees(float(wrap(psi + bearing))):.1f}° beyond view_angle_max "
                          f"{p.view_angle_max_deg}°",
        }
        conditions = pair_conditions(dxm, dym, th, tr, p)
        return [detail[name] for name, good in conditions.items() if not bool(good)]


class LineOfSight:
    """Line of sight [reconstructed]: the segment camera → marker meets no obstacle.

    Touching an obstacle's edge counts as blocked. ``clear(h, k)`` takes the
    two robots' lattice states of a configuration that keeps the distance
    limit; results are cached. A humanoid farther than D_max from every
    obstacle is always in sight (the segment is no longer than D_max):
    ``near_state[h]`` is 0 then (the search tests it before asking), and only
    the obstacles within D_max of the humanoid are tried.

    ``cache`` is the cache itself, keyed by ``(h // nt)·N + k`` (the humanoid's
    position index, Karel's state): reading a key it does not hold computes and
    stores it, so ``cache[key]`` is the answer for a near humanoid (the search
    reads it so, without a call).
    """

    def __init__(self, lattice: Lattice, params: PlannerParams):
        self.lattice = lattice
        self.nt, self.n = nt, n = lattice.nt, lattice.n_states
        self.rects = [(o.name, o.x_min_m - EPS_M, o.x_max_m + EPS_M, o.y_min_m - EPS_M, o.y_max_m + EPS_M)
                      for o in lattice.world.obstacles]
        self.camera_dx = [params.camera_offset_m * math.cos(th) for th in lattice.heading_rad]
        self.camera_dy = [params.camera_offset_m * math.sin(th) for th in lattice.heading_rad]
        x, y = lattice.grid()
        self.x, self.y = array("d", x.ravel().tobytes()), array("d", y.ravel().tobytes())  # by position i·ny + j
        # within D_max of the obstacle (the sight line's rectangles are EPS_M larger: 4·EPS_M covers that)
        within = [(c <= params.d_max_m + 4 * EPS_M).ravel() for c in lattice.obstacle_distance]
        near = np.logical_or.reduce(within) if within else np.zeros(x.size, dtype=bool)
        self.near = bytes(near)
        self.near_state = bytes(np.repeat(near, self.nt))             # by lattice state
        # per position, the obstacles within D_max as a bit code; with more than 62 obstacles, all of them
        boxes = [r[1:] for r in self.rects]
        if len(within) <= 62:
            code = sum((w.astype(np.int64) << n for n, w in enumerate(within)), np.zeros(x.size, dtype=np.int64))
            codes = np.sort(code)                                     # not np.unique: it imports numpy.ma (20 ms)
            codes = codes[np.append(True, codes[1:] != codes[:-1])].tolist()
            sets = {c: tuple(r for n, r in enumerate(boxes) if c >> n & 1) for c in codes}
        else:
            code, sets = np.zeros(x.size, dtype=np.int64), {0: tuple(boxes)}
        code = array("q", code.tobytes())                             # by position index
        px, py, cdx, cdy = self.x, self.y, self.camera_dx, self.camera_dy

        def see(key: int) -> bool:
            """Compute, store and return the line of sight for cache key hp·N + k."""
            if len(cache) >= CACHE_LIMIT:
                cache.clear()
            hp, k = divmod(key, n)
            kp, kt = divmod(k, nt)
            ax, ay, bx, by = px[kp] + cdx[kt], py[kp] + cdy[kt], px[hp], py[hp]
            lox, hix = (ax, bx) if ax < bx else (bx, ax)
            loy, hiy = (ay, by) if ay < by else (by, ay)
            for x0, x1, y0, y1 in sets[code[hp]]:
                if lox <= x1 and hix >= x0 and loy <= y1 and hiy >= y0 and _segment_meets(ax, ay, bx, by,
                                                                                           x0, x1, y0, y1):
                    cache[key] = False
                    return False
            cache[key] = True
            return True

        self.cache = cache = _ComputingDict(see)

    def segment(self, h: int, k: int) -> tuple[float, float, float, float]:
        """(camera x, camera y, marker x, marker y) in metres."""
        kp, kt = divmod(k, self.nt)
        hp = h // self.nt
        return self.x[kp] + self.camera_dx[kt], self.y[kp] + self.camera_dy[kt], self.x[hp], self.y[hp]

    def clear(self, h: int, k: int) -> bool:
        hp = h // self.nt
        return not self.near[hp] or self.cache[hp * self.n + k]

    def blocker(self, h: int, k: int) -> str | None:
        """The name of the first obstacle the sight line meets, or None (any configuration)."""
        ax, ay, bx, by = self.segment(h, k)
        for name, x0, x1, y0, y1 in self.rects:
            if min(ax, bx) <= x1 and max(ax, bx) >= x0 and min(ay, by) <= y1 and max(ay, by) >= y0 \
                    and _segment_meets(ax, ay, bx, by, x0, x1, y0, y1):
                return name
        return None


class _ComputingDict(dict):
    """A dict whose missing keys are computed by ``compute(key)`` (which stores them)."""

    __slots__ = ("compute",)

    def __init__(self, compute) -> None:
        super().__init__()
        self.compute = compute

    def __missing__(self, key: int) -> bool:
        return self.compute(key)


def _bits(mask: np.ndarray, bit: int) -> np.ndarray:
    return mask.astype(np.uint8) << bit


def _segment_meets(ax: float, ay: float, bx: float, by: float, x0: float, x1: float, y0: float, y1: float) -> bool:
    """Liang–Barsky: does segment a→b have a point in the closed box [x0, x1] × [y0, y1]?"""
    t_in, t_out = 0.0, 1.0
    for p, dp, lo, hi in ((ax, bx - ax, x0, x1), (ay, by - ay, y0, y1)):
        if dp == 0.0:
            if p < lo or p > hi:
                return False
            continue
        ta, tb = (lo - p) / dp, (hi - p) / dp
        if ta > tb:
            ta, tb = tb, ta
        t_in, t_out = max(t_in, ta), min(t_out, tb)
        if t_in > t_out:
            return False
    return True
