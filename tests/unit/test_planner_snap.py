"""The planner service moves an estimated start out of a wall: a robot is never inside one, its estimate may be."""

from __future__ import annotations

import math

from services.planner.__main__ import out_of_collision
from services.planner.check import configuration_problems
from services.planner.planner import Problem
from services.planner.scenario import Pose, load_scenario

SC = load_scenario("deploy/scenarios/scenario1.toml")
PROBLEM = Problem(SC.world, SC.params)


def test_an_estimate_across_the_border_moves_to_the_nearest_free_pose():
    starts = {"humanoid": Pose(0.177, 0.433, 91.6), "karel": Pose(0.185, 0.127, 91.7)}   # seen in a run
    assert any("karel crosses the map border" in p for p in
               configuration_problems(SC.world, SC.params, starts["humanoid"], starts["karel"]))
    snapped = out_of_collision(PROBLEM, "karel", starts, 0.10)
    moved = math.hypot(snapped.x_m - 0.185, snapped.y_m - 0.127)
    assert snapped.theta_deg == 91.7 and 0.02 <= moved <= 0.03          # ~2.3 cm up from y = 0.127
    assert not any(p.startswith("karel") for p in
                   configuration_problems(SC.world, SC.params, starts["humanoid"], snapped))


def test_a_free_estimate_stays_and_one_deep_inside_a_wall_is_refused():
    starts = {"humanoid": Pose(0.2, 0.5, 90.0), "karel": Pose(0.2, 0.2, 90.0)}
    assert out_of_collision(PROBLEM, "karel", starts, 0.10) == starts["karel"]
    inside = {"humanoid": Pose(0.2, 0.5, 90.0), "karel": Pose(2.3, 1.5, 90.0)}        # in the middle of O1
    assert out_of_collision(PROBLEM, "karel", inside, 0.10) is None
