"""Planning scenarios: a scenario file (:mod:`shared.scenario`) with the planner's parameters.

The file's ``[planner]`` table overrides fields of :class:`PlannerParams`
(K1..K6, steps, budgets...).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from services.planner.params import PlannerParams
from shared.config import from_dict, to_dict
from shared.maps import WorldMap
from shared.scenario import Pose, load_setting

__all__ = ["Pose", "Scenario", "load_scenario"]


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
    setting = load_setting(path)
    overrides = {**to_dict(base or PlannerParams()), **setting.planner}
    params = from_dict(PlannerParams, overrides, f"{setting.path}: planner")
    return Scenario(setting.name, setting.path, setting.world, params, setting.humanoid_start,
                    setting.humanoid_goal, setting.karel_start)
