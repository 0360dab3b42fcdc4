"""A* over the team graph (f = g + h; open list a binary heap, closed set).

Ties on f go to the larger g (deeper nodes first), which matters here: with a
strong heuristic, long runs of configurations share one f. Costs and the
heuristic are integers (lattice.COST_UNIT), so ties are exact. A node is
closed when popped at its best g; stale heap entries are skipped. Should a
cheaper path reach a closed node (only an inconsistent heuristic allows that)
the node is reopened, so the result stays optimal for any admissible h.

The loop generates the successors itself (the rules are in team.py's
docstring), one block per action, since the search spends its time there.
Each block checks the mover's solo step (SoloSpace), the pair table's move bit
(PairTable.moves), then whether this is a cheaper way to the successor, and
only then the line of sight, the costly test. The independent checker and the
reference search of the tests recompute these rules from poses.
"""

from __future__ import annotations

import heapq
import time
from array import array
from dataclasses import dataclass

from services.planner.actions import (
    HUMANOID_BACKWARD,
    HUMANOID_FORWARD,
    HUMANOID_LEFT,
    HUMANOID_RIGHT,
    KAREL_BACKWARD,
    KAREL_FORWARD,
    KAREL_LEFT,
    KAREL_RIGHT,
)
from services.planner.heuristic import INF
from services.planner.team import TeamGraph

CHECK_CLOCK_EVERY = 512      # expansions between deadline checks
HF, HB, HR, HL, KF, KB, KR, KL = (1 << a for a in (HUMANOID_FORWARD, HUMANOID_BACKWARD, HUMANOID_RIGHT,
                                                   HUMANOID_LEFT, KAREL_FORWARD, KAREL_BACKWARD,
                                                   KAREL_RIGHT, KAREL_LEFT))           # PairTable.moves bits


@dataclass
class SearchOutcome:
    path: list[tuple[int, int]] | None    # [(action, configuration)] after the start; None: no path
    reason: str                           # why there is no path ("" when found)
    cost_units: int
    expansions: int
    reopened: int
    exhausted: bool = False               # the budget (expansions or time) ran out: a path may exist


def astar(graph: TeamGraph, start: int, h_humanoid: array, h_karel: array, goal: bytes,
          max_expansions: int, deadline: float) -> SearchOutcome:
    """Least-cost path from ``start`` to a configuration whose humanoid state h has ``goal[h]``.

    h(s) = h_humanoid[h] + h_karel[k] for s = h·N + k; a value ≥ INF in either
    marks a node that cannot reach the goal: such nodes sort last and are never
    expanded. ``deadline`` is a time.perf_counter() value.
    """
    n, nt = graph.n, graph.lattice.nt
    moves, clear, near = graph.pairs.moves, graph.sight.clear, graph.sight.near_state
    hum, kar = graph.humanoid, graph.karel
    hum_forward_ok, hum_backward_ok = hum.space.forward_ok, hum.space.backward_ok
    kar_forward_ok, kar_backward_ok = kar.space.forward_ok, kar.space.backward_ok
    hum_forward_cost, hum_backward_cost, hum_turn_cost = hum.costs.forward, hum.costs.backward, hum.costs.turn
    kar_forward_cost, kar_backward_cost, kar_turn_cost = kar.costs.forward, kar.costs.backward, kar.costs.turn
    state_step, key_step = graph.state_step, graph.key_step
    turn_right, turn_left = graph.turn_right, graph.turn_left
    h_start, k_start = divmod(start, n)
    best = {start: 0}
    parent: dict[int, int] = {start: -1}        # the action that reached each node at its best g
    open_heap = [(h_humanoid[h_start] + h_karel[k_start], 0, start, graph.pair_key(h_start, k_start))]
    closed: set[int] = set()
    expansions = reopened = 0
    push, pop, get = heapq.heappush, heapq.heappop, best.get

    while open_heap:
        f, neg_g, s, key = pop(open_heap)
        if f >= INF:
            break                                # only nodes that cannot reach the goal are left
        g = -neg_g
        if g > best[s]:
            continue                             # stale: s was pushed again with a smaller g
        if s in closed:
            reopened += 1
        closed.add(s)
        h, k = divmod(s, n)
        if goal[h]:
            return SearchOutcome(_unwind(graph, parent, s), "", g, expansions, reopened)
        expansions += 1
        if expansions >= max_expansions:
            return SearchOutcome(None, f"budget exhausted after {expansions} expansions", 0, expansions, reopened,
                                 exhausted=True)
        if expansions % CHECK_CLOCK_EVERY == 0 and time.perf_counter() > deadline:
            return SearchOutcome(None, f"budget exhausted after {expansions} expansions (time limit)", 0,
                                 expansions, reopened, exhausted=True)
        ht, kt = h % nt, k % nt
        hv_h, hv_k = h_humanoid[h], h_karel[k]
        near_h = near[h]                          # the humanoid may be out of sight only near an obstacle
        allowed = moves[key]
        # --- the humanoid moves, Karel stands still
        dh, dkey = state_step[ht], key_step[ht]
        if allowed & HF and hum_forward_ok[h]:
            s2, g2 = s + dh * n, g + hum_forward_cost[ht]
            if g2 < get(s2, INF) and (not near[h + dh] or clear(h + dh, k)):
                best[s2], parent[s2] = g2, HUMANOID_FORWARD
                push(open_heap, (g2 + h_humanoid[h + dh] + hv_k, -g2, s2, key + dkey))
        if allowed & HB and hum_backward_ok[h]:
            s2, g2 = s - dh * n, g + hum_backward_cost[ht]
            if g2 < get(s2, INF) and (not near[h - dh] or clear(h - dh, k)):
                best[s2], parent[s2] = g2, HUMANOID_BACKWARD
                push(open_heap, (g2 + h_humanoid[h - dh] + hv_k, -g2, s2, key - dkey))
        g2 = g + hum_turn_cost                    # turning in place moves neither disc nor sight line
        if allowed & HR:
            dt = turn_right[ht]
            s2 = s + dt * n
            if g2 < get(s2, INF):
                best[s2], parent[s2] = g2, HUMANOID_RIGHT
                push(open_heap, (g2 + h_humanoid[h + dt] + hv_k, -g2, s2, key + dt * nt))
        if allowed & HL:
            dt = turn_left[ht]
            s2 = s + dt * n
            if g2 < get(s2, INF):
                best[s2], parent[s2] = g2, HUMANOID_LEFT
                push(open_heap, (g2 + h_humanoid[h + dt] + hv_k, -g2, s2, key + dt * nt))
        # --- Karel moves, the humanoid stands still: the offset humanoid − Karel moves by −v
        dk, dkey = state_step[kt], key_step[kt]
        if allowed & KF and kar_forward_ok[k]:
            s2, g2 = s + dk, g + kar_forward_cost[kt]
            if g2 < get(s2, INF) and (not near_h or clear(h, k + dk)):
                best[s2], parent[s2] = g2, KAREL_FORWARD
                push(open_heap, (g2 + hv_h + h_karel[k + dk], -g2, s2, key - dkey))
        if allowed & KB and kar_backward_ok[k]:
            s2, g2 = s - dk, g + kar_backward_cost[kt]
            if g2 < get(s2, INF) and (not near_h or clear(h, k - dk)):
                best[s2], parent[s2] = g2, KAREL_BACKWARD
                push(open_heap, (g2 + hv_h + h_karel[k - dk], -g2, s2, key + dkey))
        g2 = g + kar_turn_cost                    # the camera swings round Karel's centre
        if allowed & KR:
            dt = turn_right[kt]
            s2 = s + dt
            if g2 < get(s2, INF) and (not near_h or clear(h, k + dt)):
                best[s2], parent[s2] = g2, KAREL_RIGHT
                push(open_heap, (g2 + hv_h + h_karel[k + dt], -g2, s2, key + dt))
        if allowed & KL:
            dt = turn_left[kt]
            s2 = s + dt
            if g2 < get(s2, INF) and (not near_h or clear(h, k + dt)):
                best[s2], parent[s2] = g2, KAREL_LEFT
                push(open_heap, (g2 + hv_h + h_karel[k + dt], -g2, s2, key + dt))
    return SearchOutcome(None, f"goal unreachable: open list empty after {expansions} expansions", 0,
                         expansions, reopened)


def _unwind(graph: TeamGraph, parent: dict[int, int], s: int) -> list[tuple[int, int]]:
    path = []
    while parent[s] >= 0:
        path.append((parent[s], s))
        s = graph.predecessor(s, parent[s])
    path.reverse()
    return path
