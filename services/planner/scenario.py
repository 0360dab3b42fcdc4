"""Planning scenarios (THESIS.md §7 table): start and goal poses plus parameter overrides.

A scenario file (``deploy/scenarios/*.toml``)::

    name = "scenario 1: local minima"
    map = "../maps/thesis.toml"        # relative to the scenario file
    humanoid_start = { x_m = 0.2, y_m = 0.5, theta_deg = 90.0 }
    humanoid_goal  = { x_m = 5.0, y_m = 1.0, theta_deg = -90.0 }
    karel_start    = { x_m = 0.2, y_m = 0.2, theta_deg = 90.0 }
    [planner]                          # optional: overrides of PlannerParams (K1..K6, steps, ...)
    K2 = 3.0

Poses are in the world frame W (THESIS.md §2): metres, degrees counter-clockwise
from +x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from services.planner.params import PlannerParams
from services.planner.world import WorldMap, load_map
from shared.config import from_dict, read_toml, to_dict
from shared.errors import ConfigError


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
class _ScenarioFile:
    """The file's own layout; ``planner`` is checked against PlannerParams separately."""
    map: str
    humanoid_start: Pose
    humanoid_goal: Pose
    karel_start: Pose
    name: str = ""
    planner: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Scenario:
    name: str
    path: Path
    world: WorldMap
    params: PlannerParams
    humanoid_start: Pose
    humanoid_goal: Pose
    karel_start: Pose


def load_scenario(path: str | Path, base: PlannerParams | None = None) -> Scenario:
    """Read a scenario and its map; ``[planner]`` overrides fields of ``base``.

    Every error is a ConfigError naming the file and the key: unknown or
    mistyped keys, a missing map file, a pose outside the map.
    """
    path = Path(path)
    raw = from_dict(_ScenarioFile, read_toml(path), f"{path}:")
    overrides = {**to_dict(base or PlannerParams()), **raw.planner}
    params = from_dict(PlannerParams, overrides, f"{path}: planner")
    map_path = path.parent / raw.map
    try:
        world = load_map(map_path)
    except ConfigError as exc:
        raise ConfigError(f"{path}: map: {exc}") from None
    for key in ("humanoid_start", "humanoid_goal", "karel_start"):
        pose: Pose = getattr(raw, key)
        if not world.contains(pose.x_m, pose.y_m):
            raise ConfigError(f"{path}: {key}: ({pose.x_m:g}, {pose.y_m:g}) is outside the {world.describe()}")
    return Scenario(raw.name or path.stem, path, world, params, raw.humanoid_start, raw.humanoid_goal,
                    raw.karel_start)
