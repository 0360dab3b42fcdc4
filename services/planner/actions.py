"""The 8 team actions (docs/thesis.md §7): one robot moves, the other stands still.

Names use the IR remote's words (docs/thesis.md §1); right is clockwise (−Δθ).
An action's index is also its bit in PairTable.moves.
"""

ACTIONS = ("humanoid_forward", "humanoid_backward", "humanoid_turn_right", "humanoid_turn_left",
           "karel_forward", "karel_backward", "karel_turn_right", "karel_turn_left")
HUMANOID_FORWARD, HUMANOID_BACKWARD, HUMANOID_RIGHT, HUMANOID_LEFT, \
    KAREL_FORWARD, KAREL_BACKWARD, KAREL_RIGHT, KAREL_LEFT = range(8)
