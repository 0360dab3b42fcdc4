"""Group a plan's moves into long runs, at the same cost.

A* returns one optimal interleaving of the two robots' moves, and among the
many of equal cost it often alternates (humanoid step, Karel step, ...): a
plan of several hundred one-step segments that is slow to execute, since each
switch between the robots costs a stop and a settle. Each robot's own
sequence of moves, and so the cost, stays the same in every interleaving
(an action's cost depends only on the mover's own state), so we may choose
the interleaving freely among the valid ones.

``group_moves`` does so by dynamic programming over the grid of (i, j) = (moves
done by the humanoid, by Karel): a cell is the configuration (h_i, k_j); a
move right or up is valid when the graph's transition rules allow it
(TeamGraph.successor); the cost counts the segments, i.e. the changes of
action between consecutive moves. The A* interleaving is one path of the
grid, so a valid one always exists and the result has at most as many
segments.
"""

from __future__ import annotations

from services.planner.team import TeamGraph


def runs(actions: list[int]) -> int:
    """Number of maximal runs of equal consecutive actions."""
    return sum(1 for i, a in enumerate(actions) if i == 0 or actions[i - 1] != a)


def group_moves(graph: TeamGraph, h0: int, k0: int, path: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Re-interleave ``path`` [(action, configuration)] from (h0, k0) with the fewest segments."""
    hum, kar = [], []                        # each robot's own (action, state after)
    for action, s in path:
        h, k = graph.decode(s)
        (hum.append((action, h)) if action < 4 else kar.append((action, k)))
    n_h, n_k = len(hum), len(kar)
    hs = [h0] + [h for _, h in hum]
    ks = [k0] + [k for _, k in kar]
    INF = 1 << 30
    # best[(i, j, r)]: fewest segments reaching cell (i, j) with robot r (0 humanoid, 1 Karel) moving last
    best: dict[tuple[int, int, int], int] = {(0, 0, 0): 0, (0, 0, 1): 0}
    came: dict[tuple[int, int, int], tuple[int, int, int]] = {}
    reached = [(0, 0)]                       # the cells (i, j) with i + j = total reached so far
    for _ in range(n_h + n_k):
        ahead: set[tuple[int, int]] = set()
        for i, j in sorted(reached):         # i ascending, as a sweep of the whole diagonal would go
            for r in (0, 1):
                cost = best.get((i, j, r), INF)
                if cost >= INF:
                    continue
                last = (hum[i - 1][0] if i else None) if r == 0 else (kar[j - 1][0] if j else None)
                for mover in (0, 1):
                    if mover == 0 and i < n_h:
                        action, nxt = hum[i][0], (i + 1, j, 0)
                    elif mover == 1 and j < n_k:
                        action, nxt = kar[j][0], (i, j + 1, 1)
                    else:
                        continue
                    step = 0 if (mover == r and action == last) else 1
                    if cost + step >= best.get(nxt, INF):
                        continue
                    if graph.successor(hs[i], ks[j], action) != (hs[nxt[0]], ks[nxt[1]]):
                        continue
                    best[nxt], came[nxt] = cost + step, (i, j, r)
                    ahead.add(nxt[:2])
        reached = list(ahead)
    end = min(((n_h, n_k, r) for r in (0, 1) if (n_h, n_k, r) in best), key=lambda c: best[c])
    order = []
    cell = end
    while cell[:2] != (0, 0):
        prev = came[cell]
        i, j, r = cell
        order.append((hum[i - 1][0], graph.encode(hs[i], ks[j])) if r == 0 else
                     (kar[j - 1][0], graph.encode(hs[i], ks[j])))
        cell = prev
    order.reverse()
    return order
