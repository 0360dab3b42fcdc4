"""A* over the team graph (f = g + h; open list a binary heap, closed set).

Ties on f go to the larger g (deeper nodes first), which matters here: with a
strong heuristic, long runs of configurations share one f. Costs and the
heuristic are integers (lattice.COST_UNIT), so ties are exact. A heap entry
is one int that sorts in that order, (f·2^G_BITS − g)·2^NODE_BITS + s, and
``best`` maps each node reached to its best g and the action that reached it
there, packed as g·2^ACTION_BITS + action (the path is unwound from it). A
node is closed when popped at its best g; stale heap entries are skipped.
Should a cheaper path reach a closed node (only an inconsistent heuristic
allows that) the node is reopened, so the result stays optimal for any
admissible h.

Successors are generated lazily against a bound on f (partial expansion): a
successor with f above ``bound`` is only appended to ``deferred``, with no
dictionary look-up and no line-of-sight test. When nothing within the bound is
left in the heap, the bound is raised (by a step that starts at the cheapest
straight step and doubles each time) and the deferred successors now within it
are generated as the loop would have, in the order they were deferred. No node
with f above the bound is popped before that, so the search pops exactly the
nodes plain A* pops, in the same order, and returns the same path; but most
successors with f above the optimum are never generated at all (scenario 1
pushes 0.12 M heap entries instead of 0.53 M).

With a weight w > 1 (the service's re-plans, docs/planner.md §11) the step
costs are divided by w, rounded up (``weighted_costs``): the nodes are then
ordered by g + w·h, weighted A*, whose path costs at most w times the least.

The loop generates the successors itself (the rules are in team.py's
docstring), one block per action, since the search spends its time there.
It skips the move that undoes the one that reached the node at its best g
(forward after backward, a left turn after a right one, ...): that leads back
to the parent at a higher g than the parent's, so it could never be recorded.
Each block checks the mover's solo step (SoloSpace), the pair table's move bit
(PairTable.moves), then whether its f is within the bound (else it is
deferred), whether this is a cheaper way to the successor, and only then the
line of sight, the costly test (LineOfSight.cache, read without
a call; it computes what it does not hold). The independent checker and the
reference search of the tests recompute these rules from poses.
"""

from __future__ import annotations

import heapq
import math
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
from services.planner.lattice import StepCosts
from services.planner.team import TeamGraph

CHECK_CLOCK_EVERY = 512      # expansions between deadline checks
HF, HB, HR, HL, KF, KB, KR, KL = (1 << a for a in (HUMANOID_FORWARD, HUMANOID_BACKWARD, HUMANOID_RIGHT,
                                                   HUMANOID_LEFT, KAREL_FORWARD, KAREL_BACKWARD,
                                                   KAREL_RIGHT, KAREL_LEFT))           # PairTable.moves bits
# An open-list entry is one int, (f·2^G_BITS − g)·2^NODE_BITS + s: ints compare faster than tuples, and the
# order is f ascending, then g descending. Costs stay below INF = 2^50 ≤ 2^G_BITS.
G_BITS, NODE_BITS = 51, 63
G_MASK, NODE_MASK = (1 << G_BITS) - 1, (1 << NODE_BITS) - 1
F_INF_RANK = (INF - 1) << G_BITS          # an entry's f·2^G_BITS − g is above this iff f ≥ INF
ENTRY_SHIFT = G_BITS + NODE_BITS
# best[s] = g·2^ACTION_BITS + the action that reached s at that g (NO_ACTION for the start)
ACTION_BITS, ACTION_MASK, NO_ACTION = 4, 15, 15
UNSEEN = INF << ACTION_BITS
# per action (and NO_ACTION), the move bits less that of the action undoing it (forward ↔ backward, right ↔ left)
NOT_UNDO = [0xFF & ~(1 << (a ^ 1)) for a in range(8)] + [0xFF] * (NO_ACTION - 7)


@dataclass
class SearchOutcome:
    path: list[tuple[int, int]] | None    # [(action, configuration)] after the start; None: no path
    reason: str                           # why there is no path ("" when found)
    cost_units: int                       # g at the goal, in the search's units (÷ weight, rounded up)
    expansions: int
    reopened: int
    exhausted: bool = False               # the budget (expansions or time) ran out: a path may exist


def astar(graph: TeamGraph, start: int, h_humanoid: array, h_karel: array, goal: bytes,
          max_expansions: int, deadline: float, weight: float = 1.0) -> SearchOutcome:
    """Least-cost path from ``start`` to a configuration whose humanoid state h has ``goal[h]``.

    h(s) = h_humanoid[h] + h_karel[k] for s = h·N + k; a value ≥ INF in either
    marks a node that cannot reach the goal: such nodes sort last and are never
    expanded. ``deadline`` is a time.perf_counter() value.

    ``weight`` w > 1 makes it weighted A*: nodes are ordered by g + w·h, which
    returns a path costing at most w times the least (h admissible; see
    :func:`weighted_costs`), usually after far fewer expansions.
    """
    n, nt = graph.n, graph.lattice.nt
    moves, near, sight = graph.pairs.moves, graph.sight.near_state, graph.sight.cache
    base_h, base_k = graph.pair_base_h, graph.pair_base_k
    hum, kar = graph.humanoid, graph.karel
    hum_forward_ok, hum_backward_ok = hum.space.forward_ok, hum.space.backward_ok
    kar_forward_ok, kar_backward_ok = kar.space.forward_ok, kar.space.backward_ok
    hum_forward_cost, hum_backward_cost, hum_turn_cost = weighted_costs(hum.costs, weight)
    kar_forward_cost, kar_backward_cost, kar_turn_cost = weighted_costs(kar.costs, weight)
    state_step = graph.state_step
    node_step = [d * n for d in state_step]                 # change of s for one humanoid forward step
    sight_step = [d // nt * n for d in state_step]          # ... and of its line-of-sight key
    turn_right, turn_left = graph.turn_right, graph.turn_left
    if n * n > 1 << NODE_BITS:
        raise ValueError(f"{n} lattice states: too many for the search's {NODE_BITS}-bit node field")
    h_start, k_start = divmod(start, n)
    best = {start: 0 << ACTION_BITS | NO_ACTION}    # per node reached: its best g and the action that gave it
    f_start = h_humanoid[h_start] + h_karel[k_start]
    open_heap = [f_start << ENTRY_SHIFT | start]
    deferred: list[int] = []                  # successors with f > bound, not yet generated: entry·16 + action
    step = max(min(hum_forward_cost + hum_backward_cost + kar_forward_cost + kar_backward_cost), 1)
    bound = f_start + step
    limit = (bound << G_BITS) + 1 << NODE_BITS  # an entry is below this iff its f ≤ bound
    closed: set[int] = set()
    expansions = reopened = 0
    push, pop, get, defer = heapq.heappush, heapq.heappop, best.get, deferred.append

    while open_heap or deferred:
        if not open_heap or open_heap[0] >= limit:
            # nothing left within the bound: raise it (doubling the step) and generate the deferred
            # successors now within it, as they would have been generated; their order is kept
            step *= 2
            bound = max(bound + step, _f(open_heap[0]) if open_heap else _f(min(deferred) >> ACTION_BITS))
            limit = (bound << G_BITS) + 1 << NODE_BITS
            deferred[:] = _admit(deferred, limit << ACTION_BITS, best, open_heap, n, nt, near, sight)
            continue
        entry = pop(open_heap)
        rank = entry >> NODE_BITS                # f·2^G_BITS − g
        if rank > F_INF_RANK:
            break                                # only nodes that cannot reach the goal are left
        s = entry & NODE_MASK
        g = -rank & G_MASK
        reached = best[s]
        if g > reached >> ACTION_BITS:
            continue                             # stale: s was pushed again with a smaller g
        if s in closed:
            reopened += 1
        closed.add(s)
        h, k = divmod(s, n)
        if goal[h]:
            return SearchOutcome(_unwind(graph, best, s), "", g, expansions, reopened)
        expansions += 1
        if expansions >= max_expansions:
            return SearchOutcome(None, f"budget exhausted after {expansions} expansions", 0, expansions, reopened,
                                 exhausted=True)
        if expansions % CHECK_CLOCK_EVERY == 0 and time.perf_counter() > deadline:
            return SearchOutcome(None, f"budget exhausted after {expansions} expansions (time limit)", 0,
                                 expansions, reopened, exhausted=True)
        hp, ht = divmod(h, nt)
        kp, kt = divmod(k, nt)
        hv_h, hv_k = h_humanoid[h], h_karel[k]
        near_h = near[h]                          # the humanoid may be out of sight only near an obstacle
        sight_key = hp * n + k                    # LineOfSight.cache key of (h, k)
        # the move undoing the one that reached s leads back to its parent, never cheaper: not tried
        allowed = moves[base_h[hp] - base_k[kp] + ht * nt + kt] & NOT_UNDO[reached & ACTION_MASK]
        # --- the humanoid moves, Karel stands still
        dh, ds, dsight = state_step[ht], node_step[ht], sight_step[ht]
        if allowed & HF and hum_forward_ok[h]:
            h2, s2, g2 = h + dh, s + ds, g + hum_forward_cost[ht]
            f2 = g2 + h_humanoid[h2] + hv_k
            if f2 > bound:
                defer(((f2 << G_BITS) - g2 << NODE_BITS | s2) << ACTION_BITS | HUMANOID_FORWARD)
            elif g2 < get(s2, UNSEEN) >> ACTION_BITS and (not near[h2] or sight[sight_key + dsight]):
                best[s2] = g2 << ACTION_BITS | HUMANOID_FORWARD
                push(open_heap, (f2 << G_BITS) - g2 << NODE_BITS | s2)
        if allowed & HB and hum_backward_ok[h]:
            h2, s2, g2 = h - dh, s - ds, g + hum_backward_cost[ht]
            f2 = g2 + h_humanoid[h2] + hv_k
            if f2 > bound:
                defer(((f2 << G_BITS) - g2 << NODE_BITS | s2) << ACTION_BITS | HUMANOID_BACKWARD)
            elif g2 < get(s2, UNSEEN) >> ACTION_BITS and (not near[h2] or sight[sight_key - dsight]):
                best[s2] = g2 << ACTION_BITS | HUMANOID_BACKWARD
                push(open_heap, (f2 << G_BITS) - g2 << NODE_BITS | s2)
        g2 = g + hum_turn_cost                    # turning in place moves neither disc nor sight line
        if allowed & HR:
            dt = turn_right[ht]
            h2, s2 = h + dt, s + dt * n
            f2 = g2 + h_humanoid[h2] + hv_k
            if f2 > bound:
                defer(((f2 << G_BITS) - g2 << NODE_BITS | s2) << ACTION_BITS | HUMANOID_RIGHT)
            elif g2 < get(s2, UNSEEN) >> ACTION_BITS:
                best[s2] = g2 << ACTION_BITS | HUMANOID_RIGHT
                push(open_heap, (f2 << G_BITS) - g2 << NODE_BITS | s2)
        if allowed & HL:
            dt = turn_left[ht]
            h2, s2 = h + dt, s + dt * n
            f2 = g2 + h_humanoid[h2] + hv_k
            if f2 > bound:
                defer(((f2 << G_BITS) - g2 << NODE_BITS | s2) << ACTION_BITS | HUMANOID_LEFT)
            elif g2 < get(s2, UNSEEN) >> ACTION_BITS:
                best[s2] = g2 << ACTION_BITS | HUMANOID_LEFT
                push(open_heap, (f2 << G_BITS) - g2 << NODE_BITS | s2)
        # --- Karel moves, the humanoid stands still
        dk = state_step[kt]
        if allowed & KF and kar_forward_ok[k]:
            s2, g2 = s + dk, g + kar_forward_cost[kt]
            f2 = g2 + hv_h + h_karel[k + dk]
            if f2 > bound:
                defer(((f2 << G_BITS) - g2 << NODE_BITS | s2) << ACTION_BITS | KAREL_FORWARD)
            elif g2 < get(s2, UNSEEN) >> ACTION_BITS and (not near_h or sight[sight_key + dk]):
                best[s2] = g2 << ACTION_BITS | KAREL_FORWARD
                push(open_heap, (f2 << G_BITS) - g2 << NODE_BITS | s2)
        if allowed & KB and kar_backward_ok[k]:
            s2, g2 = s - dk, g + kar_backward_cost[kt]
            f2 = g2 + hv_h + h_karel[k - dk]
            if f2 > bound:
                defer(((f2 << G_BITS) - g2 << NODE_BITS | s2) << ACTION_BITS | KAREL_BACKWARD)
            elif g2 < get(s2, UNSEEN) >> ACTION_BITS and (not near_h or sight[sight_key - dk]):
                best[s2] = g2 << ACTION_BITS | KAREL_BACKWARD
                push(open_heap, (f2 << G_BITS) - g2 << NODE_BITS | s2)
        g2 = g + kar_turn_cost                    # the camera swings round Karel's centre
        if allowed & KR:
            dt = turn_right[kt]
            s2 = s + dt
            f2 = g2 + hv_h + h_karel[k + dt]
            if f2 > bound:
                defer(((f2 << G_BITS) - g2 << NODE_BITS | s2) << ACTION_BITS | KAREL_RIGHT)
            elif g2 < get(s2, UNSEEN) >> ACTION_BITS and (not near_h or sight[sight_key + dt]):
                best[s2] = g2 << ACTION_BITS | KAREL_RIGHT
                push(open_heap, (f2 << G_BITS) - g2 << NODE_BITS | s2)
        if allowed & KL:
            dt = turn_left[kt]
            s2 = s + dt
            f2 = g2 + hv_h + h_karel[k + dt]
            if f2 > bound:
                defer(((f2 << G_BITS) - g2 << NODE_BITS | s2) << ACTION_BITS | KAREL_LEFT)
            elif g2 < get(s2, UNSEEN) >> ACTION_BITS and (not near_h or sight[sight_key + dt]):
                best[s2] = g2 << ACTION_BITS | KAREL_LEFT
                push(open_heap, (f2 << G_BITS) - g2 << NODE_BITS | s2)
    return SearchOutcome(None, f"goal unreachable: open list empty after {expansions} expansions", 0,
                         expansions, reopened)


def weighted_costs(costs: StepCosts, weight: float) -> tuple[tuple[int, ...], tuple[int, ...], int]:
    """A robot's (forward, backward, turn) step costs as the search adds them: each divided by ``weight``,
    rounded up.

    Ordering nodes by g/w + h is ordering them by g + w·h: weighted A*, without a
    multiplication in the loop or a second heuristic table. The bound: when the
    goal is popped, some node n of an optimal path P* is open, so the path found
    costs at most w·(g'(n) + h(n)) ≤ g*(n) + w·m + w·h*(n) ≤ w·C* + w·m cost units,
    m the steps of P* up to n (rounding up adds less than 1 unit a step, and a
    step's true cost is at most w times its rounded one): w·C*, to w·1e-9 a step."""
    if weight == 1.0:
        return costs.forward, costs.backward, costs.turn
    if not weight > 1.0:
        raise ValueError(f"weighted A*: the weight must be at least 1, got {weight!r}")

    def scaled(c: int) -> int:
        return math.ceil(c / weight)
    return tuple(map(scaled, costs.forward)), tuple(map(scaled, costs.backward)), scaled(costs.turn)


def _f(entry: int) -> int:
    """The f of an open-list entry."""
    rank = entry >> NODE_BITS
    return rank + (-rank & G_MASK) >> G_BITS


def _admit(deferred: list[int], limit: int, best: dict[int, int], open_heap: list[int], n: int, nt: int,
           near: bytes, sight) -> list[int]:
    """Generate the deferred successors below ``limit`` (in deferred-entry terms), in the order they were
    deferred, as the loop would have: a cheaper way to the node, then the line of sight (any move but a
    humanoid turn). Returns the successors still deferred."""
    kept = []
    for item in deferred:
        if item >= limit:
            kept.append(item)
            continue
        entry, action = item >> ACTION_BITS, item & ACTION_MASK
        s2 = entry & NODE_MASK
        g2 = -(entry >> NODE_BITS) & G_MASK
        if g2 >= best.get(s2, UNSEEN) >> ACTION_BITS:
            continue
        if action != HUMANOID_RIGHT and action != HUMANOID_LEFT:
            h2, k2 = divmod(s2, n)
            if near[h2] and not sight[h2 // nt * n + k2]:
                continue
        best[s2] = g2 << ACTION_BITS | action
        heapq.heappush(open_heap, entry)
    return kept


def _unwind(graph: TeamGraph, best: dict[int, int], s: int) -> list[tuple[int, int]]:
    path = []
    while (action := best[s] & ACTION_MASK) != NO_ACTION:
        path.append((action, s))
        s = graph.predecessor(s, action)
    path.reverse()
    return path
