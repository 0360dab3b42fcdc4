"""How much of the mission is left: the humanoid's walk to the goal and the nominal time, from the segments.

Pure functions of the executor's segments (:mod:`services.executor.segments`)
and where it is in them, for its status (``walk_left_m``, ``time_left_s``,
``eta_s``; docs/executor.md). A segment's nominal duration is its amount at
the robot's commanded rate (the command model, not the true robots).
"""

from __future__ import annotations

from collections.abc import Sequence

from services.executor.segments import Segment


def nominal_s(seg: Segment, walk_mps: float, turn_radps: float, karel_mps: float, karel_radps: float) -> float:
    """A segment's duration under the command model: its amount at the robot's commanded rate."""
    if seg.robot == "humanoid":
        rate = turn_radps if seg.is_turn else walk_mps
    else:
        rate = karel_radps if seg.is_turn else karel_mps
    return abs(seg.amount) / rate


def mission_left(segs: Sequence[Segment], nominal: Sequence[float], index: int, done: dict[int, float],
                 beyond_m: float, walk_mps: float) -> tuple[float, float]:
    """(the humanoid's walk left to the goal m, the mission's nominal time left s) from segment ``index`` on.

    ``done``: the fraction done of the segments under way (the current one, and
    Karel's partner segment when the two robots move together). The rest of the
    plan counts in full; a humanoid segment and a Karel segment that follows it
    run together, so the pair lasts the longer of the two. A plan that ends short
    of the goal (a bridge) adds the straight walk of ``beyond_m`` from its end.
    """
    walk = time_s = 0.0
    i = index
    while i < len(segs):
        f, sg = 1.0 - done.get(i, 0.0), segs[i]
        t = f * nominal[i]
        if sg.robot == "humanoid" and not sg.is_turn:
            walk += f * abs(sg.amount)
        if i + 1 < len(segs) and segs[i + 1].follows and sg.robot == "humanoid":    # a pair: together
            t = max(t, (1.0 - done.get(i + 1, 0.0)) * nominal[i + 1])
            i += 1
        time_s += t
        i += 1
    return walk + beyond_m, time_s + beyond_m / walk_mps
