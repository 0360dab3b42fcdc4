"""The bus's messages: one frozen dataclass per schema, each field's wire description beside it.

A payload is a msgpack map (see :mod:`shared.codec`)::

    {"v": 1, "schema": "pose2d", "stamp_ns": 1765..., "frame": "world",
     "seq": 42, "body": {...}}

A message class holds the header's ``stamp_ns`` and the body's fields. Each
field is declared with :func:`f`: its wire kind, meaning, unit, allowed values
and, for a map, its known keys (a :class:`Spec`). Kinds: ``float`` (finite),
``int``, ``str``, ``bool``, ``bytes``, ``array[SHAPE]`` (``*`` is any length; an
array travels as ``{"dtype": "<f8", "shape": [3, 3], "data": <raw bytes>}``),
``list[str]``, ``map`` (string keys; free values unless its keys are declared)
and ``any`` (a value of any kind, only inside a map). An optional field may be
absent (never nil); it is None here.

These declarations are the one source of the wire format: the codec validates
against :data:`SCHEMAS`, and docs/bus.md and docs/schemas/*.json
(:mod:`shared.json_schema`) are generated from them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np

from shared.ir_codes import NAMES as IR_COMMANDS

M = TypeVar("M", bound="Msg")

#: the payload format's version (the header's ``v``)
VERSION = 1
KINDS = ("float", "int", "str", "bool", "bytes", "list[str]", "map", "any")   # and array[SHAPE]


@dataclass(frozen=True)
class Spec:
    """One value on the wire: its kind and what it means.

    ``unit`` is the unit of the value (of every element, for an array), ``columns``
    names an array's last axis ((name, unit) per column, when they differ),
    ``enum`` the allowed values (of each item, for ``list[str]``), ``minimum`` the least
    allowed number, ``maximum`` the largest (for a float array: of every element's magnitude), ``max_rows``
    the most rows an array may have (its first axis: a hostile or broken sender's ten thousand lines would
    stall their reader) or items a list, ``special``
    the meaning of special values (empty arrays, zeros, absence). A ``map``
    lists its known ``keys``; ``others`` describes the keys it does not list
    (None: no other key is expected). ``nullable``: may be nil (map values only).
    """
    kind: str
    doc: str = ""
    unit: str = ""
    enum: tuple = ()
    minimum: int | None = None
    maximum: float | None = None
    max_rows: int | None = None
    optional: bool = False
    nullable: bool = False
    columns: tuple[tuple[str, str], ...] = ()
    special: str = ""
    keys: Mapping[str, Spec] = dataclasses.field(default_factory=dict)
    others: Spec | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS and not self.kind.startswith("array["):
            raise ValueError(f"unknown field kind {self.kind!r}")


def f(kind: str, doc: str = "", optional: bool = False, **more: Any) -> Any:
    """A message field of wire ``kind`` (more: the :class:`Spec`'s unit, enum, columns, ...); an optional
    one defaults to None."""
    meta = {"spec": Spec(kind, doc, optional=optional, **more)}
    return dataclasses.field(default=None, metadata=meta) if optional else dataclasses.field(metadata=meta)


#: the header of every payload (the body's fields are the message class's)
HEADER: dict[str, Spec] = {
    "v": Spec("int", "payload format version", enum=(VERSION,)),
    "schema": Spec("str", "the message schema (the body's layout), e.g. pose2d"),
    "stamp_ns": Spec("int", "when the data was produced (a measurement: when it was taken), since the Unix "
                            "epoch", unit="ns", minimum=0, maximum=2**63 - 1, special="0: no data yet (a status sent before the first "
                                                              "measurement)"),
    "frame": Spec("str", "the frame the body's geometry is in (docs/bus.md, Frames), or the component a "
                           "status is about",
                  special='"": no frame (queryable requests and replies, service health)'),
    "seq": Spec("int", "per publisher: 1 for its first message, +1 for each next",
                special="0: not from a publisher (queryable requests and replies)"),
}


@dataclass(frozen=True, kw_only=True, eq=False)
class Msg:
    """The header's stamp and, in subclasses, the body's fields."""

    SCHEMA: ClassVar[str] = ""
    MAX_BYTES: ClassVar[int] = 0
    stamp_ns: int

    def body(self) -> dict[str, Any]:
        """The body map for the codec (absent optional fields left out)."""
        return {fl.name: getattr(self, fl.name) for fl in dataclasses.fields(self)
                if fl.name != "stamp_ns" and getattr(self, fl.name) is not None}

    @classmethod
    def from_body(cls: type[M], stamp_ns: int, body: dict[str, Any]) -> M:
        """From a body the codec validated (unknown fields were already dropped)."""
        return cls(stamp_ns=stamp_ns, **body)


MESSAGES: dict[str, type[Msg]] = {}


def message(schema: str, max_bytes: int = 64 * 1024):
    """Declare a message class for ``schema`` (frozen, keyword-only, registered); a payload of it larger than
    ``max_bytes`` is refused before it is unpacked."""
    def wrap(cls: type[M]) -> type[M]:
        cls = dataclass(frozen=True, kw_only=True, eq=False)(cls)
        cls.SCHEMA, cls.MAX_BYTES = schema, max_bytes
        MESSAGES[schema] = cls
        return cls
    return wrap


# -- the vocabularies of the wire (the code that produces or reads these values uses them) ----------

#: karel.image encodings: raw mono8 (1 byte a pixel), raw bgr8 (3: blue, green, red), or a compressed file
IMAGE_ENCODINGS = ("mono8", "bgr8", "jpeg", "png")
#: plan.status
PLAN_STATUSES = ("ok", "no path", "invalid request")
#: the planner's heuristics (plan.heuristic; "" when no search ran)
PLAN_HEURISTICS = ("team", "euclidean", "zero")
#: the 8 team actions (docs/thesis.md §7), in the planner's order (an action's index is its bit)
PLAN_ACTIONS = ("humanoid_forward", "humanoid_backward", "humanoid_turn_right", "humanoid_turn_left",
                "karel_forward", "karel_backward", "karel_turn_right", "karel_turn_left")
#: the executor's states (docs/executor.md §6)
EXECUTOR_STATES = ("idle", "running", "replanning", "done", "failed")
#: the humanoid KF's states
HUMANOID_KF_STATES = ("tracking", "marker lost")
#: Karel's EKF's states: both inputs arriving, the lines silent (the pose follows the wheels alone), the wheels
#: silent (no pose goes out: one is published per wheel sample), Karel stalled (its wheels turn, its view stands still)
KAREL_EKF_STATES = ("running", "odometry only", "no wheels", "stalled")
#: the driver services a running deployment can swap to another backend (``tandem swap``)
SWAPPABLE = ("camera", "wheels", "ir")
#: what the launcher says it did to a running deployment (launcher.event): a swap begun (the old process is
#: being stopped), done (the new one is alive), or rolled back (the new one did not start: the old one is back)
LAUNCHER_EVENTS = ("swapping", "swapped", "rolled back")
#: the command sources, highest priority first: each publishes the robots' commands on a key of its own
#: (shared/topics.py), the actuator drivers' command mux arbitrates them (shared/mux.py)
COMMAND_SOURCES = ("teleop", "executor", "mission")

WORLD_POSE = (("x", "m"), ("y", "m"), ("theta", "rad"))
POSE_BOUND = 1.0e4    # no pose component beyond 10 km (or 10^4 rad): a larger one is a fault, refused at decode
PIXEL_BOUND = 1.0e5   # no image coordinate beyond 10^5 px (images are at most 8192 px a side)
#: the most floor lines one frame may carry (a camera sees a handful of grid lines; vision keeps the first ones)
MAX_LINES = 64
PLAN_POSE = (("x", "m"), ("y", "m"), ("theta", "deg"))
_PLAN_POSE_DOC = "x m, y m, θ degrees in (−180, 180], world frame, on the planner's lattice"


@message("pose2d")
class Pose2D(Msg):
    """A pose and its covariance: an estimate, or a baseline's (which may have none)."""
    pose: np.ndarray = f("array[3]", "the pose in the topic's frame: world (x, y, θ; θ wrapped to [−π, π)), or on "
                                     "humanoid/pose/relative the humanoid relative to Karel's camera (d m ahead of "
                                     "the lens, e m to Karel's right, ψ rad relative heading; docs/thesis.md §2)",
                         columns=WORLD_POSE, maximum=POSE_BOUND)
    cov: np.ndarray = f("array[3,3]", "covariance of pose (symmetric, rows and columns in pose's order)",
                        unit="m², m·rad, rad²",
                        special="all zeros: no covariance, a deterministic baseline (karel/pose/geometric)")


@message("karel.wheel_cmd")
class WheelCmd(Msg):
    """Karel's two wheel speed set points."""
    right_radps: float = f("float", "right wheel angular speed set point; + rolls Karel forward", unit="rad/s")
    left_radps: float = f("float", "left wheel angular speed set point; + rolls Karel forward", unit="rad/s")


@message("karel.ticks")
class Ticks(Msg):
    """Karel's cumulative wheel encoder counts."""
    right: int = f("int", "right encoder's cumulative count since the driver started; + forward", unit="ticks")
    left: int = f("int", "left encoder's cumulative count since the driver started; + forward", unit="ticks")
    ticks_per_rev: int = f("int", "the encoders' resolution: counts per wheel revolution", unit="ticks/rev",
                           minimum=1, maximum=10**7)


@message("karel.image", max_bytes=16 * 1024 * 1024)     # a raw 2560x2048 colour frame
class Image(Msg):
    """One camera frame."""
    encoding: str = f("str", "mono8 and bgr8: raw pixels; jpeg, png: a compressed image file",
                      enum=IMAGE_ENCODINGS)
    width: int = f("int", "image width", unit="px", minimum=1, maximum=8192)
    height: int = f("int", "image height", unit="px", minimum=1, maximum=8192)
    data: bytes = f("bytes", "raw: the pixels row by row from the top-left one, no padding "
                             "(width·height bytes for mono8, ·3 for bgr8: blue, green, red); else the file's bytes")


@message("karel.lines", max_bytes=1024 * 1024)
class Lines(Msg):
    """The floor lines seen in one camera frame."""
    lines: np.ndarray = f("array[*,2]", "one row per floor line seen, in Karel's frame K: the line "
                                        "x·cos α + y·sin α = ρ, with ρ ≥ 0 and α in [−π, π)",
                          columns=(("rho", "m"), ("alpha", "rad")), special="0 rows: no line seen",
                          max_rows=MAX_LINES, maximum=POSE_BOUND)
    segments: np.ndarray = f("array[*,4]", "each line's image segment (its two end points), same order as lines; "
                                           "pixels of the undistorted image",
                             columns=(("u1", "px"), ("v1", "px"), ("u2", "px"), ("v2", "px")), max_rows=MAX_LINES,
                             maximum=PIXEL_BOUND)
    covs: np.ndarray | None = f("array[*,2,2]", "the detector's covariance of each (ρ, α), same order as lines",
                                optional=True, unit="m², m·rad, rad²", max_rows=MAX_LINES,
                                special="absent, or not one per line: the EKF uses its configured line noise")


@message("humanoid.marker")
class Marker(Msg):
    """The humanoid's rhombus marker in one camera frame: found or not, its points and features."""
    found: bool = f("bool", "whether the rhombus marker was detected in this frame",
                    special="false: points and features are empty (0 rows)")
    points: np.ndarray = f("array[*,2]", "5 rows when found: the top, bottom, left and right vertices and the "
                                         "centre (the diagonals' crossing), pixels of the undistorted image",
                           columns=(("u", "px"), ("v", "px")), max_rows=5, maximum=PIXEL_BOUND)
    features: np.ndarray = f("array[*]", "4 values when found (docs/thesis.md §6): h_I the vertical diagonal's "
                                         "length, u_I the centre's u from the principal point (+ right), l1 and l2 "
                                         "the horizontal diagonal's halves left and right of the centre",
                             columns=(("h_I", "px"), ("u_I", "px"), ("l1", "px"), ("l2", "px")), max_rows=4,
                             maximum=PIXEL_BOUND)


@message("humanoid.ir_cmd")
class IrCmd(Msg):
    """One of the humanoid's five IR commands."""
    command: str = f("str", "the humanoid's gait (shared/ir_codes.py): walk forward or backward, turn left "
                            "(counter-clockwise) or right, stop; it keeps a walk or turn until the next command",
                     enum=IR_COMMANDS)


@message("sim.truth")
class Truth(Msg):
    """Simulation only: a robot's true state."""
    pose: np.ndarray = f("array[3]", "the robot's true pose, world frame (θ wrapped to [−π, π))", columns=WORLD_POSE,
                         maximum=POSE_BOUND)
    wheel_angles: np.ndarray | None = f("array[2]", "Karel only: the wheels' cumulative angles; + forward",
                                        optional=True, columns=(("right", "rad"), ("left", "rad")))
    sway_m: float | None = f("float", "humanoid only: upper body's sideways offset from the gait centre, + = its left",
                             optional=True, unit="m")
    roll_rad: float | None = f("float", "humanoid only: the marker's roll while walking", optional=True, unit="rad")


@message("plan", max_bytes=4 * 1024 * 1024)
class PlanMsg(Msg):
    """A team plan (or the reason there is none); poses as the planner's lattice has them: x m, y m, θ degrees."""
    status: str = f("str", '"ok": a path; "no path": none found; "invalid request": the start or goal breaks a '
                           "rule (reason names it)", enum=PLAN_STATUSES)
    reason: str = f("str", "why there is no path", special='"": status is ok')
    exhausted: bool = f("bool", '"no path" because the budget ran out (a path may exist: ask again)')
    cost: float | None = f("float", "sum of the step costs (docs/thesis.md §7): each step's length (a turn's: "
                                    "its wheel arc Δθ·L/2) times the robot's factor K",
                           optional=True, unit="m", special="absent: no path")
    expansions: int = f("int", "search nodes expanded")
    seconds: float = f("float", "planning time", unit="s")
    heuristic: str = f("str", "the search's heuristic", enum=(*PLAN_HEURISTICS, ""),
                       special='"": no search ran (an invalid request)')
    weight: float | None = f("float", "the search's weight w: the plan costs at most w times the least under the "
                                      "rules it was planned under (weighted A*, a re-plan's; docs/planner.md §11)",
                             optional=True, minimum=1, special="absent or 1: optimal")
    humanoid_start: np.ndarray | None = f("array[3]", "the lattice pose the plan starts from: " + _PLAN_POSE_DOC,
                                          optional=True, columns=PLAN_POSE,
                                          special="absent (all three poses): an invalid request")
    karel_start: np.ndarray | None = f("array[3]", "likewise for Karel", optional=True, columns=PLAN_POSE)
    humanoid_goal: np.ndarray | None = f("array[3]", "the goal as requested: " + _PLAN_POSE_DOC, optional=True,
                                         columns=PLAN_POSE)
    actions: list[str] = f("list[str]", "one per step: which robot moves and how (the other stands still)",
                           enum=PLAN_ACTIONS, special="[]: no path")
    humanoid_path: np.ndarray = f("array[*,3]", "the humanoid's pose after each step: " + _PLAN_POSE_DOC,
                                  columns=PLAN_POSE, special="0 rows: no path")
    karel_path: np.ndarray = f("array[*,3]", "Karel's pose after each step: " + _PLAN_POSE_DOC, columns=PLAN_POSE,
                               special="0 rows: no path")
    concurrent: np.ndarray = f("array[*]", "first steps of Karel's runs of moves that may start with the humanoid's "
                                         "run just before them, Karel's progress along its run never ahead of the "
                                         "humanoid's along its own (checked at the configurations passed)",
                               special="0 items: one robot at a time")

    @classmethod
    def from_json(cls, stamp_ns: int, plan: dict[str, Any]) -> PlanMsg:
        """From the planner's plan JSON (``PlanResult.to_json``, or ``{"status", "reason"}`` alone)."""
        steps = plan.get("steps") or []
        start, goal = plan.get("start") or {}, plan.get("goal") or {}

        def pose(p: Any) -> np.ndarray | None:
            return None if p is None else np.asarray(p, float).reshape(3)
        return cls(stamp_ns=stamp_ns, status=str(plan["status"]), reason=str(plan.get("reason") or ""),
                   exhausted=bool(plan.get("exhausted", False)),
                   cost=None if plan.get("cost") is None else float(plan["cost"]),
                   expansions=int(plan.get("expansions", 0)), seconds=float(plan.get("seconds", 0.0)),
                   heuristic=str(plan.get("heuristic", "")),
                   weight=None if plan.get("weight") is None else float(plan["weight"]),
                   humanoid_start=pose(start.get("humanoid")),
                   karel_start=pose(start.get("karel")), humanoid_goal=pose(goal.get("humanoid")),
                   actions=[str(s["action"]) for s in steps],
                   humanoid_path=np.array([s["humanoid"] for s in steps], float).reshape(-1, 3),
                   karel_path=np.array([s["karel"] for s in steps], float).reshape(-1, 3),
                   concurrent=np.array([int(i) for i in plan.get("concurrent") or ()], np.int64))

    def to_json(self) -> dict[str, Any]:
        """The plan JSON the executor loads (``start``, ``steps`` with their poses)."""
        out: dict[str, Any] = {"status": self.status, "reason": self.reason, "exhausted": self.exhausted,
                               "cost": self.cost, "expansions": self.expansions, "seconds": self.seconds,
                               "heuristic": self.heuristic, "weight": self.weight,
                               "steps": [{"action": a, "humanoid": h.tolist(), "karel": k.tolist()}
                                         for a, h, k in zip(self.actions, self.humanoid_path, self.karel_path)],
                               "concurrent": [int(i) for i in self.concurrent]}
        if self.humanoid_start is not None and self.karel_start is not None:
            out["start"] = {"humanoid": self.humanoid_start.tolist(), "karel": self.karel_start.tolist()}
        if self.humanoid_goal is not None:
            out["goal"] = {"humanoid": self.humanoid_goal.tolist()}
        return out


@message("plan.request")
class PlanRequest(Msg):
    """A request for a team plan: the humanoid's goal, and the starts (or the current estimates)."""
    scenario: str | None = f("str", "a scenario name, for the asker's records; the planner plans on the scenario it "
                                    "was started with and does not read it", optional=True)
    humanoid_start: np.ndarray | None = f("array[3]", "where the humanoid starts, world frame", optional=True,
                                          columns=WORLD_POSE,
                                          special="absent: the planner's latest estimate (humanoid/pose); "
                                                  "with none yet the reply is an invalid request")
    karel_start: np.ndarray | None = f("array[3]", "where Karel starts, world frame", optional=True,
                                       columns=WORLD_POSE, special="absent: the planner's latest estimate (karel/pose)")
    humanoid_goal: np.ndarray = f("array[3]", "where the humanoid should end, world frame (radians here, degrees "
                                              "in the plan)", columns=WORLD_POSE)


@message("status", max_bytes=256 * 1024)
class Status(Msg):
    """A component's state and its counters and values."""
    state: str = f("str", "the publisher's state; its values depend on the topic (Status topics)")
    fields: dict[str, Any] = f("map", "named counters and values; the keys depend on the topic (Status topics)",
                               others=Spec("any", "int, float (may be ±infinity), str, bool, nil, a list or a map"))


@message("launcher.swap")
class SwapRequest(Msg):
    """A request to the launcher: run one driver service on another backend (``tandem swap``)."""
    service: str = f("str", "the driver service to swap: one of " + ", ".join(SWAPPABLE)
                     + " (another name is refused with the reason)")
    backend: str = f("str", "the backend it should run: one of its config's (sim, hardware, replay); another is "
                            "refused, naming the key")
    settings: dict[str, Any] = f("map", "settings of the service's section to change with it, by dotted key "
                                        "(hardware.port, replay.recording, rate_hz)",
                                 others=Spec("any", "the value: what the service's config takes for that key"),
                                 special="{}: the section as it runs, only the backend changed")


@message("launcher.event")
class LauncherEvent(Msg):
    """A change the launcher made to the running deployment, as it made it (the recording marks it); also the
    reply to a swap that succeeded."""
    event: str = f("str", "what happened", enum=LAUNCHER_EVENTS)
    service: str = f("str", "the service it happened to")
    backend: str = f("str", "the backend asked for (swapping, swapped) or the one that failed (rolled back)")
    previous: str = f("str", "the backend it ran before (and runs again after a roll-back)")
    settings: dict[str, Any] = f("map", "the settings changed with the backend, by dotted key",
                                 others=Spec("any", "the value"))
    pid: int = f("int", "the service's process now", special="0: none (swapping: the old one is being stopped)")
    detail: str = f("str", "in words: the deploy file it runs (swapped) or why the new process failed (rolled "
                           "back)")


def _specs_of(cls: type[Msg]) -> dict[str, Spec]:
    return {fl.name: fl.metadata["spec"] for fl in dataclasses.fields(cls) if fl.name != "stamp_ns"}


#: schema -> field -> its Spec, read off the message classes.
SCHEMAS: dict[str, dict[str, Spec]] = {name: _specs_of(cls) for name, cls in MESSAGES.items()}
