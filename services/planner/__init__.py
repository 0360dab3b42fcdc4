"""planner: cooperative path planning for the humanoid–Karel team (docs/thesis.md §7).

A* over the team configuration (x_H, y_H, θ_H, x_R, y_R, θ_R) on a lattice,
with an exact separable heuristic; see docs/planner.md. The core is pure
(no bus, no clock except the time budget):

    scenario = load_scenario("deploy/scenarios/scenario1.toml")
    problem = Problem(scenario.world, scenario.params)      # cache it: re-plans are cheaper
    result = plan(problem, humanoid_start, karel_start, humanoid_goal)   # Poses, m and degrees
    assert check_plan(problem.world, problem.params, result, humanoid_start, karel_start, humanoid_goal) == []
    payload = result.to_json()

Keys (service): answers ``plan/request`` queries and publishes ``plan`` (the
lead's __main__.py); ``tandem plan SCENARIO.toml`` is cli.main.
"""

from services.planner.check import check_plan
from services.planner.params import PlannerParams
from services.planner.planner import InvalidRequest, Problem, plan, plan_scenario
from services.planner.result import PlanResult, Step
from services.planner.scenario import Pose, Scenario, load_scenario
from shared.maps import Obstacle, WorldMap, load_map

__all__ = ["InvalidRequest", "Obstacle", "PlanResult", "PlannerParams", "Pose", "Problem", "Scenario", "Step",
           "WorldMap", "check_plan", "load_map", "load_scenario", "plan", "plan_scenario"]
