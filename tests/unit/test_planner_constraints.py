"""The planner's constraints and lattice, each against an independent computation."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from services.planner.actions import HUMANOID_FORWARD
from services.planner.check import VISIBILITY, configuration_problems, straight_step, transition_problems
from services.planner.heuristic import INF, SoloCostToGo, chains_of
from services.planner.lattice import Lattice, SoloSpace, StepCosts, heading_primitive
from services.planner.pairs import PairTable
from services.planner.params import STEP_DEG_ALLOWED, PlannerParams
from services.planner.scenario import Pose
from services.planner.team import TeamGraph
from shared.maps import Obstacle, WorldMap

THESIS = WorldMap(0.0, 7.5, 0.0, 7.0, "thesis", (Obstacle("O1", 2.0, 2.6, 0.0, 3.5),
                                                 Obstacle("O2", 3.8, 7.5, 2.4, 3.0),
                                                 Obstacle("O3", 1.0, 5.0, 4.8, 5.4)))
OPEN = WorldMap(0.0, 3.0, 0.0, 3.0, "open")


# --- lattice steps ---------------------------------------------------------------------------

@pytest.mark.parametrize("deg, expected", [
    (0, (1, 0)), (30, (1, 1)), (60, (0, 1)), (90, (-1, 2)), (150, (-2, 1)), (180, (-1, 0)), (270, (1, -2)),
    (330, (2, -1)),
])
def test_heading_steps(deg, expected):
    assert heading_primitive(math.radians(deg)) == expected


@pytest.mark.parametrize("step_deg", STEP_DEG_ALLOWED)
def test_every_step_goes_exactly_along_its_heading_as_the_checkers_rule_says(step_deg):
    p = PlannerParams(step_deg=step_deg)
    lat = Lattice(OPEN, p)
    half = lat.nt // 2
    for t, (a, b) in enumerate(lat.primitives):
        assert lat.primitives[(t + half) % lat.nt] == (-a, -b)
        dx, dy = lat.offset_m(a, b)
        assert (dx, dy) == pytest.approx(straight_step(t * step_deg, p), abs=1e-12)
        assert math.hypot(dx, dy) == pytest.approx(p.step_m * (1.0 if t * step_deg % 60 == 0 else math.sqrt(3)))
        assert abs(math.remainder(math.atan2(dy, dx) - lat.heading_rad[t], 2 * math.pi)) < 1e-12


@pytest.mark.parametrize("step_deg", [45.0, 90.0, 15.0, 35.0])
def test_heading_steps_the_lattice_cannot_hold_are_refused(step_deg):
    p = PlannerParams(step_deg=step_deg)
    with pytest.raises(ValueError, match=r"step_deg must be one of 30, 60 .*got " + f"{step_deg:g}"):
        p.validate()
    with pytest.raises(ValueError, match="step_deg must be one of 30, 60"):
        Lattice(OPEN, p)


def test_lattice_positions_form_a_triangular_lattice_covering_the_map():
    lat = Lattice(THESIS, PlannerParams())
    x, y = lat.grid()
    i, j = 100, 101
    for (a, b) in lat.primitives[::2]:                 # the six neighbours are all L away
        assert math.hypot(x[i + a, j + b] - x[i, j], y[i + a, j + b] - y[i, j]) == pytest.approx(0.02)
    assert y[0, 0] == 0.0 and y[0, -1] <= 7.0 < y[0, -1] + lat.row_m
    for row in (0, 1, lat.ny - 1):                       # every row spans the map's width
        xs = x[lat.inside[:, row], row]
        assert xs.min() < 0.02 and xs.max() > 7.5 - 0.02 and (xs >= 0.0).all() and (xs <= 7.5).all()


def test_step_costs_follow_thesis_3_8():
    p = PlannerParams(K1=2.0, K2=3.0, K3=5.0)
    costs = StepCosts.of(Lattice(OPEN, p), p.K1, p.K2, p.K3, p.L_hum_m)
    assert costs.forward[0] == round(2.0 * 0.02 / 1e-9)
    assert costs.backward[1] == round(3.0 * math.sqrt(3) * 0.02 / 1e-9)    # 30°: √3·L
    assert costs.turn == round(5.0 * math.radians(30) * 0.4 / 2 / 1e-9)


# --- one robot on the map ----------------------------------------------------------------------

def test_free_cells_match_the_simulators_arena():
    lat = Lattice(THESIS, PlannerParams(step_m=0.05))
    arena = THESIS.arena()
    x, y = lat.grid()
    for radius in (0.12, 0.15):
        space = SoloSpace(lat, radius)
        for i in range(0, lat.nx, 3):
            for j in range(0, lat.ny, 3):
                margin = min([o.distance(x[i, j], y[i, j]) for o in arena.obstacles]
                             + [x[i, j], 7.5 - x[i, j], y[i, j], 7.0 - y[i, j]]) - radius
                if abs(margin) > 1e-6:           # exact contact is float noise either way
                    assert space.free[i, j] == arena.disc_free(x[i, j], y[i, j], radius), (i, j, radius)


def test_steps_match_the_checkers_swept_disc():
    p = PlannerParams(step_m=0.05)
    lat = Lattice(THESIS, p)
    space = SoloSpace(lat, p.humanoid_radius_m)
    far = Pose(100.0, 100.0, 0.0)
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(3000):
        i, j, t = rng.integers(lat.nx), rng.integers(lat.ny), rng.integers(lat.nt)
        a, b = lat.primitives[t]
        if not (0 <= i + a < lat.nx and 0 <= j + b < lat.ny and space.free[i, j] and space.free[i + a, j + b]):
            continue
        before = lat.pose(lat.encode(i, j, t))
        after = lat.pose(lat.encode(i + a, j + b, t))
        problems, _ = transition_problems(THESIS, p, "humanoid_forward", before, far, after, far)
        assert space.step_ok[i, j, t] == (not problems), (before, problems)
        checked += 1
    assert checked > 1000


def test_a_step_cannot_jump_a_wall_thinner_than_a_step():
    wall = WorldMap(0.0, 1.0, 0.0, 1.0, "wall", (Obstacle("W", 0.52, 0.53, 0.0, 1.0),))
    lat = Lattice(wall, PlannerParams(step_m=0.1, step_deg=60.0))
    space = SoloSpace(lat, 0.01)
    i, j = lat.nearest_cell(0.5, 0.5)
    assert lat.x[i, j] == pytest.approx(0.5) and lat.x[i + 1, j] == pytest.approx(0.6)
    assert space.free[i, j] and space.free[i + 1, j]    # both ends clear of the 1 cm wall
    assert not space.step_ok[i, j, 0]                   # but the step from x = 0.5 to 0.6 crosses it
    assert space.step_ok[i - 1, j, 0] and not space.backward_ok[lat.encode(i + 1, j, 0)]


# --- the two robots ---------------------------------------------------------------------------

def placement_ok(table: PairTable, di: int, dj: int, th_deg: float, tr_deg: float) -> bool:
    """The table's verdict on the humanoid (di, dj) axial cells from Karel (L = 0.02 m: x = (di + dj/2)·L,
    y = dj·L·√3/2), at the two headings."""
    dt = table.params.step_deg
    return bool(table.ok[table.key(di, dj, round(th_deg / dt), round(tr_deg / dt))])


@pytest.fixture(scope="module")
def thesis_pairs() -> PairTable:
    return PairTable(Lattice(OPEN, PlannerParams()), PlannerParams())


@pytest.mark.parametrize("di, dj, th, tr, ok", [
    (34, 0, 0, 0, True),      # 0.68 m ahead: camera–marker 0.60 m = D_max (D_C = 0.08 m)
    (35, 0, 0, 0, False),     # 0.62 m
    (14, 0, 0, 0, True),      # 0.28 m: 0.20 m = D_min
    (13, 0, 0, 0, False),     # 0.18 m
    (11, 17, 0, 0, True),     # (0.39, 0.294) m: bearing −43.5° (left of Karel: e < 0), within α_cam_max = 45°
    (28, -17, 0, 0, True),    # (0.39, −0.294) m: +43.5°
    (10, 17, 0, 0, False),    # (0.37, 0.294) m: −45.4°
    (20, 0, 30, 0, True),     # 0.40 m ahead, marker angle 30°
    (20, 0, 60, 0, False),    # 60° > α_mar_max = 45°
    (-12, 24, 90, 90, True),  # 0.416 m straight up, both facing up
    (-12, 24, 90, 0, False),  # the marker at bearing −90°
])
def test_pair_constraints(thesis_pairs, di, dj, th, tr, ok):
    assert placement_ok(thesis_pairs, di, dj, th, tr) == ok


def test_robots_may_not_overlap():
    p = PlannerParams(d_min_m=0.0)
    table = PairTable(Lattice(OPEN, p), p)
    assert placement_ok(table, 14, 0, 0, 0)             # centres 0.28 m ≥ 0.12 + 0.15
    assert not placement_ok(table, 13, 0, 0, 0)         # 0.26 m


def test_view_angle_option(thesis_pairs):
    p = PlannerParams(view_angle_max_deg=30.0)
    table = PairTable(Lattice(OPEN, p), p)
    # the marker 43.5° to Karel's left: seen squarely when the humanoid heads away from the camera
    assert placement_ok(table, 11, 17, 30, 0)           # view angle −13.5°
    assert not placement_ok(table, 11, 17, 0, 0)        # view angle −43.5°: too oblique
    assert placement_ok(thesis_pairs, 11, 17, 0, 0)     # allowed without the option (the thesis)



@pytest.mark.parametrize("view_angle_max_deg", [None, 30.0])
def test_pair_table_agrees_with_the_checker(view_angle_max_deg):
    p = PlannerParams(view_angle_max_deg=view_angle_max_deg)
    thesis_pairs = PairTable(Lattice(OPEN, p), p)
    r = thesis_pairs.radius - 2
    compared = 0
    for tr in (0, 1, 3):
        for th in range(thesis_pairs.lattice.nt):
            karel = Pose(1.5, 1.5, tr * 30.0)
            for dx in range(-r, r + 1, 2):
                for dy in range(-r, r + 1, 2):
                    ox, oy = thesis_pairs.lattice.offset_m(dx, dy)
                    hum = Pose(1.5 + ox, 1.5 + oy, th * 30.0)
                    table = bool(thesis_pairs.ok[thesis_pairs.key(dx, dy, th, tr)])
                    assert table == (not configuration_problems(OPEN, p, hum, karel)), (hum, karel)
                    compared += table
    assert compared > 300


def test_a_step_past_the_other_robot_is_checked_along_the_way():
    # the humanoid steps (1, 1) axial cells at 30° from offset (−4, 3) to (−3, 4) cells from Karel
    # (heading 90°): (−0.25, 0.260) m to (−0.10, 0.346) m, both ends 0.3606 m from Karel, the middle 0.35 m
    wide = dict(step_m=0.1, cam_fov_max_deg=80.0, marker_angle_max_deg=80.0, camera_offset_m=0.0,
                d_min_m=0.01, d_max_m=0.6)
    for radius, apart in ((0.178, False), (0.1745, True)):
        p = PlannerParams(humanoid_radius_m=radius, karel_radius_m=radius, **wide)
        table = PairTable(Lattice(OPEN, p), p)
        start, end = table.key(-4, 3, 1, 3), table.key(-3, 4, 1, 3)
        assert table.ok[start] and table.ok[end]
        assert bool(table.moves[start] >> HUMANOID_FORWARD & 1) == apart


def test_blocked_line_of_sight_is_a_violation():
    world = WorldMap(0.0, 3.0, 0.0, 3.0, "post", (Obstacle("P", 1.48, 1.52, 1.6, 1.65),))
    graph = TeamGraph(world, PlannerParams())
    lat = graph.lattice
    karel, humanoid = lat.snap(Pose(1.5, 1.2, 90.0)), lat.snap(Pose(1.5, 1.8, 90.0))
    assert graph.violations(humanoid, karel) == [
        "line of sight from Karel's camera to the marker blocked by obstacle P"]
    assert not graph.sight.clear(humanoid, karel)
    assert [v.kind for v in configuration_problems(world, PlannerParams(), Pose(1.5, 1.8, 90.0),
                                                   Pose(1.5, 1.2, 90.0))] == ["line_of_sight"]
    aside = lat.snap(Pose(1.76, 1.8, 90.0))              # the sight line now passes the post
    assert graph.violations(aside, karel) == []
    assert graph.sight.clear(aside, karel)


def test_the_checker_types_each_violation():
    p = PlannerParams()
    karel = Pose(1.0, 1.0, 0.0)
    text = {"distance": "camera–marker distance", "bearing": "field of view", "marker_angle": "marker angle",
            "overlap": "robots overlap"}
    seen = set()
    for hum in (Pose(2.8, 1.0, 0.0), Pose(1.4, 1.5, 0.0), Pose(1.4, 1.0, 80.0), Pose(1.1, 1.0, 0.0)):
        for v in configuration_problems(OPEN, p, hum, karel):
            assert text[v.kind] in v, (v.kind, v)
            seen.add(v.kind)
    assert seen == set(text) and {"distance", "bearing", "marker_angle"} <= VISIBILITY and "overlap" not in VISIBILITY


# --- the solo cost-to-go ----------------------------------------------------------------------

def reference_cost_to_go(space: SoloSpace, costs: StepCosts, targets: np.ndarray) -> np.ndarray:
    """Plain Dijkstra backwards over the robot's lattice, with heapq."""
    lat = space.lattice
    dist = {}
    heap = [(0, lat.encode(i, j, t)) for i, j, t in zip(*np.nonzero(targets & space.free[:, :, None]), strict=True)]
    for _, s in heap:
        dist[s] = 0
    while heap:
        d, s = heapq.heappop(heap)
        if d > dist[s]:
            continue
        i, j, t = lat.decode(s)
        a, b = lat.primitives[t]
        preds = []
        if 0 <= i - a < lat.nx and 0 <= j - b < lat.ny and space.forward_ok[lat.encode(i - a, j - b, t)]:
            preds.append((lat.encode(i - a, j - b, t), costs.forward[t]))
        if 0 <= i + a < lat.nx and 0 <= j + b < lat.ny and space.backward_ok[lat.encode(i + a, j + b, t)]:
            preds.append((lat.encode(i + a, j + b, t), costs.backward[t]))
        for dt in (1, -1):
            preds.append((lat.encode(i, j, (t + dt) % lat.nt), costs.turn))
        for u, c in preds:
            if d + c < dist.get(u, INF):
                dist[u] = d + c
                heapq.heappush(heap, (d + c, u))
    out = np.full(lat.n_states, INF, dtype=np.int64)
    for s, d in dist.items():
        out[s] = d
    return out.reshape(lat.nx, lat.ny, lat.nt)


@pytest.mark.parametrize("step_deg, k_back", [(30.0, 1.0), (30.0, 3.0), (60.0, 1.0)])
def test_solo_cost_to_go_is_exact(step_deg, k_back):
    world = WorldMap(0.0, 2.0, 0.0, 2.0, "room", (Obstacle("A", 0.6, 0.8, 0.0, 1.3), Obstacle("B", 1.2, 1.4, 0.7, 2.0)))
    p = PlannerParams(step_m=0.05, step_deg=step_deg, K2=k_back)
    lat = Lattice(world, p)
    space = SoloSpace(lat, p.humanoid_radius_m)
    costs = StepCosts.of(lat, p.K1, p.K2, p.K3, p.L_hum_m)
    targets = np.zeros((lat.nx, lat.ny, lat.nt), dtype=bool)
    i, j = lat.nearest_cell(1.8, 0.2)
    targets[i, j, 2] = targets[i - 1, j + 1, 2] = True
    solved = SoloCostToGo(space, costs, chains_of(lat)).solve(targets)
    np.testing.assert_array_equal(solved, reference_cost_to_go(space, costs, targets))
    assert (solved < INF).sum() > 0.5 * space.free.sum() * lat.nt
