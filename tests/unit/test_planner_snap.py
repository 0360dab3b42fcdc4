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
    assert snapped.theta_deg == 91.7 and 0.04 <= moved <= 0.10    # out of the border and clear of the humanoid
    assert not any(p.startswith("karel") or "overlap" in p for p in
                   configuration_problems(SC.world, SC.params, starts["humanoid"], snapped))


def test_estimates_of_two_robots_that_overlap_are_moved_apart():
    starts = {"humanoid": Pose(0.2, 0.46, 90.0), "karel": Pose(0.2, 0.2, 90.0)}     # 0.26 m < 0.27 m of radii
    assert any("overlap" in p for p in configuration_problems(SC.world, SC.params, starts["humanoid"], starts["karel"]))
    snapped = out_of_collision(PROBLEM, "humanoid", starts, 0.10)
    assert snapped is not None and math.hypot(snapped.x_m - 0.2, snapped.y_m - 0.46) <= 0.05
    assert not any("overlap" in p for p in configuration_problems(SC.world, SC.params, snapped, starts["karel"]))


def test_a_free_estimate_stays_and_one_deep_inside_a_wall_is_refused():
    starts = {"humanoid": Pose(0.5, 0.8, 90.0), "karel": Pose(0.5, 0.45, 90.0)}
    assert out_of_collision(PROBLEM, "karel", starts, 0.10) == starts["karel"]
    inside = {"humanoid": Pose(0.2, 0.5, 90.0), "karel": Pose(2.3, 1.5, 90.0)}        # in the middle of O1
    assert out_of_collision(PROBLEM, "karel", inside, 0.10) is None
