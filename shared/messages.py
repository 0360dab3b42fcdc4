"""Message schemas: the body fields every bus payload may carry.

A payload is a msgpack map (see :mod:`shared.codec`)::

    {"v": 1, "schema": "pose2d", "stamp_ns": 1765..., "frame": "world",
     "seq": 42, "body": {...}}

Field kinds: ``float`` (finite), ``int``, ``str``, ``bool``, ``bytes``,
``array[SHAPE]`` (float64 unless said; ``*`` is any length; an array travels
as ``{"dtype": "<f8", "shape": [3, 3], "data": <raw bytes>}``), ``any``
(free-form map or list). A field ending in ``?`` may be absent.
"""

from __future__ import annotations

SCHEMAS: dict[str, dict[str, str]] = {
    "pose2d": {
        "pose": "array[3]",          # x m, y m, theta rad (or d, e, psi for relative)
        "cov": "array[3,3]",         # covariance, same units
    },
    "karel.wheel_cmd": {
        "right_radps": "float",      # right wheel angular speed set point
        "left_radps": "float",
    },
    "karel.ticks": {
        "right": "int",              # cumulative encoder counts
        "left": "int",
        "ticks_per_rev": "int",
    },
    "karel.image": {
        "encoding": "str",           # "mono8" | "bgr8" (raw) | "jpeg" | "png"
        "width": "int",
        "height": "int",
        "data": "bytes",
    },
    "karel.lines": {
        "lines": "array[*,2]",       # rows (rho m, alpha rad) in Karel's frame
        "segments": "array[*,4]",    # image segments u1 v1 u2 v2 px, same order
        "covs?": "array[*,2,2]",     # the detector's covariance of each (rho, alpha), m^2 and rad^2
    },
    "humanoid.marker": {
        "found": "bool",
        "points": "array[*,2]",      # 5 rows: top, bottom, left, right, centre (px); empty if not found
        "features": "array[*]",      # h_I, u_I, l1, l2 (px); empty if not found
    },
    "humanoid.ir_cmd": {
        "command": "str",            # forward | backward | turn_left | turn_right | stop
    },
    "sim.truth": {
        "pose": "array[3]",
        "wheel_angles?": "array[2]",  # right, left cumulative rad (Karel only)
        "sway_m?": "float",           # humanoid only: upper body's sideways offset from the gait centre, + = its left
        "roll_rad?": "float",         # humanoid only: the marker's roll
    },
    "plan": {
        "plan": "any",               # the planner's JSON plan (status, cost, steps...)
    },
    "plan.request": {
        "scenario?": "str",
        "humanoid_start?": "array[3]",
        "karel_start?": "array[3]",
        "humanoid_goal": "array[3]",
    },
    "status": {
        "state": "str",
        "fields": "any",             # counters and values
    },
}
