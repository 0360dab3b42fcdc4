"""Plan steps merged into segments: runs of one robot doing one move.

A plan (the planner's JSON, docs/executor.md) is a list of steps; each names an
action (one robot, one move of one lattice step, docs/thesis.md §7) and gives both
robots' poses *after* the step as ``[x m, y m, theta deg]``. Consecutive steps
of the same robot and move form one :class:`Segment`, executed as one
continuous motion: the humanoid keeps one IR command, Karel drives one
straight line or one turn in place.

Internally poses are ``(x m, y m, theta rad)`` tuples (docs/thesis.md §2); the plan's
degrees are converted once here.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

from shared.geometry import wrap_scalar

log = logging.getLogger(__name__)

ROBOTS = ("humanoid", "karel")
#: move names; for the humanoid they are also its IR command names (shared/ir_codes.py)
MOVES = ("forward", "backward", "turn_right", "turn_left")

Pose = tuple[float, float, float]

_ROBOT_WORDS = {
    "humanoid": "humanoid", "hum": "humanoid", "human": "humanoid", "h": "humanoid",
    "robosapien": "humanoid", "toy": "humanoid",
    "karel": "karel", "robot": "karel", "rob": "karel", "k": "karel", "r": "karel", "wheeled": "karel",
}
_MOVE_WORDS = {
    "forward": "forward", "fwd": "forward", "f": "forward", "ahead": "forward", "fw": "forward",
    "backward": "backward", "backwards": "backward", "back": "backward", "bwd": "backward",
    "b": "backward", "bw": "backward", "reverse": "backward",
    "cw": "turn_right", "clockwise": "turn_right", "right": "turn_right", "turnright": "turn_right",
    "tr": "turn_right",
    "ccw": "turn_left", "counterclockwise": "turn_left", "anticlockwise": "turn_left",
    "left": "turn_left", "turnleft": "turn_left", "tl": "turn_left", "acw": "turn_left",
}
_FILLER = {"turn", "rotate", "step", "move", "walk", "drive", "go"}


def parse_action(name: str | Sequence[str]) -> tuple[str, str]:
    """``(robot, move)`` of a plan action: robot in :data:`ROBOTS`, move in :data:`MOVES`.

    The planner spells actions ``"<robot>_<move>"`` with the IR remote's words
    (``services/planner/team.py`` ``ACTIONS``: ``humanoid_forward``,
    ``karel_turn_left``, ...). Other spellings are accepted too, case-insensitive,
    with any of ``_ - . : /`` or spaces as separators: robot ``humanoid|hum|h``
    or ``karel|robot|rob|k|r``; move ``forward|fwd``, ``backward|back``,
    ``turn_right|right|cw|clockwise``, ``turn_left|left|ccw|counterclockwise``.
    A ``(robot, move)`` pair is accepted as well. Raises ``ValueError`` otherwise.
    """
    if isinstance(name, str):
        text = re.sub(r"([a-z])([A-Z])", r"\1_\2", name.strip())
        words = [w for w in re.split(r"[\s_\-.:/,]+", text.lower()) if w]
    else:
        words = [str(w).lower() for w in name]
    robots = {_ROBOT_WORDS[w] for w in words if w in _ROBOT_WORDS}
    moves = {_MOVE_WORDS[w] for w in words if w in _MOVE_WORDS}
    leftover = [w for w in words if w not in _ROBOT_WORDS and w not in _MOVE_WORDS and w not in _FILLER]
    robot = robots.pop() if len(robots) == 1 else None
    move = moves.pop() if len(moves) == 1 else None
    if robot is None or move is None or leftover:
        raise ValueError(f"cannot read plan action {name!r}: expected '<robot>_<move>' with robot in "
                         f"{ROBOTS} and move in {MOVES} (or cw/ccw/fwd/back)")
    return robot, move


def pose_from_plan(p: Sequence[float]) -> Pose:
    """``[x m, y m, theta deg]`` (plan JSON) → ``(x m, y m, theta rad)``."""
    if len(p) != 3:
        raise ValueError(f"a plan pose is [x_m, y_m, theta_deg], got {p!r}")
    x, y, deg = (float(v) for v in p)
    if not all(math.isfinite(v) for v in (x, y, deg)):
        raise ValueError(f"plan pose is not finite: {p!r}")
    return (x, y, wrap_scalar(math.radians(deg)))


def pose_to_plan(p: Sequence[float]) -> list[float]:
    """``(x m, y m, theta rad)`` → ``[x m, y m, theta deg]`` (for a planner request)."""
    return [float(p[0]), float(p[1]), math.degrees(wrap_scalar(float(p[2])))]


@dataclass(frozen=True)
class Segment:
    """Consecutive plan steps of one robot and one move.

    ``amount`` is signed: metres along the robot's heading for walks
    (negative for ``backward``), radians counter-clockwise for turns (negative
    for ``turn_right``); turn amounts add the steps' wrapped heading changes,
    so turns beyond 180° are kept. ``first_step``..``last_step`` (inclusive)
    index the plan's steps. ``follows``: a run of Karel's that may be driven
    together with the humanoid's run just before it, Karel's progress along its
    run never ahead of the humanoid's along its own (the plan's ``concurrent``,
    services/planner/overlap.py).
    """
    robot: str
    move: str
    amount: float
    start_humanoid: Pose
    start_karel: Pose
    end_humanoid: Pose
    end_karel: Pose
    first_step: int
    last_step: int
    follows: bool = False

    @property
    def is_turn(self) -> bool:
        return self.move in ("turn_left", "turn_right")

    @property
    def n_steps(self) -> int:
        return self.last_step - self.first_step + 1

    @property
    def steps(self) -> range:
        return range(self.first_step, self.last_step + 1)

    @property
    def start(self) -> Pose:
        """The moving robot's start pose."""
        return self.start_humanoid if self.robot == "humanoid" else self.start_karel

    @property
    def end(self) -> Pose:
        """The moving robot's end pose."""
        return self.end_humanoid if self.robot == "humanoid" else self.end_karel

    @property
    def length_m(self) -> float:
        """Straight-line distance from the moving robot's start to its end (0 for turns)."""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])


def _same_pose(a: Pose, b: Pose, tol_m: float = 1e-6, tol_rad: float = 1e-6) -> bool:
    return (math.hypot(a[0] - b[0], a[1] - b[1]) <= tol_m
            and abs(wrap_scalar(a[2] - b[2])) <= tol_rad)


def read_steps(steps: Iterable[dict]) -> list[tuple[str, str, Pose, Pose]]:
    """Plan steps → ``[(robot, move, humanoid pose, karel pose)]`` in radians; ValueError if malformed."""
    out = []
    for i, step in enumerate(steps):
        try:
            robot, move = parse_action(step["action"])
            out.append((robot, move, pose_from_plan(step["humanoid"]), pose_from_plan(step["karel"])))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"plan step {i}: {exc}") from None
    return out


def build_segments(steps: Iterable[dict], start_humanoid: Pose, start_karel: Pose,
                   concurrent: Iterable[int] = ()) -> list[Segment]:
    """Merge plan steps into segments, starting from the given poses (radians).

    ``concurrent``: first steps of runs that may start with the run before them
    (the plan's ``concurrent``); a Karel segment starting there right after a
    humanoid segment ``follows`` it.

    A step that moves the wrong robot (the other one's pose changes) or turns
    the wrong way is logged as a warning, not refused: the executor tracks the
    poses the plan gives, and its drift check catches a plan it cannot follow.
    """
    parsed = read_steps(steps)
    segments: list[Segment] = []
    h0, k0 = tuple(map(float, start_humanoid)), tuple(map(float, start_karel))
    run_start = 0
    amount = 0.0
    seg_h0, seg_k0 = h0, k0
    prev_h, prev_k = h0, k0
    for i, (robot, move, h, k) in enumerate(parsed):
        still_prev, still_now = (prev_k, k) if robot == "humanoid" else (prev_h, h)
        if not _same_pose(still_prev, still_now, 1e-4, 1e-4):
            log.warning("plan step %d (%s_%s) also moves the other robot", i, robot, move)
        moved_prev, moved_now = (prev_h, h) if robot == "humanoid" else (prev_k, k)
        if move in ("turn_left", "turn_right"):
            delta = wrap_scalar(moved_now[2] - moved_prev[2])
            if (delta > 0) != (move == "turn_left") or abs(delta) < 1e-9:
                log.warning("plan step %d: %s_%s changes the heading by %.1f°", i, robot, move, math.degrees(delta))
        else:
            delta = math.hypot(moved_now[0] - moved_prev[0], moved_now[1] - moved_prev[1])
            delta = -delta if move == "backward" else delta
        if i > run_start and (robot, move) != (parsed[i - 1][0], parsed[i - 1][1]):
            segments.append(Segment(parsed[run_start][0], parsed[run_start][1], amount, seg_h0, seg_k0,
                                    prev_h, prev_k, run_start, i - 1))
            run_start, amount, seg_h0, seg_k0 = i, 0.0, prev_h, prev_k
        amount += delta
        prev_h, prev_k = h, k
    if parsed:
        segments.append(Segment(parsed[run_start][0], parsed[run_start][1], amount, seg_h0, seg_k0,
                                prev_h, prev_k, run_start, len(parsed) - 1))
    together = set(concurrent)
    return [replace(seg, follows=True) if (seg.robot == "karel" and seg.first_step in together and i
                                           and segments[i - 1].robot == "humanoid") else seg
            for i, seg in enumerate(segments)]


def infer_start(steps: Sequence[dict], humanoid_est: Pose, karel_est: Pose) -> tuple[Pose, Pose]:
    """Start poses for a plan that does not state its start (poses in radians).

    Steps give poses *after* each step, so the first step leaves its still
    robot where it started: that robot starts at its step-0 pose. The robot that
    moves in step 0 starts at its estimate, except for what the move keeps: a
    walk keeps the planned heading, a turn keeps the planned position. With no
    steps the estimates are the start.
    """
    h0, k0 = tuple(map(float, humanoid_est)), tuple(map(float, karel_est))
    if not steps:
        return h0, k0
    (robot, move, h, k), = read_steps(steps[:1])
    moved_est, moved_plan = (h0, h) if robot == "humanoid" else (k0, k)
    if move in ("turn_left", "turn_right"):
        start = (moved_plan[0], moved_plan[1], moved_est[2])
    else:
        start = (moved_est[0], moved_est[1], moved_plan[2])
    return (start, k) if robot == "humanoid" else (h, start)
