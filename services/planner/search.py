"""A* over the team graph (f = g + h; open list a binary heap, closed set).

Ties on f go to the larger g (deeper nodes first), which matters here: with a
strong heuristic, long runs of configurations share one f. Costs and the
heuristic are integers (lattice.COST_UNIT), so ties are exact. A node is
closed when popped at its best g; stale heap entries are skipped. Should a
cheaper path reach a closed node (only an inconsistent heuristic allows that)
the node is reopened, so the result stays optimal for any admissible h.
"""

from __future__ import annotations

import heapq
import time
from array import array
from dataclasses import dataclass

from services.planner.team import TeamGraph

CHECK_CLOCK_EVERY = 512      # expansions between deadline checks


@dataclass
class SearchOutcome:
    path: list[tuple[int, int]] | None    # [(action, configuration)] after the start; None: no path
    reason: str                           # why there is no path ("" when found)
    cost_units: int
    expansions: int
    reopened: int


def astar(graph: TeamGraph, start: int, h_humanoid: array, h_karel: array, goal: bytes,
          max_expansions: int, deadline: float) -> SearchOutcome:
    """Least-cost path from ``start`` to a configuration whose humanoid state h has ``goal[h]``.

    h(s) = h_humanoid[h] + h_karel[k]; a value ≥ heuristic.INF in either marks
    a node that cannot reach the goal, which is pruned. ``deadline`` is a
    time.perf_counter() value.
    """
    from services.planner.heuristic import INF

    n = graph.n
    h0, k0 = divmod(start, n)
    best = {start: 0}
    parent: dict[int, int] = {start: -1}        # parent[s] = previous configuration · 8 + action
    open_heap = [(h_humanoid[h0] + h_karel[k0], 0, start)]
    closed: set[int] = set()
    expansions = reopened = 0
    while open_heap:
        _, neg_g, s = heapq.heappop(open_heap)
        g = -neg_g
        if g > best[s]:
            continue                             # stale: s was pushed again with a smaller g
        if s in closed:
            reopened += 1
        closed.add(s)
        if goal[s // n]:
            return SearchOutcome(_unwind(parent, s), "", g, expansions, reopened)
        expansions += 1
        if expansions >= max_expansions:
            return SearchOutcome(None, f"budget exhausted after {expansions} expansions", 0, expansions, reopened)
        if expansions % CHECK_CLOCK_EVERY == 0 and time.perf_counter() > deadline:
            return SearchOutcome(None, f"budget exhausted after {expansions} expansions (time limit)", 0,
                                 expansions, reopened)
        for s2, action, cost in graph.successors(s):
            g2 = g + cost
            if g2 < best.get(s2, INF):
                h2, k2 = divmod(s2, n)
                h = h_humanoid[h2] + h_karel[k2]
                if h >= INF:
                    continue
                best[s2] = g2
                parent[s2] = s * 8 + action
                heapq.heappush(open_heap, (g2 + h, -g2, s2))
    return SearchOutcome(None, f"goal unreachable: open list empty after {expansions} expansions", 0,
                         expansions, reopened)


def _unwind(parent: dict[int, int], s: int) -> list[tuple[int, int]]:
    path = []
    while parent[s] >= 0:
        prev, action = divmod(parent[s], 8)
        path.append((action, s))
        s = prev
    path.reverse()
    return path
