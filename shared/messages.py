"""The bus's messages: one frozen dataclass per schema, the wire's field kinds beside each field.

A payload is a msgpack map (see :mod:`shared.codec`)::

    {"v": 1, "schema": "pose2d", "stamp_ns": 1765..., "frame": "world",
     "seq": 42, "body": {...}}

A message class holds the header's ``stamp_ns`` (ns since the Unix epoch, set
where the data was produced) and the body's fields. Field kinds: ``float``
(finite), ``int``, ``str``, ``bool``, ``bytes``, ``array[SHAPE]`` (float64 unless
said; ``*`` is any length; an array travels as ``{"dtype": "<f8", "shape": [3, 3],
"data": <raw bytes>}``), ``list[str]``, ``any`` (free-form map or list). An
optional field (``?`` in docs/bus.md) may be absent; it is None here.

:data:`SCHEMAS` (schema -> field -> kind), which the codec validates against
and docs/bus.md is generated from, is read off these classes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np

M = TypeVar("M", bound="Msg")


def f(kind: str, doc: str = "", optional: bool = False) -> Any:
    """A message field of wire ``kind``; an optional one defaults to None."""
    meta = {"kind": kind, "doc": doc, "optional": optional}
    return dataclasses.field(default=None, metadata=meta) if optional else dataclasses.field(metadata=meta)


@dataclass(frozen=True, kw_only=True, eq=False)
class Msg:
    """The header's stamp and, in subclasses, the body's fields."""

    SCHEMA: ClassVar[str] = ""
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


def message(schema: str):
    """Declare a message class for ``schema`` (frozen, keyword-only, registered)."""
    def wrap(cls: type[M]) -> type[M]:
        cls = dataclass(frozen=True, kw_only=True, eq=False)(cls)
        cls.SCHEMA = schema
        MESSAGES[schema] = cls
        return cls
    return wrap


@message("pose2d")
class Pose2D(Msg):
    pose: np.ndarray = f("array[3]", "x m, y m, theta rad (or d, e, psi for relative)")
    cov: np.ndarray = f("array[3,3]", "covariance, same units")


@message("karel.wheel_cmd")
class WheelCmd(Msg):
    right_radps: float = f("float", "right wheel angular speed set point")
    left_radps: float = f("float", "left wheel angular speed set point")


@message("karel.ticks")
class Ticks(Msg):
    right: int = f("int", "cumulative encoder counts")
    left: int = f("int")
    ticks_per_rev: int = f("int")


@message("karel.image")
class Image(Msg):
    encoding: str = f("str", '"mono8" | "bgr8" (raw) | "jpeg" | "png"')
    width: int = f("int")
    height: int = f("int")
    data: bytes = f("bytes")


@message("karel.lines")
class Lines(Msg):
    lines: np.ndarray = f("array[*,2]", "rows (rho m, alpha rad) in Karel's frame")
    segments: np.ndarray = f("array[*,4]", "image segments u1 v1 u2 v2 px, same order")
    covs: np.ndarray | None = f("array[*,2,2]", "the detector's covariance of each (rho, alpha), m^2 and rad^2",
                                optional=True)


@message("humanoid.marker")
class Marker(Msg):
    found: bool = f("bool")
    points: np.ndarray = f("array[*,2]", "5 rows: top, bottom, left, right, centre (px); empty if not found")
    features: np.ndarray = f("array[*]", "h_I, u_I, l1, l2 (px); empty if not found")


@message("humanoid.ir_cmd")
class IrCmd(Msg):
    command: str = f("str", "forward | backward | turn_left | turn_right | stop")


@message("sim.truth")
class Truth(Msg):
    pose: np.ndarray = f("array[3]")
    wheel_angles: np.ndarray | None = f("array[2]", "right, left cumulative rad (Karel only)", optional=True)
    sway_m: float | None = f("float", "humanoid only: upper body's sideways offset from the gait centre, + = its left",
                             optional=True)
    roll_rad: float | None = f("float", "humanoid only: the marker's roll", optional=True)


@message("plan")
class PlanMsg(Msg):
    """A team plan (or the reason there is none); poses as the planner's lattice has them: x m, y m, θ degrees."""
    status: str = f("str", '"ok" | "no path" | "invalid request"')
    reason: str = f("str", 'why there is no path ("" when ok)')
    exhausted: bool = f("bool", '"no path" because the budget ran out (a path may exist: ask again)')
    cost: float | None = f("float", "sum of the step costs; absent without a path", optional=True)
    expansions: int = f("int", "search nodes expanded")
    seconds: float = f("float", "planning time")
    heuristic: str = f("str", '"team" | "euclidean"')
    humanoid_start: np.ndarray | None = f("array[3]", "the lattice pose the plan starts from (x m, y m, θ deg)",
                                          optional=True)
    karel_start: np.ndarray | None = f("array[3]", "likewise for Karel", optional=True)
    humanoid_goal: np.ndarray | None = f("array[3]", "as requested (x m, y m, θ deg)", optional=True)
    actions: list[str] = f("list[str]", 'one per step: "humanoid_forward", ..., "karel_turn_left"')
    humanoid_path: np.ndarray = f("array[*,3]", "the humanoid's pose after each step (x m, y m, θ deg)")
    karel_path: np.ndarray = f("array[*,3]", "Karel's pose after each step (x m, y m, θ deg)")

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
                   heuristic=str(plan.get("heuristic", "")), humanoid_start=pose(start.get("humanoid")),
                   karel_start=pose(start.get("karel")), humanoid_goal=pose(goal.get("humanoid")),
                   actions=[str(s["action"]) for s in steps],
                   humanoid_path=np.array([s["humanoid"] for s in steps], float).reshape(-1, 3),
                   karel_path=np.array([s["karel"] for s in steps], float).reshape(-1, 3))

    def to_json(self) -> dict[str, Any]:
        """The plan JSON the executor loads (``start``, ``steps`` with their poses)."""
        out: dict[str, Any] = {"status": self.status, "reason": self.reason, "exhausted": self.exhausted,
                               "cost": self.cost, "expansions": self.expansions, "seconds": self.seconds,
                               "heuristic": self.heuristic,
                               "steps": [{"action": a, "humanoid": h.tolist(), "karel": k.tolist()}
                                         for a, h, k in zip(self.actions, self.humanoid_path, self.karel_path)]}
        if self.humanoid_start is not None and self.karel_start is not None:
            out["start"] = {"humanoid": self.humanoid_start.tolist(), "karel": self.karel_start.tolist()}
        if self.humanoid_goal is not None:
            out["goal"] = {"humanoid": self.humanoid_goal.tolist()}
        return out


@message("plan.request")
class PlanRequest(Msg):
    scenario: str | None = f("str", optional=True)
    humanoid_start: np.ndarray | None = f("array[3]", "x m, y m, theta rad; absent: the current estimate",
                                          optional=True)
    karel_start: np.ndarray | None = f("array[3]", "x m, y m, theta rad; absent: the current estimate", optional=True)
    humanoid_goal: np.ndarray = f("array[3]", "x m, y m, theta rad")


@message("status")
class Status(Msg):
    state: str = f("str")
    fields: Any = f("any", "counters and values")


def _schema_of(cls: type[Msg]) -> dict[str, str]:
    return {fl.name + ("?" if fl.metadata["optional"] else ""): fl.metadata["kind"]
            for fl in dataclasses.fields(cls) if fl.name != "stamp_ns"}


#: schema -> field (``?``: optional) -> kind, read off the message classes.
SCHEMAS: dict[str, dict[str, str]] = {name: _schema_of(cls) for name, cls in MESSAGES.items()}
