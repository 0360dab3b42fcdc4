"""Exact cost-to-go of one robot alone, and the A* heuristics built from it.

Each team action moves one robot only, so a team plan's cost is the humanoid's
cost plus Karel's. Dropping every constraint that couples the robots leaves two
independent problems, and

    h(q) = h_H(humanoid state) + h_R(Karel state)

is admissible and consistent when h_H is the humanoid's exact cost-to-go, alone
on the map, to the goal set, and h_R is Karel's exact cost-to-go, alone, to the
Karel states that fit some goal state of the humanoid (docs/thesis.md §7 constraints
against the goal). Every team step is a step of one robot's solo problem with
the same cost, so h drops by at most the step cost.

The solo cost-to-go D solves D = 0 on the targets and
D(s) = min over actions a (cost(a) + D(succ(s, a))) elsewhere. It is computed
with numpy by alternating two relaxations until nothing changes:

- straight runs, exact in one pass: along a chain p, p + v, p + 2v, ... of
  heading t, with c the step cost, D(p_k) ← min over m ≥ k reachable by
  allowed steps of D(p_m) + c·(m − k) (forward steps; backward steps the same
  with m ≤ k): a cumulative minimum;
- turns in place: D(p, t ± 1) ← D(p, t) + c_turn.

Starting from D = ∞ off the targets, every value is the cost of some path, and
the fixed point of these relaxations is the Bellman equation above, so the
result is exact (tests compare it with a plain Dijkstra).
"""

from __future__ import annotations

from array import array

import numpy as np

from services.planner.lattice import COST_UNIT, Lattice, SoloSpace, StepCosts

INF = 2 ** 50               # "unreachable", in cost units; far above any real cost
MAX_CHAIN = 2 ** 11         # keeps the run offsets 2·INF·run below 2**63


class Chains:
    """The lattice cells inside the map arranged along one heading's step v = (a, b), in rows.

    A chain is a maximal run of cells inside the map's border p, p + v,
    p + 2v, ... (the map is convex, so a line's cells inside it are one run;
    the lattice's corners outside the border are in no chain). Chains are
    packed end to end into rows of one length (the longest chain first, topped
    up with the shortest), so that little of the matrix is padding.
    The cells are numbered in the order of their flat position index i·ny + j:
    ``positions[c]`` is that index of cell c, and ``cells[r, k]`` the cell in
    slot k of row r, or the padding index ``positions.size``. Slot k + 1 holds
    cell(k) + v except after a chain's last cell, whose step leaves the map and
    so is never allowed: that forbidden step is what keeps packed chains apart.
    """

    def __init__(self, lattice: Lattice, a: int, b: int):
        nx, ny, world = lattice.nx, lattice.ny, lattice.world
        inside = np.flatnonzero(lattice.inside.ravel())
        i, j = np.divmod(inside, ny)
        back = np.full(inside.size, np.iinfo(np.int64).max)  # steps back along v before leaving the map
        for idx, comp, n in ((i, a, nx), (j, b, ny)):
            if comp > 0:
                back = np.minimum(back, idx // comp)
            elif comp < 0:
                back = np.minimum(back, (n - 1 - idx) // -comp)
        dx = lattice.offset_m(a, b)[0]                     # the rows' x range is the border's
        x = lattice.x.ravel()[inside]
        if dx > 0:
            back = np.minimum(back, np.floor((x - world.x_min_m) / dx + 1e-9).astype(np.int64))
        elif dx < 0:
            back = np.minimum(back, np.floor((world.x_max_m - x) / -dx + 1e-9).astype(np.int64))
        start = (i - back * a) * ny + (j - back * b)
        chain_of_start = np.full(nx * ny, -1)
        chain_of_start[start[back == 0]] = np.arange(np.count_nonzero(back == 0))
        chain = chain_of_start[start]
        length = np.bincount(chain)
        width = int(length.max())
        if width > MAX_CHAIN:
            raise ValueError(f"lattice too fine: chains of {width} cells (at most {MAX_CHAIN})")
        row, column = [0] * length.size, [0] * length.size
        order = np.argsort(-length, kind="stable").tolist()
        length = length.tolist()
        lo, hi, r = 0, len(order) - 1, 0
        while lo <= hi:
            c, lo = order[lo], lo + 1
            row[c], column[c], used = r, 0, length[c]
            while lo <= hi and used + length[order[hi]] <= width:
                c, hi = order[hi], hi - 1
                row[c], column[c], used = r, used, used + length[c]
            r += 1
        row, column = np.array(row), np.array(column)
        cells = np.full((r, width), inside.size, dtype=np.int64)
        cells.ravel()[row[chain] * width + column[chain] + back] = np.arange(inside.size)
        self.cells, self.positions = cells, inside

    def reversed(self) -> Chains:
        """The chains of the opposite step −v: every row read backwards."""
        other = object.__new__(Chains)
        other.cells, other.positions = np.ascontiguousarray(self.cells[:, ::-1]), self.positions
        return other


class SoloCostToGo:
    """Solver of one robot's exact cost-to-go on one map (see the module doc).

    Built once per robot, map and parameters: for each heading it keeps the
    chains and, per chain cell, the offsets that turn the two straight
    relaxations into plain cumulative minima. ``solve(targets)`` sweeps the
    headings in turn, in alternating directions (Gauss–Seidel: a heading's
    result feeds its neighbours at once), until nothing changes; a heading
    whose layer did not change since its last relaxation (or holds no target
    yet) is skipped.
    """

    def __init__(self, space: SoloSpace, costs: StepCosts, chains: list[Chains]):
        lat = space.lattice
        self.space, self.costs, self.chains = space, costs, chains
        self.nt, self.nxy = lat.nt, lat.nx * lat.ny
        self.positions = chains[0].positions              # the cells inside the map, by flat position index
        self.forward_offset, self.backward_offset = [], []     # c_f·k + 2·INF·run and c_b·k + 2·INF·run
        self._scratch: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for t, ch in enumerate(chains):
            link = np.append(space.step_ok[:, :, t].ravel()[ch.positions], False)[ch.cells]   # step k → k+1 allowed
            # run index along each chain, bumped after each forbidden step: an
            # offset of 2·INF per run stops the cumulative minima at run ends
            runs = np.zeros(ch.cells.shape, dtype=np.int64)
            np.cumsum(~link[:, :-1], axis=1, out=runs[:, 1:])
            runs *= 2 * INF
            k = np.arange(ch.cells.shape[1], dtype=np.int64)
            forward = runs + costs.forward[t] * k
            self.forward_offset.append(forward)
            self.backward_offset.append(forward if costs.backward[t] == costs.forward[t]
                                        else runs + costs.backward[t] * k)

    def solve(self, targets: np.ndarray) -> np.ndarray:
        """D, shape (nx, ny, nt), int64 cost units: the exact cost for the robot alone to
        reach ``targets`` (bool, same shape) from each state; INF where it cannot."""
        nt, nxy, c_turn, positions = self.nt, self.nxy, self.costs.turn, self.positions
        # layer t holds heading t over the cells inside the map, plus one INF cell for chain padding
        dist = np.full((nt, positions.size + 1), INF, dtype=np.int64)
        seeds = (targets & self.space.free[:, :, None]).reshape(nxy, nt)[positions].T
        dist[:, :-1][seeds] = 0
        dirty = seeds.any(axis=1).tolist()              # a layer of INF alone has nothing to relax
        sweep = 0
        while any(dirty):
            order = range(nt) if sweep % 2 == 0 else range(nt - 1, -1, -1)   # alternate directions
            sweep += 1
            for t in order:
                if not dirty[t]:
                    continue
                dirty[t] = False
                self._relax_straight(dist[t], t)
                lowered = dist[t] + c_turn
                for u in ((t + 1) % nt, (t - 1) % nt):      # one turn from u reaches t
                    if (lowered < dist[u]).any():
                        np.minimum(dist[u], lowered, out=dist[u])
                        dirty[u] = True
        out = np.full((nxy, nt), INF, dtype=np.int64)      # the lattice's corners outside the map: INF
        out[positions] = dist[:, :-1].T
        return out.reshape(targets.shape)

    def _relax_straight(self, layer: np.ndarray, t: int) -> None:
        """Heading t, in place: D(p_k) ← min(D(p_m) + c_f·(m − k) for m ≥ k,
        D(p_m) + c_b·(k − m) for m ≤ k), m within k's run of allowed steps.

        m = k is in both minima, so no value rises (none passes INF), and the
        padding slots, each a run of its own, keep their INF."""
        ch = self.chains[t]
        fo, bo = self.forward_offset[t], self.backward_offset[t]
        values, forward, backward = self._buffers(ch.cells.shape)
        np.take(layer, ch.cells, out=values)
        np.add(values, fo, out=forward)
        np.minimum.accumulate(forward[:, ::-1], axis=1, out=forward[:, ::-1])   # min over m ≥ k
        np.subtract(forward, fo, out=forward)
        np.subtract(values, bo, out=backward)
        np.minimum.accumulate(backward, axis=1, out=backward)                 # min over m ≤ k
        np.add(backward, bo, out=backward)
        np.minimum(forward, backward, out=forward)
        layer[ch.cells] = forward

    def _buffers(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Three scratch int64 arrays of this shape, reused across passes."""
        if shape not in self._scratch:
            self._scratch[shape] = tuple(np.empty(shape, dtype=np.int64) for _ in range(3))
        return self._scratch[shape]


def to_lookup(dist: np.ndarray) -> array:
    """A flat array('q') indexed by lattice state, fast to index from Python."""
    out = array("q")
    out.frombytes(memoryview(np.ascontiguousarray(dist, dtype=np.int64)).cast("B"))   # one copy
    return out


def euclidean_lower_bound(lattice: Lattice, goal_xy: tuple[float, float], tolerance_m: float,
                          per_metre: float) -> np.ndarray:
    """The plain heuristic: per_metre · (distance to the goal disc), in cost units, shape (nx, ny, nt)."""
    x, y = lattice.grid()
    metres = np.maximum(np.hypot(x - goal_xy[0], y - goal_xy[1]) - tolerance_m, 0.0)
    units = np.floor(per_metre * metres / COST_UNIT).astype(np.int64)
    return np.repeat(units[:, :, None], lattice.nt, axis=2)


def chains_of(lattice: Lattice) -> list[Chains]:
    """The chains of every heading; those of −v are those of v with each row reversed."""
    built: dict[tuple[int, int], Chains] = {}
    for a, b in lattice.primitives:
        if (-a, -b) in built:
            built[(a, b)] = built[(-a, -b)].reversed()
        elif (a, b) not in built:
            built[(a, b)] = Chains(lattice, a, b)
    return [built[v] for v in lattice.primitives]
