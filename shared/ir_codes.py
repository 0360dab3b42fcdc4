"""The Robosapien (V1) IR code table and the commanded-velocity model.

This module is THE one place that spells the humanoid's IR codes (docs/thesis.md
§8) and maps each command to the velocities the humanoid's motion model uses
(docs/thesis.md §6). Everything else (the commander, the simulator, the executor,
the humanoid filter) uses the :class:`IrCommand` names, never raw codes.

Codes (8 bits, published by hobbyists, "movement, no shift" page of the
remote)::

    forward     0x86  walk forward
    backward    0x87  walk backward
    turn_right  0x80  turn right (clockwise seen from above)
    turn_left   0x88  turn left (counter-clockwise)
    stop        0x8E  stop

Robosapien keeps doing a walk or a turn until it receives another code, so a
code is sent once per change, and again only as a refresh (``refresh_ms``:
IR is never acknowledged, and a lost code must not stand for good; see
``commander.py``).

Commanded velocities [reconstructed, docs/thesis.md §6]: a unicycle with forward
speed ``v`` (m/s, along the humanoid's heading) and yaw rate ``w`` (rad/s,
counter-clockwise positive, world frame of docs/thesis.md §2)::

    forward     v = +v_walk   w = 0
    backward    v = -v_walk   w = 0
    turn_left   v = 0         w = +w_turn
    turn_right  v = 0         w = -w_turn
    stop        v = 0         w = 0
"""

from __future__ import annotations

from enum import StrEnum


class UnknownCommandError(ValueError):
    """A command name (or IR code) that is not in the table; callers count and drop it."""


class IrCommand(StrEnum):
    """The five humanoid commands; the value is the name used on the bus and in config."""

    FORWARD = "forward"
    BACKWARD = "backward"
    TURN_RIGHT = "turn_right"
    TURN_LEFT = "turn_left"
    STOP = "stop"


#: Command -> 8-bit Robosapien V1 IR code.
CODES: dict[IrCommand, int] = {
    IrCommand.FORWARD: 0x86,
    IrCommand.BACKWARD: 0x87,
    IrCommand.TURN_RIGHT: 0x80,
    IrCommand.TURN_LEFT: 0x88,
    IrCommand.STOP: 0x8E,
}

_BY_CODE: dict[int, IrCommand] = {code: cmd for cmd, code in CODES.items()}

#: Command -> (sign of v, sign of w) in units of (v_walk, w_turn).
_VELOCITY_SIGNS: dict[IrCommand, tuple[int, int]] = {
    IrCommand.FORWARD: (1, 0),
    IrCommand.BACKWARD: (-1, 0),
    IrCommand.TURN_LEFT: (0, 1),
    IrCommand.TURN_RIGHT: (0, -1),
    IrCommand.STOP: (0, 0),
}

NAMES: tuple[str, ...] = tuple(c.value for c in IrCommand)


def parse_command(name: str | IrCommand) -> IrCommand:
    """The :class:`IrCommand` for ``name``; :class:`UnknownCommandError` otherwise.

    Names are exact (lower case, as in :data:`NAMES`); an ``IrCommand`` passes through.
    """
    if isinstance(name, IrCommand):
        return name
    try:
        return IrCommand(name)
    except ValueError:
        raise UnknownCommandError(
            f"unknown humanoid command {name!r} (known: {', '.join(NAMES)})"
        ) from None


def code_for(name: str | IrCommand) -> int:
    """The 8-bit IR code of a command name."""
    return CODES[parse_command(name)]


def command_for_code(code: int) -> IrCommand:
    """The command an IR code stands for; :class:`UnknownCommandError` for other codes."""
    try:
        return _BY_CODE[code]
    except (KeyError, TypeError):
        raise UnknownCommandError(f"IR code {code!r} is not one of the humanoid's commands") from None


def command_velocity(name: str | IrCommand, v_walk: float, w_turn: float) -> tuple[float, float]:
    """Commanded ``(v m/s, w rad/s)`` of a command, docs/thesis.md §6.

    ``v_walk`` (m/s) and ``w_turn`` (rad/s) are the gait's magnitudes, e.g.
    ``HumanoidModel.walk_speed_mps`` and ``HumanoidModel.turn_rate_radps``.
    ``w`` is counter-clockwise positive, so ``turn_left`` gives ``+w_turn``.
    """
    sv, sw = _VELOCITY_SIGNS[parse_command(name)]
    return (sv * float(v_walk), sw * float(w_turn))
