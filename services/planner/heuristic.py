"""Exact cost-to-go of one robot alone, and the A* heuristics built from it.

Each team action moves one robot only, so a team plan's cost is the humanoid's
cost plus Karel's. Dropping every constraint that couples the robots leaves two
independent problems, and

    h(q) = h_H(humanoid state) + h_R(Karel state)

is admissible and consistent when h_H is the humanoid's exact cost-to-go, alone
on the map, to the goal set, and h_R is Karel's exact cost-to-go, alone, to the
Karel states that fit some goal state of the humanoid (THESIS.md §7 constraints
against the goal). Every team step is a step of one robot's solo problem with
the same cost, so h drops by at most the step cost.

The solo cost-to-go D solves D = 0 on the targets and
D(s) = min over actions a (cost(a) + D(succ(s, a))) elsewhere. It is computed
with numpy by alternating two exact relaxations until nothing changes:

- straight runs: along a chain p, p + v, p + 2v, ... of heading t, with c the
  step cost, D(p_k) ← min over reachable m ≥ k of D(p_m) + c·(m − k)
  (forward steps; backward steps the same with m ≤ k), a cumulative minimum;
- turns in place: D(p, t) ← min over t' of D(p, t') + c_turn·(cyclic |t − t'|).
"""

from __future__ import annotations

from array import array

import numpy as np

from services.planner.lattice import COST_UNIT, Lattice, SoloSpace, StepCosts

INF = 2 ** 50               # "unreachable", in cost units; far above any real cost
MAX_CHAIN = 2 ** 11         # keeps the run offsets 2·INF·run below 2**63


class Chains:
    """The lattice cells arranged in chains along one heading's step v = (a, b).

    ``cells[c, k]`` is the flat position index (i·ny + j) of the k-th cell of
    chain c, or the padding index nx·ny past a chain's end; cell k + 1 is cell
    k plus v.
    """

    def __init__(self, lattice: Lattice, a: int, b: int):
        nx, ny = lattice.nx, lattice.ny
        i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        back = np.full(i.shape, np.iinfo(np.int64).max)      # steps back along v before leaving the grid
        for idx, comp, n in ((i, a, nx), (j, b, ny)):
            if comp > 0:
                back = np.minimum(back, idx // comp)
            elif comp < 0:
                back = np.minimum(back, (n - 1 - idx) // -comp)
        start = (i - back * a) * ny + (j - back * b)
        _, chain = np.unique(start.ravel(), return_inverse=True)
        if back.max() >= MAX_CHAIN:
            raise ValueError(f"lattice too fine: chains of {back.max() + 1} cells (at most {MAX_CHAIN})")
        self.cells = np.full((chain.max() + 1, back.max() + 1), nx * ny, dtype=np.int64)
        self.cells[chain, back.ravel()] = np.arange(nx * ny)
        self.real = self.cells < nx * ny


def solo_cost_to_go(space: SoloSpace, costs: StepCosts, targets: np.ndarray,
                    chains: list[Chains]) -> np.ndarray:
    """D, shape (nx, ny, nt), int64 cost units: the exact cost for the robot alone to reach
    ``targets`` (bool, same shape) from each state; INF where it cannot."""
    lat = space.lattice
    nxy = lat.nx * lat.ny
    dist = np.where(targets & space.free[:, :, None], 0, INF).astype(np.int64)
    while True:
        before = dist.copy()
        for t in range(lat.nt):
            _relax_straight(dist, t, space.step_ok[:, :, t], chains[t], costs.forward[t], costs.backward[t], nxy)
        _relax_turns(dist, costs.turn)
        if np.array_equal(before, dist):
            return dist


def _relax_straight(dist: np.ndarray, t: int, step_ok: np.ndarray, chains: Chains,
                    c_forward: int, c_backward: int, nxy: int) -> None:
    """Relax every run of forward and backward steps at heading t, in place."""
    layer = np.append(dist[:, :, t].ravel(), INF)
    link = np.append(step_ok.ravel(), False)[chains.cells]      # link[c, k]: step k → k+1 allowed
    values = layer[chains.cells]
    k = np.arange(values.shape[1], dtype=np.int64)
    # run index along each chain: increases after each forbidden link, so an
    # offset of 2·INF per run stops the cumulative minimum at run ends
    run = np.zeros(values.shape, dtype=np.int64)
    run[:, 1:] = np.cumsum(~link[:, :-1], axis=1)
    big = 2 * INF
    fwd = np.minimum.accumulate((values + c_forward * k + big * run)[:, ::-1], axis=1)[:, ::-1]
    fwd = fwd - big * run - c_forward * k
    bwd = np.minimum.accumulate(values - c_backward * k - big * run, axis=1) + big * run + c_backward * k
    best = np.minimum(np.minimum(values, fwd), bwd)
    best = np.minimum(best, INF)
    layer[chains.cells[chains.real]] = best[chains.real]
    dist[:, :, t] = layer[:nxy].reshape(dist.shape[:2])


def _relax_turns(dist: np.ndarray, c_turn: int) -> None:
    """Close over turns in place: D(t) ← D(t ∓ 1) + c_turn, two laps each way round the
    heading cycle, which covers every shortest sequence of turns."""
    nt = dist.shape[2]
    for direction in (1, -1):
        for n in range(2 * nt):
            t = (direction * n) % nt
            np.minimum(dist[:, :, t], dist[:, :, (t - direction) % nt] + c_turn, out=dist[:, :, t])


def to_lookup(dist: np.ndarray) -> array:
    """A flat array('q') indexed by lattice state, fast to index from Python."""
    return array("q", dist.astype(np.int64).ravel().tobytes())


def euclidean_lower_bound(lattice: Lattice, goal_xy: tuple[float, float], tolerance_m: float,
                          per_metre: float) -> np.ndarray:
    """The plain heuristic: per_metre · (distance to the goal disc), in cost units, shape (nx, ny, nt)."""
    x, y = lattice.grid()
    metres = np.maximum(np.hypot(x - goal_xy[0], y - goal_xy[1]) - tolerance_m, 0.0)
    units = np.floor(per_metre * metres / COST_UNIT).astype(np.int64)
    return np.repeat(units[:, :, None], lattice.nt, axis=2)


def chains_of(lattice: Lattice) -> list[Chains]:
    return [Chains(lattice, a, b) for a, b in lattice.primitives]
