"""Scenario files (docs/thesis.md §7 table): a map, start and goal poses, planner overrides.

Shared by the planner (which also reads ``[planner]``), the executor (the goal),
the simulator (the map and the starts), the estimators (the starts) and the
recorder (the map).

A scenario file (``deploy/scenarios/*.toml``)::

    name = "scenario 1: local minima"
    map = "../maps/thesis.toml"        # relative to the scenario file
    humanoid_start = { x_m = 0.2, y_m = 0.5, theta_deg = 90.0 }
    humanoid_goal  = { x_m = 5.0, y_m = 1.0, theta_deg = -90.0 }
    karel_start    = { x_m = 0.2, y_m = 0.2, theta_deg = 90.0 }
    [planner]                          # optional: overrides of PlannerParams (K1..K6, steps, ...)
    K2 = 3.0

Poses are in the world frame W (docs/thesis.md §2): metres, degrees counter-clockwise
from +x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared.config import from_dict, read_toml
from shared.errors import ConfigError
from shared.maps import WorldMap, load_map


@dataclass(frozen=True)
class Pose:
    """A planar pose in W: metres, and degrees counter-clockwise from +x."""
    x_m: float
    y_m: float
    theta_deg: float

    @classmethod
    def from_rad(cls, x_m: float, y_m: float, theta_rad: float) -> Pose:
        """From the bus convention (x, y, θ in radians, shared.geometry)."""
        return cls(x_m, y_m, math.degrees(theta_rad))

    def as_list(self) -> list[float]:
        return [self.x_m, self.y_m, self.theta_deg]


@dataclass(frozen=True)
class ScenarioFile:
    """The file's own layout; ``planner`` is checked by the planner (PlannerParams)."""
    map: str
    humanoid_start: Pose
    humanoid_goal: Pose
    karel_start: Pose
    name: str = ""
    planner: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Setting:
    """A scenario file read and checked: its map loaded, its poses inside the map."""
    name: str
    path: Path
    world: WorldMap
    humanoid_start: Pose
    humanoid_goal: Pose
    karel_start: Pose
    planner: dict[str, Any]


def load_setting(path: str | Path) -> Setting:
    """Read a scenario file and its map; errors are ConfigErrors naming the file and the key."""
    path = Path(path)
    raw = from_dict(ScenarioFile, read_toml(path), f"{path}:")
    map_path = path.parent / raw.map
    try:
        world = load_map(map_path)
    except ConfigError as exc:
        raise ConfigError(f"{path}: map: {exc}") from None
    for key in ("humanoid_start", "humanoid_goal", "karel_start"):
        pose: Pose = getattr(raw, key)
        if not world.contains(pose.x_m, pose.y_m):
            raise ConfigError(f"{path}: {key}: ({pose.x_m:g}, {pose.y_m:g}) is outside the {world.describe()}")
    return Setting(raw.name or path.stem, path, world, raw.humanoid_start, raw.humanoid_goal, raw.karel_start,
                   raw.planner)
