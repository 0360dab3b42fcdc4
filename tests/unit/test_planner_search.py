"""Planning: the thesis scenarios, bad requests, budgets, the result's JSON, the CLI and the checker."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import pytest

from services.planner import (
    InvalidRequest,
    PlannerParams,
    PlanResult,
    Pose,
    Problem,
    Step,
    WorldMap,
    check_plan,
    load_scenario,
    plan,
    plan_scenario,
)
from services.planner.actions import ACTIONS
from services.planner.heuristic import INF
from shared.maps import Obstacle
from tandem.plan import main as cli_main

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
THESIS_COSTS = {"scenario1": 17.467827246, "scenario2": 20.697975571}


def checked(problem: Problem, result: PlanResult, humanoid: Pose, karel: Pose, goal: Pose) -> PlanResult:
    assert check_plan(problem.world, problem.params, result, humanoid, karel, goal) == []
    return result


def coarse(scenario, **changes):
    """The scenario on a coarser lattice (0.1 m, 30° unless changed)."""
    return dataclasses.replace(scenario, params=dataclasses.replace(scenario.params, **({"step_m": 0.1} | changes)))


@pytest.fixture(scope="module")
def solved():
    """The thesis scenarios planned at the thesis resolution, each once: name → (scenario, problem, result)."""
    cache = {}

    def get(name: str):
        if name not in cache:
            scenario = load_scenario(DEPLOY / "scenarios" / f"{name}.toml")
            problem = Problem.of(scenario)
            result = plan_scenario(scenario, problem)
            checked(problem, result, scenario.humanoid_start, scenario.karel_start, scenario.humanoid_goal)
            cache[name] = scenario, problem, result
        return cache[name]
    return get


@pytest.fixture(scope="module")
def scenario1_coarse():
    scenario = coarse(load_scenario(DEPLOY / "scenarios" / "scenario1.toml"))
    return scenario, Problem.of(scenario)


# --- the thesis scenarios at the thesis resolution ------------------------------------------------

@pytest.mark.parametrize("name", ["scenario1", "scenario2"])
def test_thesis_scenario_is_solved_with_the_known_optimal_cost(solved, name):
    _, _, result = solved(name)
    assert result.status == "ok" and result.reason == ""
    assert result.cost == pytest.approx(THESIS_COSTS[name], abs=1e-6)
    assert result.reopened == 0                      # the heuristic is consistent
    counts = result.steps_per_robot()
    assert counts["humanoid"] > 150 and counts["karel"] > 150


@pytest.mark.parametrize("name", ["scenario1", "scenario2"])
def test_team_heuristic_is_consistent_along_the_plan(solved, name):
    scenario, problem, result = solved(name)
    h_humanoid, h_karel, goal = problem.heuristic(scenario.humanoid_goal, "team")
    lat = problem.graph.lattice
    states = [(lat.snap(result.humanoid_start), lat.snap(result.karel_start))]
    states += [(lat.snap(s.humanoid), lat.snap(s.karel)) for s in result.steps]
    h = [(h_humanoid[a] + h_karel[b]) * 1e-9 for a, b in states]
    for i, step in enumerate(result.steps):
        cost = problem.graph.action_cost(ACTIONS.index(step.action), *states[i])
        assert h[i] <= cost + h[i + 1] + 1e-9
    assert h[-1] == 0.0 and goal[states[-1][0]]
    # h counts in integer nano-units; the plan's cost sums the float step costs
    assert h[0] <= result.cost + 1e-6 and result.cost - h[0] < 0.1     # and strong: within 0.1 of the optimum


@pytest.mark.parametrize("name", ["scenario1", "scenario2"])
def test_every_step_goes_along_the_moving_robots_heading_and_turns_stay_in_place(solved, name):
    _, _, result = solved(name)
    poses = [(result.humanoid_start, result.karel_start)] + [(s.humanoid, s.karel) for s in result.steps]
    worst, kinds = 0.0, set()
    for (h0, k0), (h1, k1), step in zip(poses[:-1], poses[1:], result.steps, strict=True):
        robot, _, move = step.action.partition("_")
        (a, b), (still0, still1) = ((h0, h1), (k0, k1)) if robot == "humanoid" else ((k0, k1), (h0, h1))
        assert (still0.x_m, still0.y_m, still0.theta_deg) == (still1.x_m, still1.y_m, still1.theta_deg)
        length = math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
        if move.startswith("turn"):
            assert length < 1e-12 and abs((b.theta_deg - a.theta_deg + 180) % 360 - 180) == pytest.approx(30.0)
            continue
        assert b.theta_deg == a.theta_deg
        # the motion model: L on multiples of 60°, √3·L on odd multiples of 30°
        assert length == pytest.approx(0.02 if a.theta_deg % 60 == 0 else 0.02 * math.sqrt(3), abs=1e-9)
        direction = math.degrees(math.atan2(b.y_m - a.y_m, b.x_m - a.x_m)) + (180.0 if move == "backward" else 0.0)
        error = abs((direction - a.theta_deg + 180.0) % 360.0 - 180.0)
        assert error <= 0.5, (step, error)
        worst = max(worst, error)
        kinds.add((robot, move, a.theta_deg % 60 == 0))
    assert worst < 1e-6                                   # in fact exactly along it, up to float rounding
    assert {("humanoid", "forward", True), ("humanoid", "forward", False), ("karel", "forward", True),
            ("karel", "forward", False)} <= kinds           # both robots, on both kinds of heading


def test_the_humanoid_goes_round_the_wall_in_scenario_1(solved):
    _, _, result = solved("scenario1")
    # O1 spans y ∈ [0, 3.5]: the only way from x = 0.2 to x = 5 is over its top
    assert max(s.humanoid.y_m for s in result.steps) > 3.5 + 0.12
    assert result.steps[-1].humanoid.theta_deg == -90.0


# --- bad requests ------------------------------------------------------------------------------

@pytest.mark.parametrize("humanoid, karel, message", [
    (Pose(2.1, 1.0, 0.0), Pose(1.7, 1.0, 0.0), "start invalid: humanoid collides with obstacle O1"),
    (Pose(1.0, 1.0, 90.0), Pose(0.1, 1.0, 0.0), "start invalid: karel collides with the map border"),
    # snapped to the 0.1 m lattice's rows 12 and 2, y = 1.039 and 0.173 m: 0.866 m apart, less D_C
    (Pose(1.0, 1.0, 90.0), Pose(1.0, 0.2, 90.0), "camera–marker distance 0.786 m outside"),
    (Pose(1.0, 1.0, -90.0), Pose(1.0, 0.6, 90.0), "marker angle"),
    (Pose(1.0, 1.0, 0.0), Pose(1.0, 0.6, 0.0), "marker bearing"),
    (Pose(1.0, 1.0, 90.0), Pose(9.0, 0.6, 90.0), r"start invalid: karel at \(9, 0.6\) is outside the map"),
])
def test_invalid_start_names_the_robot_and_constraint(scenario1_coarse, humanoid, karel, message):
    scenario, problem = scenario1_coarse
    with pytest.raises(InvalidRequest, match=message):
        plan(problem, humanoid, karel, scenario.humanoid_goal)


@pytest.mark.parametrize("goal, reason", [
    (Pose(5.0, 2.7, 0.0), r"goal infeasible: no humanoid pose within 0.05 m of \(5, 2.7\) at heading 0°"),
    (Pose(0.13, 3.0, 0.0), "goal infeasible: no valid place for Karel to watch the humanoid"),   # Karel: behind it
    (Pose(8.0, 1.0, 0.0), r"goal infeasible: \(8, 1\) is outside the map"),
])
def test_infeasible_goal_is_no_path(scenario1_coarse, goal, reason):
    scenario, problem = scenario1_coarse
    result = plan(problem, scenario.humanoid_start, scenario.karel_start, goal)
    assert result.status == "no path"
    assert re.match(reason, result.reason), result.reason
    assert result.steps == () and result.cost is None


WALLED = WorldMap(0.0, 3.0, 0.0, 2.0, "walled", (Obstacle("wall", 1.4, 1.6, 0.0, 2.0),))
WALLED_PARAMS = PlannerParams(step_m=0.1, step_deg=30.0)


def test_goal_behind_a_wall_is_unreachable_at_once_with_the_team_heuristic():
    problem = Problem(WALLED, WALLED_PARAMS)
    result = plan(problem, Pose(0.5, 1.0, 0.0), Pose(0.1 + 0.1, 1.0, 0.0), Pose(2.5, 1.0, 0.0))
    assert result.status == "no path"
    assert result.reason == "goal unreachable: the humanoid alone cannot reach it from its start"
    assert result.expansions == 0


def test_goal_behind_a_wall_exhausts_the_open_list_without_a_heuristic():
    problem = Problem(WALLED, WALLED_PARAMS)
    result = plan(problem, Pose(0.5, 1.0, 0.0), Pose(0.2, 1.0, 0.0), Pose(2.5, 1.0, 0.0), heuristic="zero")
    assert result.status == "no path" and not result.exhausted           # proved: asking again cannot help
    assert result.reason.startswith("goal unreachable: open list empty after ")
    assert result.expansions > 100


def test_expansion_budget(scenario1_coarse):
    scenario, problem = scenario1_coarse
    result = plan_scenario(scenario, problem, max_expansions=50)
    assert (result.status, result.reason, result.expansions) == ("no path", "budget exhausted after 50 expansions", 50)
    assert result.exhausted and result.to_json()["exhausted"] is True      # a path may exist: ask again


def test_time_budget(scenario1_coarse):
    scenario, problem = scenario1_coarse
    result = plan_scenario(scenario, problem, heuristic="zero", max_seconds=0.0)
    assert result.status == "no path"
    assert result.reason == "budget exhausted after 512 expansions (time limit)"


def test_start_at_the_goal_is_an_empty_plan(scenario1_coarse):
    scenario, problem = scenario1_coarse
    result = plan(problem, scenario.humanoid_start, scenario.karel_start, scenario.humanoid_start)
    assert (result.status, result.cost, result.steps) == ("ok", 0.0, ())
    checked(problem, result, scenario.humanoid_start, scenario.karel_start, scenario.humanoid_start)


def test_off_lattice_start_is_snapped(scenario1_coarse):
    scenario, problem = scenario1_coarse
    humanoid, karel = Pose(0.23, 0.52, 80.0), Pose(0.19, 0.18, 95.0)
    result = plan(problem, humanoid, karel, scenario.humanoid_goal)
    row = 0.1 * 3 ** 0.5 / 2                # the nearest lattice points: rows 6 and 2, each at x = 0.2
    assert result.humanoid_start == pytest.approx(Pose(0.2, 6 * row, 90.0), abs=1e-12)
    assert result.karel_start == pytest.approx(Pose(0.2, 2 * row, 90.0), abs=1e-12)
    checked(problem, result, humanoid, karel, scenario.humanoid_goal)


# --- the result -----------------------------------------------------------------------------------

def test_json_of_a_plan(scenario1_coarse):
    scenario, problem = scenario1_coarse
    result = checked(problem, plan_scenario(scenario, problem), scenario.humanoid_start, scenario.karel_start,
                     scenario.humanoid_goal)
    data = json.loads(json.dumps(result.to_json()))
    assert {"status", "cost", "expansions", "seconds", "reason", "steps", "steps_per_robot"} <= set(data)
    assert data["status"] == "ok" and data["cost"] == pytest.approx(result.cost)
    assert data["steps_per_robot"]["humanoid"] + data["steps_per_robot"]["karel"] == len(data["steps"])
    first = data["steps"][0]
    assert first["action"] in ACTIONS and len(first["humanoid"]) == 3 and len(first["karel"]) == 3
    assert data["steps"][-1]["humanoid"] == result.steps[-1].humanoid.as_list()
    again = PlanResult.from_json(data)                      # back, for the checker (a plan message's JSON too)
    assert (again.steps, again.cost, again.humanoid_start, again.weight) == (result.steps, result.cost,
                                                                            result.humanoid_start, 1.0)
    checked(problem, again, scenario.humanoid_start, scenario.karel_start, scenario.humanoid_goal)


def test_json_of_no_path(scenario1_coarse):
    scenario, problem = scenario1_coarse
    data = json.loads(json.dumps(plan_scenario(scenario, problem, max_expansions=5).to_json()))
    assert (data["status"], data["cost"], data["steps"]) == ("no path", None, [])
    assert data["reason"] == "budget exhausted after 5 expansions"


# --- the checker ------------------------------------------------------------------------------

def test_checker_flags_tampered_plans(scenario1_coarse):
    scenario, problem = scenario1_coarse
    result = plan_scenario(scenario, problem)
    args = (scenario.humanoid_start, scenario.karel_start, scenario.humanoid_goal)

    def problems(**changes) -> list[str]:
        return check_plan(problem.world, problem.params, dataclasses.replace(result, **changes), *args)

    assert problems() == []
    steps = list(result.steps)
    i = next(n for n, s in enumerate(steps) if s.action == "humanoid_forward")
    jump = dataclasses.replace(steps[i].humanoid, x_m=steps[i].humanoid.x_m + 0.1)
    assert any("moved by" in p for p in problems(steps=tuple(steps[:i] + [dataclasses.replace(steps[i], humanoid=jump)])))
    both = dataclasses.replace(steps[i], karel=steps[i - 1].karel if i else result.karel_start)
    both = dataclasses.replace(both, karel=dataclasses.replace(both.karel, y_m=both.karel.y_m + 0.1))
    assert any("the other robot moved too" in p for p in problems(steps=tuple(steps[:i] + [both] + steps[i + 1:])))
    assert any(p.startswith("cost: reported") for p in problems(cost=result.cost + 0.01))
    assert any(p.startswith("goal:") for p in problems(steps=tuple(steps[:-3])))
    renamed = [dataclasses.replace(steps[0], action="humanoid_jump")] + steps[1:]
    assert any("unknown action" in p for p in problems(steps=tuple(renamed)))
    wrong_way = [dataclasses.replace(steps[i], action="humanoid_backward")]
    assert any("moved by" in p for p in problems(steps=tuple(steps[:i] + wrong_way + steps[i + 1:])))


def test_checker_sees_a_step_through_a_thin_wall():
    world = WorldMap(0.0, 2.0, 0.0, 2.0, "wall", (Obstacle("W", 1.02, 1.03, 0.0, 1.2),))
    p = PlannerParams(step_m=0.1, step_deg=60.0, humanoid_radius_m=0.01, karel_radius_m=0.01)
    hum0, kar0 = Pose(1.0, 0.5, 0.0), Pose(0.6, 0.5, 0.0)
    hum1 = Pose(1.1, 0.5, 0.0)
    fake = PlanResult("ok", "", 0.1, 1, 0.0, hum0, kar0, hum1, (Step("humanoid_forward", hum1, kar0),))
    violations = check_plan(world, p, fake, hum0, kar0, hum1)
    assert "step 1 (humanoid_forward): the humanoid sweeps into obstacle W" in violations
    assert "configuration 1: line of sight crosses obstacle W" in violations


# --- the command line ---------------------------------------------------------------------------

def coarse_scenario_file(tmp_path: Path, extra: str = "") -> Path:
    text = (DEPLOY / "scenarios" / "scenario2.toml").read_text()
    text = text.replace('map = "../maps/thesis.toml"', f'map = "{DEPLOY / "maps" / "thesis.toml"}"')
    path = tmp_path / "coarse.toml"
    # at 0.1 m a point may lie 0.058 m (L/√3) from the nearest lattice point: widen the 0.05 m goal disc
    path.write_text(text + "step_m = 0.1\ngoal_tolerance_m = 0.06\n" + extra)
    return path


def test_cli_prints_the_plan(tmp_path, capsys):
    assert cli_main([str(coarse_scenario_file(tmp_path))]) == 0
    out = capsys.readouterr().out
    assert "status     ok" in out and "steps      humanoid " in out and "expansions " in out


def test_cli_json_and_plot(tmp_path, capsys):
    png = tmp_path / "plan.png"
    path = coarse_scenario_file(tmp_path)
    assert cli_main([str(path), "--json", "--plot", str(png)]) == 0
    data = json.loads(capsys.readouterr().out)
    scenario = load_scenario(path)
    problem = Problem.of(scenario)
    direct = checked(problem, plan_scenario(scenario, problem), scenario.humanoid_start, scenario.karel_start,
                     scenario.humanoid_goal)
    assert data["status"] == "ok" and data["steps"] == direct.to_json()["steps"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_plot_marks_headings_and_fields_of_view_spread_along_the_plan(tmp_path, monkeypatch):
    from services.planner import plot

    assert plot.evenly(100, 6) == [0, 20, 40, 59, 79, 99] and plot.evenly(3, 6) == [0, 1, 2]
    scenario = load_scenario(coarse_scenario_file(tmp_path))
    result = plan_scenario(scenario)
    drawn = {}
    monkeypatch.setattr(plot.plt, "close", lambda fig: drawn.setdefault("fig", fig))
    plot.plot_plan(scenario.world, result, tmp_path / "p.png", "s", scenario.params)
    ax = drawn["fig"].axes[0]
    cones = [a for a in ax.patches if type(a).__name__ == "Wedge"]
    arrows = [c for c in ax.collections if type(c).__name__ == "Quiver"]
    assert len(cones) == plot.CONES and all(c.r == scenario.params.d_max_m for c in cones)
    assert len(arrows) == 2 and all(len(a.U) == plot.ARROWS for a in arrows)        # humanoid and Karel
    last = result.steps[-1].karel
    assert cones[-1].theta1 == pytest.approx(last.theta_deg - scenario.params.cam_fov_max_deg)


def test_cli_no_path_and_bad_file(tmp_path, capsys):
    assert cli_main([str(coarse_scenario_file(tmp_path)), "--max-expansions", "3"]) == 1
    assert "budget exhausted after 3 expansions" in capsys.readouterr().out
    bad = coarse_scenario_file(tmp_path, "K9 = 1.0\n")
    assert cli_main([str(bad)]) == 2
    assert "coarse.toml: planner: unknown key 'K9'" in capsys.readouterr().err


def test_unreachable_sentinel_is_far_above_real_costs():
    assert INF * 1e-9 > 1e5


def test_grouping_keeps_the_cost_and_validity_and_shortens_the_plan_to_few_segments():
    from services.planner import check_plan, load_scenario, plan_scenario
    from services.planner.grouping import runs
    from services.planner.params import PlannerParams

    sc = load_scenario("deploy/scenarios/scenario1.toml", PlannerParams(step_m=0.05))
    ungrouped_sc = load_scenario("deploy/scenarios/scenario1.toml", PlannerParams(step_m=0.05, group_moves=False))
    a, b = plan_scenario(ungrouped_sc), plan_scenario(sc)
    assert a.ok and b.ok
    assert abs(a.cost - b.cost) < 1e-9
    assert sorted(s.action for s in a.steps) == sorted(s.action for s in b.steps)
    assert check_plan(sc.world, sc.params, b, sc.humanoid_start, sc.karel_start, sc.humanoid_goal) == []
    segs_a, segs_b = runs([s.action for s in a.steps]), runs([s.action for s in b.steps])
    assert segs_b <= segs_a and segs_b < 0.5 * len(b.steps), (segs_a, segs_b, len(b.steps))
