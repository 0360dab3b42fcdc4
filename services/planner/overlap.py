"""Where Karel may follow the humanoid: runs of the two robots' moves driven at once [ours, beyond the thesis].

A plan moves one robot per step (docs/thesis.md §7). Where a run of the humanoid's moves (one action
repeated) is followed by a run of Karel's, the executor may start Karel's run with the humanoid's, as
long as Karel's progress along its run (the fraction done) never gets ahead of the humanoid's along its
own: the humanoid is open-loop, Karel is steered and can wait. The team then passes through the
configurations (h_i, k_j) with j/n_k ≤ i/n_h, where h_i is the humanoid after i of its n_h steps and
k_j Karel after j of its n_k; the plan's own order (the humanoid's run first) is one of them. Each is
checked with the independent checker (``check.configuration_problems``: border, obstacles, the robots'
overlap, distance, field of view, marker and view angles, line of sight), the steps of a long run
sampled (at most ``SAMPLES`` places a robot, evenly spread, both ends included). Collisions with the map
do not depend on the other robot: the search checked them along each swept step. A Karel run follows at
most the humanoid run just before it, so the executor moves at most two runs at once.
"""

from __future__ import annotations

import numpy as np

from services.planner.check import configuration_problems
from services.planner.params import PlannerParams
from services.planner.result import PlanResult
from services.planner.scenario import Pose
from shared.maps import WorldMap

SAMPLES = 16


def runs(actions: list[str]) -> list[tuple[int, int]]:
    """(first, last) step index of each maximal run of one action."""
    spans: list[tuple[int, int]] = []
    for i, action in enumerate(actions):
        if i and action == actions[i - 1]:
            spans[-1] = (spans[-1][0], i)
        else:
            spans.append((i, i))
    return spans


def _places(n: int) -> list[int]:
    """Which of a run's n + 1 places (before its first step, after each step) are checked."""
    return sorted(set(np.linspace(0, n, min(n + 1, SAMPLES)).round().astype(int).tolist()))


def karel_follows(world: WorldMap, params: PlannerParams, result: PlanResult) -> list[int]:
    """The first step of each run of Karel's that may start with the humanoid's run just before it."""
    steps = result.steps
    start = {"humanoid": result.humanoid_start, "karel": result.karel_start}

    def pose(robot: str, i: int) -> Pose:            # after step i; i = -1: the start
        return start[robot] if i < 0 else getattr(steps[i], robot)

    spans = runs([s.action for s in steps])
    out = []
    for (a0, a1), (b0, b1) in zip(spans, spans[1:]):
        if not (steps[a0].robot == "humanoid" and steps[b0].robot == "karel"):
            continue
        n_h, n_k = a1 - a0 + 1, b1 - b0 + 1
        if all(not configuration_problems(world, params, pose("humanoid", a0 - 1 + i), pose("karel", b0 - 1 + j))
               for i in _places(n_h) for j in _places(n_k) if j * n_h <= i * n_k):
            out.append(b0)
    return out
