"""Map and scenario files: the thesis data, and clear errors for bad files (docs/thesis.md §7)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from services.planner import PlannerParams, Pose, load_map, load_scenario
from shared.errors import ConfigError

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
THESIS_MAP = DEPLOY / "maps" / "thesis.toml"

MAP = """
name = "tiny"
x_min_m = 0.0
x_max_m = 2.0
y_min_m = 0.0
y_max_m = 2.0

[[obstacles]]
name = "A"
x_min_m = 0.8
x_max_m = 1.2
y_min_m = 0.0
y_max_m = 1.0
"""

SCENARIO = """
name = "tiny"
map = "tiny.toml"
humanoid_start = { x_m = 0.4, y_m = 0.6, theta_deg = 90.0 }
humanoid_goal = { x_m = 1.6, y_m = 0.4, theta_deg = -90.0 }
karel_start = { x_m = 0.4, y_m = 0.2, theta_deg = 90.0 }
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_thesis_map_is_the_reconstructed_figure_4_7():
    world = load_map(THESIS_MAP)
    assert (world.x_min_m, world.x_max_m, world.y_min_m, world.y_max_m) == (0.0, 7.5, 0.0, 7.0)
    boxes = {o.name: (o.x_min_m, o.x_max_m, o.y_min_m, o.y_max_m) for o in world.obstacles}
    assert boxes == {"O1": (2.0, 2.6, 0.0, 3.5), "O2": (3.8, 7.5, 2.4, 3.0), "O3": (1.0, 5.0, 4.8, 5.4)}
    assert len(world.arena().obstacles) == 3


def test_thesis_scenarios_match_the_table():
    one = load_scenario(DEPLOY / "scenarios" / "scenario1.toml")
    two = load_scenario(DEPLOY / "scenarios" / "scenario2.toml")
    for s in (one, two):
        assert s.humanoid_start == Pose(0.2, 0.5, 90.0)
        assert s.karel_start == Pose(0.2, 0.2, 90.0)
        assert s.world.name == "thesis"
    assert one.humanoid_goal == Pose(5.0, 1.0, -90.0)
    assert two.humanoid_goal == Pose(7.0, 6.5, 0.0)
    assert [getattr(one.params, f"K{i}") for i in range(1, 7)] == [1.0] * 6
    assert [getattr(two.params, f"K{i}") for i in range(1, 7)] == [1.0, 3.0, 1.0, 1.0, 3.0, 1.0]
    # the rest are the thesis's parameters (4.3.1)
    assert (one.params.step_m, one.params.step_deg, one.params.d_min_m, one.params.d_max_m) == (0.02, 30.0, 0.2, 0.6)


def test_scenario_overrides_a_base_parameter_set(tmp_path):
    write(tmp_path, "tiny.toml", MAP)
    path = write(tmp_path, "s.toml", SCENARIO + "\n[planner]\nK2 = 5.0\n")
    scenario = load_scenario(path, base=PlannerParams(step_m=0.1, K1=2.0))
    assert (scenario.params.step_m, scenario.params.K1, scenario.params.K2) == (0.1, 2.0, 5.0)


def test_unknown_map_key_names_file_and_key(tmp_path):
    path = write(tmp_path, "m.toml", MAP.replace('name = "tiny"', 'name = "tiny"\nwidth_m = 3.0'))
    with pytest.raises(ConfigError, match=r"m\.toml:+ unknown key 'width_m'"):
        load_map(path)


def test_unknown_obstacle_key_names_the_obstacle(tmp_path):
    path = write(tmp_path, "m.toml", MAP.replace('name = "A"', 'name = "A"\nheight_m = 1.0'))
    with pytest.raises(ConfigError, match=r"m\.toml: obstacles\[0\]: unknown key 'height_m'"):
        load_map(path)


def test_wrong_type_names_the_key(tmp_path):
    path = write(tmp_path, "m.toml", MAP.replace("x_max_m = 2.0", 'x_max_m = "wide"'))
    with pytest.raises(ConfigError, match=r"m\.toml: x_max_m: expected float, got str"):
        load_map(path)


def test_unknown_planner_override_names_scenario_and_key(tmp_path):
    write(tmp_path, "tiny.toml", MAP)
    path = write(tmp_path, "s.toml", SCENARIO + "\n[planner]\nK7 = 1.0\n")
    with pytest.raises(ConfigError, match=r"s\.toml: planner: unknown key 'K7'"):
        load_scenario(path)


def test_wrong_pose_type_names_the_pose_key(tmp_path):
    write(tmp_path, "tiny.toml", MAP)
    path = write(tmp_path, "s.toml", SCENARIO.replace("theta_deg = -90.0", 'theta_deg = "south"'))
    with pytest.raises(ConfigError, match=r"s\.toml: humanoid_goal\.theta_deg: expected float"):
        load_scenario(path)


def test_missing_map_file_names_scenario_and_map(tmp_path):
    path = write(tmp_path, "s.toml", SCENARIO)
    with pytest.raises(ConfigError, match=r"s\.toml: map: .*tiny\.toml: no such file"):
        load_scenario(path)


def test_obstacle_with_x_max_below_x_min_is_rejected(tmp_path):
    path = write(tmp_path, "m.toml", MAP.replace("x_max_m = 1.2", "x_max_m = 0.5"))
    with pytest.raises(ConfigError, match=r"obstacles\[0\]: obstacle 'A': x_max_m \(0\.5\) must exceed x_min_m"):
        load_map(path)


def test_obstacle_outside_the_border_is_rejected(tmp_path):
    path = write(tmp_path, "m.toml", MAP.replace("y_max_m = 1.0", "y_max_m = 2.5"))
    with pytest.raises(ConfigError, match="obstacle 'A' extends outside the border"):
        load_map(path)


def test_start_outside_the_map_is_rejected(tmp_path):
    write(tmp_path, "tiny.toml", MAP)
    path = write(tmp_path, "s.toml", SCENARIO.replace("x_m = 0.4, y_m = 0.2", "x_m = 2.4, y_m = 0.2"))
    with pytest.raises(ConfigError, match=r"s\.toml: karel_start: \(2\.4, 0\.2\) is outside the map tiny"):
        load_scenario(path)


@pytest.mark.parametrize("override, message", [
    ("step_deg = 35.0", r"planner: step_deg must be one of 30, 60 \(.*\), got 35"),
    ("step_deg = 45.0", r"planner: step_deg must be one of 30, 60"),
    ("d_min_m = 0.7", r"planner: need d_min_m < d_max_m"),
    ("K3 = 0.0", r"planner\.K3: must be > 0, got 0\.0"),
    ("view_angle_max_deg = 95.0", r"planner\.view_angle_max_deg: must be > 0 and < 90, got 95\.0"),
])
def test_bad_parameter_values_are_rejected(tmp_path, override, message):
    write(tmp_path, "tiny.toml", MAP)
    path = write(tmp_path, "s.toml", SCENARIO + f"\n[planner]\n{override}\n")
    with pytest.raises(ConfigError, match=rf"s\.toml: {message}"):
        load_scenario(path)
