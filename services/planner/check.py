"""An independent check of a plan, recomputed from its poses in floats.

Written apart from the planner: it uses none of the planner's lattice, masks,
tables or geometry, only the input types (map, parameters, plan) and the
rules of docs/thesis.md §7 and docs/planner.md, re-derived here from the poses in
metres and degrees. ``check_plan`` returns every violation found, each a
:class:`Violation` (a string with a ``kind``: ``"distance"``, ``"bearing"``,
...); an empty list means the plan is valid.

Tolerances are looser (1e-6) than the planner's (1e-9), so that a plan the
planner built exactly at a limit (robots touching an obstacle) passes, while
any real violation does not.
"""

from __future__ import annotations

import math

from services.planner.params import PlannerParams
from services.planner.result import PlanResult
from services.planner.scenario import Pose
from shared.maps import WorldMap

TOL = 1e-6          # metres, degrees and cost units alike
#: the kinds of the visibility constraints (docs/thesis.md §7), as opposed to collisions and plan form
VISIBILITY = frozenset({"distance", "bearing", "marker_angle", "view_angle", "line_of_sight"})
SIGHT_EPS = 1e-9    # a sight line this close to an obstacle touches it, and is blocked


class Violation(str):
    """One broken rule: its text, and its ``kind`` (border, obstacle, overlap, distance, bearing,
    marker_angle, view_angle, line_of_sight, start, step, goal, cost)."""

    kind: str

    def __new__(cls, kind: str, text: str) -> Violation:
        v = super().__new__(cls, text)
        v.kind = kind
        return v

    def within(self, prefix: str) -> Violation:
        """The same violation, its text prefixed by where it was found."""
        return Violation(self.kind, f"{prefix}: {self}")


def check_plan(world: WorldMap, params: PlannerParams, plan: PlanResult, humanoid_start: Pose,
               karel_start: Pose, humanoid_goal: Pose) -> list[Violation]:
    """Violations of a plan for the request (start poses, goal); [] when valid.

    A "no path" result has no configurations and is not checked.
    """
    if plan.status != "ok":
        return []
    out = []
    for name, requested, used in (("humanoid", humanoid_start, plan.humanoid_start),
                                  ("karel", karel_start, plan.karel_start)):
        out += [v.within(f"start: {name}") for v in _start_problems(world, params, requested, used)]
    configs = [(plan.humanoid_start, plan.karel_start)] + [(s.humanoid, s.karel) for s in plan.steps]
    for i, (hum, kar) in enumerate(configs):
        out += [v.within(f"configuration {i}") for v in configuration_problems(world, params, hum, kar)]
    cost = 0.0
    for i, step in enumerate(plan.steps, 1):
        (hum0, kar0), (hum1, kar1) = configs[i - 1], configs[i]
        problems, step_cost = transition_problems(world, params, step.action, hum0, kar0, hum1, kar1)
        out += [v.within(f"step {i} ({step.action})") for v in problems]
        cost += step_cost
    final = configs[-1][0]
    miss = math.hypot(final.x_m - humanoid_goal.x_m, final.y_m - humanoid_goal.y_m)
    if miss > params.goal_tolerance_m + TOL:
        out.append(Violation("goal", f"goal: the humanoid ends {miss:.3f} m from the goal (tolerance {params.goal_tolerance_m} m)"))
    goal_heading = round(humanoid_goal.theta_deg / params.step_deg) * params.step_deg
    if abs(_wrap_deg(final.theta_deg - goal_heading)) > TOL:
        out.append(Violation("goal", f"goal: the humanoid ends at heading {final.theta_deg:g}°, not {goal_heading:g}°"))
    if plan.cost is None or abs(plan.cost - cost) > TOL * max(1.0, cost):
        out.append(Violation("cost", f"cost: reported {plan.cost}, the steps add up to {cost:.9f}"))
    return out


def configuration_problems(world: WorldMap, params: PlannerParams, hum: Pose, kar: Pose) -> list[Violation]:
    """Every docs/thesis.md §7 constraint the configuration breaks."""
    p = params
    out = []
    for name, pose, r in (("humanoid", hum, p.humanoid_radius_m + p.clearance_m),
                          ("karel", kar, p.karel_radius_m + p.clearance_m)):
        if (pose.x_m - r < world.x_min_m - TOL or pose.x_m + r > world.x_max_m + TOL
                or pose.y_m - r < world.y_min_m - TOL or pose.y_m + r > world.y_max_m + TOL):
            out.append(Violation("border", f"{name} crosses the map border"))
        for o in world.obstacles:
            if _point_box_distance(pose.x_m, pose.y_m, o) < r - TOL:
                out.append(Violation("obstacle", f"{name} overlaps obstacle {o.name}"))
    centres = math.hypot(hum.x_m - kar.x_m, hum.y_m - kar.y_m)
    if centres < p.humanoid_radius_m + p.karel_radius_m - TOL:
        out.append(Violation("overlap", f"the robots overlap (centres {centres:.4f} m apart)"))
    th_r = math.radians(kar.theta_deg)
    cam_x, cam_y = kar.x_m + p.camera_offset_m * math.cos(th_r), kar.y_m + p.camera_offset_m * math.sin(th_r)
    # docs/thesis.md §2, with the camera point written out: d along Karel's heading, e to its right
    d = (hum.x_m - cam_x) * math.cos(th_r) + (hum.y_m - cam_y) * math.sin(th_r)
    e = (hum.x_m - cam_x) * math.sin(th_r) - (hum.y_m - cam_y) * math.cos(th_r)
    distance = math.hypot(hum.x_m - cam_x, hum.y_m - cam_y)
    if not p.d_min_m - TOL <= distance <= p.d_max_m + TOL:
        out.append(Violation("distance", f"camera–marker distance {distance:.4f} m outside [{p.d_min_m}, {p.d_max_m}] m"))
    bearing = math.degrees(math.atan2(e, d))
    if abs(bearing) > p.cam_fov_max_deg + TOL:
        out.append(Violation("bearing", f"marker bearing {bearing:.2f}° outside the field of view ±{p.cam_fov_max_deg}°"))
    psi = _wrap_deg(hum.theta_deg - kar.theta_deg)
    if abs(psi) > p.marker_angle_max_deg + TOL:
        out.append(Violation("marker_angle", f"marker angle {psi:.2f}° beyond ±{p.marker_angle_max_deg}°"))
    if p.view_angle_max_deg is not None:
        # the camera's direction seen from the marker, against the marker's outward normal (−heading)
        to_camera = math.degrees(math.atan2(cam_y - hum.y_m, cam_x - hum.x_m))
        view = _wrap_deg(to_camera - (hum.theta_deg + 180.0))
        if abs(view) > p.view_angle_max_deg + TOL:
            out.append(Violation("view_angle", f"view angle {view:.2f}° beyond ±{p.view_angle_max_deg}°"))
    for o in world.obstacles:   # touching an edge blocks the view, as in the planner (pairs.LineOfSight)
        if _segment_enters_box(cam_x, cam_y, hum.x_m, hum.y_m, o, shrink=-SIGHT_EPS):
            out.append(Violation("line_of_sight", f"line of sight crosses obstacle {o.name}"))
    return out


def step_length_m(theta_deg: float, params: PlannerParams) -> float:
    """The length of a straight step at a heading, by the rule of docs/planner.md §2: L on the
    multiples of 60°, √3·L on the odd multiples of 30° (the triangular lattice's steps)."""
    sixty = theta_deg / 60.0
    return params.step_m if abs(sixty - round(sixty)) < 1e-9 else math.sqrt(3) * params.step_m


def straight_step(theta_deg: float, params: PlannerParams) -> tuple[float, float]:
    """The forward step (dx, dy) in metres at a heading: its length, exactly along the heading."""
    length = step_length_m(theta_deg, params)
    return length * math.cos(math.radians(theta_deg)), length * math.sin(math.radians(theta_deg))


def lattice_point(world: WorldMap, params: PlannerParams, x_m: float, y_m: float) -> bool:
    """Is (x, y) a point of the triangular lattice (docs/planner.md §2) inside the map's border?
    Row j at y_min + j·L·√3/2; in row j the points lie at x_min + (k + j/2)·L for integer k."""
    row = (y_m - world.y_min_m) / (params.step_m * math.sqrt(3) / 2)
    column = (x_m - world.x_min_m) / params.step_m - round(row) / 2
    return (abs(row - round(row)) < TOL and abs(column - round(column)) < TOL
            and world.x_min_m - TOL <= x_m <= world.x_max_m + TOL and world.y_min_m - TOL <= y_m <= world.y_max_m + TOL)


def transition_problems(world: WorldMap, params: PlannerParams, action: str, hum0: Pose, kar0: Pose,
                        hum1: Pose, kar1: Pose) -> tuple[list[Violation], float]:
    """What is wrong with one step (its end configurations aside) and its cost (thesis 3.8).

    The step must be the named action: the named robot moved along its heading
    by the step's length (or turned by ±Δθ in place), the other did not move, and the
    mover's swept disc stays off the obstacles and off the other robot.
    """
    p = params
    robot, _, move = action.partition("_")
    if robot not in ("humanoid", "karel") or move not in ("forward", "backward", "turn_right", "turn_left"):
        return [Violation("step", f"unknown action {action!r}")], 0.0
    before, after, still0, still1 = (hum0, hum1, kar0, kar1) if robot == "humanoid" else (kar0, kar1, hum0, hum1)
    k_forward, k_backward, k_turn, length = ((p.K1, p.K2, p.K3, p.L_hum_m) if robot == "humanoid"
                                             else (p.K4, p.K5, p.K6, p.L_rob_m))
    radius = (p.humanoid_radius_m if robot == "humanoid" else p.karel_radius_m) + p.clearance_m
    out = []
    if not _same(still0, still1):
        out.append(Violation("step", "the other robot moved too"))
    dx, dy = after.x_m - before.x_m, after.y_m - before.y_m
    turned = _wrap_deg(after.theta_deg - before.theta_deg)
    if move.startswith("turn"):
        want = -p.step_deg if move == "turn_right" else p.step_deg
        if math.hypot(dx, dy) > TOL:
            out.append(Violation("step", f"a turn moved the {robot} by {math.hypot(dx, dy):.4f} m"))
        if abs(_wrap_deg(turned - want)) > TOL:
            out.append(Violation("step", f"turned by {turned:g}°, expected {want:g}°"))
        return out, k_turn * math.radians(p.step_deg) * length / 2
    if abs(turned) > TOL:
        out.append(Violation("step", f"a straight step turned the {robot} by {turned:g}°"))
    ux, uy = straight_step(before.theta_deg, p)
    sign = 1 if move == "forward" else -1
    if math.hypot(dx - sign * ux, dy - sign * uy) > TOL:
        out.append(Violation("step", f"moved by ({dx:.4f}, {dy:.4f}) m, expected ({sign * ux:.4f}, {sign * uy:.4f})"))
    for o in world.obstacles:
        if _segment_box_distance(before.x_m, before.y_m, after.x_m, after.y_m, o) < radius - TOL:
            out.append(Violation("obstacle", f"the {robot} sweeps into obstacle {o.name}"))
    gap = _point_segment_distance(still0.x_m, still0.y_m, before.x_m, before.y_m, after.x_m, after.y_m)
    if gap < p.humanoid_radius_m + p.karel_radius_m - TOL:
        out.append(Violation("overlap", f"the {robot} sweeps into the other robot"))
    step_length = math.hypot(dx, dy)
    return out, (k_forward if move == "forward" else k_backward) * step_length


def _start_problems(world: WorldMap, params: PlannerParams, requested: Pose, used: Pose) -> list[Violation]:
    out = []
    if not lattice_point(world, params, used.x_m, used.y_m):
        out.append(Violation("start", f"starts off the lattice at ({used.x_m}, {used.y_m})"))
    if abs(_wrap_deg(used.theta_deg - round(used.theta_deg / params.step_deg) * params.step_deg)) > TOL:
        out.append(Violation("start", f"starts at heading {used.theta_deg}°, not a multiple of {params.step_deg}°"))
    # nearest: no neighbour of the start on the lattice (the six at L, every 60°) is nearer to the request
    # (the neighbours bound the start's Voronoi cell)
    miss = math.hypot(used.x_m - requested.x_m, used.y_m - requested.y_m)
    nearer = [(used.x_m + params.step_m * math.cos(math.radians(a)), used.y_m + params.step_m * math.sin(math.radians(a)))
              for a in range(0, 360, 60)]
    nearer = [q for q in nearer if lattice_point(world, params, *q)
              and math.hypot(q[0] - requested.x_m, q[1] - requested.y_m) < miss - TOL]
    if nearer or abs(_wrap_deg(used.theta_deg - requested.theta_deg)) > params.step_deg / 2 + TOL:
        out.append(Violation("start", f"starts at {used}, not the lattice pose nearest {requested}"))
    return out


def _same(a: Pose, b: Pose) -> bool:
    return abs(a.x_m - b.x_m) <= TOL and abs(a.y_m - b.y_m) <= TOL and abs(_wrap_deg(a.theta_deg - b.theta_deg)) <= TOL


def _wrap_deg(angle: float) -> float:
    """To [−180, 180)."""
    return (angle + 180.0) % 360.0 - 180.0


def _point_box_distance(x: float, y: float, o) -> float:
    return math.hypot(max(o.x_min_m - x, 0.0, x - o.x_max_m), max(o.y_min_m - y, 0.0, y - o.y_max_m))


def _point_segment_distance(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    ux, uy = bx - ax, by - ay
    length2 = ux * ux + uy * uy
    t = 0.0 if length2 == 0 else min(1.0, max(0.0, ((px - ax) * ux + (py - ay) * uy) / length2))
    return math.hypot(px - ax - t * ux, py - ay - t * uy)


def _segment_box_distance(ax: float, ay: float, bx: float, by: float, o) -> float:
    """0 when the segment meets the box; else the least endpoint–box or corner–segment distance."""
    if _segment_enters_box(ax, ay, bx, by, o, shrink=0.0):
        return 0.0
    corners = ((o.x_min_m, o.y_min_m), (o.x_min_m, o.y_max_m), (o.x_max_m, o.y_min_m), (o.x_max_m, o.y_max_m))
    return min([_point_box_distance(ax, ay, o), _point_box_distance(bx, by, o)]
               + [_point_segment_distance(cx, cy, ax, ay, bx, by) for cx, cy in corners])


def _segment_enters_box(ax: float, ay: float, bx: float, by: float, o, shrink: float = TOL) -> bool:
    """Does the segment reach the box shrunk by ``shrink`` on every side? (The parameter
    interval of the segment inside both slabs is not empty.)"""
    lo, hi = 0.0, 1.0
    for p0, p1, b0, b1 in ((ax, bx, o.x_min_m + shrink, o.x_max_m - shrink),
                           (ay, by, o.y_min_m + shrink, o.y_max_m - shrink)):
        delta = p1 - p0
        if abs(delta) < 1e-15:
            if not b0 <= p0 <= b1:
                return False
        else:
            t0, t1 = sorted(((b0 - p0) / delta, (b1 - p0) / delta))
            lo, hi = max(lo, t0), min(hi, t1)
    return lo <= hi
