"""Where Karel may follow the humanoid (services/planner/overlap.py): on the thesis scenarios' plans, every
marked pair of runs keeps every rule at every configuration the following can pass through (checked here at
all of them, not the sampled ones), and every humanoid-then-Karel pair left unmarked breaks one somewhere."""

import pytest

from services.planner.check import configuration_problems
from services.planner.config import PlannerServiceConfig
from services.planner.node import tiers
from services.planner.overlap import karel_follows, runs
from services.planner.planner import Problem, plan
from services.planner.scenario import load_scenario


@pytest.mark.parametrize("name", ["scenario1", "scenario2"])
def test_marked_pairs_keep_every_rule_and_unmarked_ones_do_not(name):
    sc = load_scenario(f"deploy/scenarios/{name}.toml")
    params = tiers(sc.params, PlannerServiceConfig())[1]
    result = plan(Problem(sc.world, params), sc.humanoid_start, sc.karel_start, sc.humanoid_goal)
    steps = result.steps
    start = {"humanoid": result.humanoid_start, "karel": result.karel_start}

    def pose(robot, i):
        return start[robot] if i < 0 else getattr(steps[i], robot)

    marked = set(karel_follows(sc.world, params, result))
    spans = runs([s.action for s in steps])
    pairs = [(a, b) for a, b in zip(spans, spans[1:]) if steps[a[0]].robot == "humanoid" and steps[b[0]].robot == "karel"]
    assert marked <= {b[0] for _, b in pairs}
    kept = {}
    for (a0, a1), (b0, b1) in pairs:
        n_h, n_k = a1 - a0 + 1, b1 - b0 + 1
        kept[b0] = all(not configuration_problems(sc.world, params, pose("humanoid", a0 - 1 + i),
                                                  pose("karel", b0 - 1 + j))
                       for i in range(n_h + 1) for j in range(n_k + 1) if j * n_h <= i * n_k)
    assert {b for b, ok in kept.items() if ok} == marked
    assert len(marked) >= len(pairs) // 2, (len(marked), len(pairs))     # following is the common case
