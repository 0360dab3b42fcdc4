"""The team's configuration graph (docs/thesis.md §7).

A node is a configuration q = (x_H, y_H, θ_H, x_R, y_R, θ_R) on the lattice,
encoded as ``s = h·N + k`` with h and k the humanoid's and Karel's lattice
states (lattice.py) and N their count. It has up to 8 successors: one robot
steps forward or backward along its heading, or turns in place by Δθ either
way, while the other stands still (search.py generates them).

A configuration is valid when both discs are free on the map (SoloSpace), the
constraints between the robots hold (PairTable) and the line of sight is clear
(LineOfSight). A transition is valid when both ends are valid and the moving
disc's swept capsule stays off the obstacles and off the other robot. The
visibility constraints (distance, field of view, marker angle, line of sight)
hold at the configurations, the thesis's definition; between two
configurations a robot moves at most one step (≤ √3·step_m = 0.035 m) or turns Δθ in place.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass

import numpy as np

from services.planner.actions import ACTIONS as ACTIONS  # re-exported: the executor reads team.ACTIONS
from services.planner.actions import KAREL_FORWARD
from services.planner.lattice import Lattice, SoloSpace, StepCosts
from services.planner.pairs import LineOfSight, PairTable
from services.planner.params import PlannerParams
from shared.maps import WorldMap


@dataclass(frozen=True)
class Robot:
    """One robot's part of the graph: its solo space and step costs."""
    name: str
    space: SoloSpace
    costs: StepCosts


class TeamGraph:
    """Configurations and validity of the team; static per map and parameters."""

    def __init__(self, world: WorldMap, params: PlannerParams):
        self.lattice = lat = Lattice(world, params)
        self.params = params
        self.humanoid = Robot("humanoid", SoloSpace(lat, params.humanoid_radius_m + params.clearance_m),
                              StepCosts.of(lat, params.K1, params.K2, params.K3, params.L_hum_m))
        self.karel = Robot("karel", SoloSpace(lat, params.karel_radius_m + params.clearance_m),
                           StepCosts.of(lat, params.K4, params.K5, params.K6, params.L_rob_m))
        self.pairs = PairTable(lat, params)
        self.sight = LineOfSight(lat, params)
        self.n = lat.n_states
        nt, w = lat.nt, self.pairs.width
        # per heading: change of a lattice state for one forward step, and of the pair key
        # when that step moves the offset humanoid − Karel by +v
        self.state_step = [(a * lat.ny + b) * nt for a, b in lat.primitives]
        self.key_step = [(a * w + b) * nt * nt for a, b in lat.primitives]
        self.turn_left = [(t + 1) % nt - t for t in range(nt)]     # change of a state for a +Δθ turn
        self.turn_right = [(t - 1) % nt - t for t in range(nt)]
        # the pair key of (h, k) is pair_base_h[h // nt] − pair_base_k[k // nt] + (h % nt)·nt + k % nt
        i, j = np.divmod(np.arange(lat.nx * lat.ny), lat.ny)
        base = (i * w + j) * nt * nt
        self.pair_base_k = array("q", base.tobytes())
        self.pair_base_h = array("q", (base + self.pairs.key(0, 0, 0, 0)).tobytes())

    def encode(self, h: int, k: int) -> int:
        return h * self.n + k

    def decode(self, s: int) -> tuple[int, int]:
        return divmod(s, self.n)

    def pair_key(self, h: int, k: int) -> int:
        """PairTable.key of the configuration (h, k) (its offset must be within the table)."""
        nt = self.lattice.nt
        (hp, ht), (kp, kt) = divmod(h, nt), divmod(k, nt)
        return self.pair_base_h[hp] - self.pair_base_k[kp] + ht * nt + kt

    def violations(self, h: int, k: int) -> list[str]:
        """Every constraint the configuration (h, k) breaks, named with the robot."""
        out = [f"{robot.name} collides with {what}"
               for robot, state in ((self.humanoid, h), (self.karel, k))
               for what in robot.space.collisions(state)]
        lat = self.lattice
        hi, hj, ht = lat.decode(h)
        ki, kj, kt = lat.decode(k)
        dx, dy = hi - ki, hj - kj
        if max(abs(dx), abs(dy)) > self.pairs.radius or not self.pairs.ok[self.pairs.key(dx, dy, ht, kt)]:
            out += self.pairs.failed(dx, dy, ht, kt)
        blocker = self.sight.blocker(h, k)
        if blocker is not None:
            out.append(f"line of sight from Karel's camera to the marker blocked by obstacle {blocker}")
        return out

    def successor(self, h: int, k: int, action: int) -> tuple[int, int] | None:
        """The configuration ``action`` leads to from (h, k), or None when the transition is invalid.

        The same rules as the search's inner loop (search.py), one action at a time.
        """
        nt = self.lattice.nt
        if not self.pairs.moves[self.pair_key(h, k)] & (1 << action):
            return None
        robot, state = (self.humanoid, h) if action < KAREL_FORWARD else (self.karel, k)
        t = state % nt
        kind = action % 4                      # forward, backward, right, left (actions.py)
        if kind == 0:
            if not robot.space.forward_ok[state]:
                return None
            new = state + self.state_step[t]
        elif kind == 1:
            if not robot.space.backward_ok[state]:
                return None
            new = state - self.state_step[t]
        else:
            new = state + (self.turn_right if kind == 2 else self.turn_left)[t]
        h2, k2 = (new, k) if robot is self.humanoid else (h, new)
        if (kind < 2 or robot is self.karel) and not self.sight.clear(h2, k2):
            return None
        return h2, k2

    def predecessor(self, s: int, action: int) -> int:
        """The configuration from which ``action`` leads to s."""
        h, k = divmod(s, self.n)
        nt = self.lattice.nt
        ht, kt = h % nt, k % nt
        return s - (self.state_step[ht] * self.n, -self.state_step[ht] * self.n,
                    -self.turn_left[ht] * self.n, -self.turn_right[ht] * self.n,
                    self.state_step[kt], -self.state_step[kt],
                    -self.turn_left[kt], -self.turn_right[kt])[action]

    def action_cost(self, action: int, h: int, k: int) -> float:
        """The thesis cost (3.8) of an action taken from (h, k): K·ΔL for steps, K·Δθ·L/2 for turns."""
        lat, p = self.lattice, self.params
        length = lat.step_length_m[(h if action < KAREL_FORWARD else k) % lat.nt]
        turn = p.step_rad
        return (p.K1 * length, p.K2 * length, p.K3 * turn * p.L_hum_m / 2, p.K3 * turn * p.L_hum_m / 2,
                p.K4 * length, p.K5 * length, p.K6 * turn * p.L_rob_m / 2, p.K6 * turn * p.L_rob_m / 2)[action]
