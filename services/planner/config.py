"""Config of the planner process (``[services.planner]``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class PlannerServiceConfig:
    scenario: str = ""               # map and planner parameters; "" = [run] scenario
    heuristic: Literal["team", "euclidean", "zero"] = "team"
    max_seconds: float = 10.0        # budget of one request
    republish_s: float = 1.0         # the current plan is re-published this often (late joiners)

    def validate(self) -> None:
        if self.max_seconds <= 0 or self.republish_s <= 0:
            raise ValueError("max_seconds and republish_s must be positive")


CONFIG = PlannerServiceConfig
