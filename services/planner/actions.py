"""The 8 team actions (docs/thesis.md §7): one robot moves, the other stands still.

Names use the IR remote's words (docs/thesis.md §1); right is clockwise (−Δθ).
An action's index is also its bit in PairTable.moves.
"""

from shared.messages import PLAN_ACTIONS

ACTIONS = PLAN_ACTIONS      # the names on the bus (plan.actions)

HUMANOID_FORWARD, HUMANOID_BACKWARD, HUMANOID_RIGHT, HUMANOID_LEFT, \
    KAREL_FORWARD, KAREL_BACKWARD, KAREL_RIGHT, KAREL_LEFT = range(8)
