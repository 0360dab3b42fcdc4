"""``tandem teleop``: drive Karel and the humanoid from the keyboard, over every other command source.

It publishes on the teleop source's keys, ``karel/wheels/cmd/teleop`` and ``humanoid/ir/cmd/teleop``, the
messages the executor publishes on its own (``karel.wheel_cmd``, ``humanoid.ir_cmd``). The drivers'
command mux (shared/mux.py, docs/drivers.md) obeys teleop before the executor and the mission while its
newest command is fresh (450 ms by default), so:

* a robot teleop drives is *engaged*: its command, a motion or a stop that holds it, goes out again at
  ``--rate`` (10 a second) for as long as it stays engaged. A terminal reports no key release, so a
  motion is latched: a key changes it (speed steps for Karel, a gait for the humanoid) and the change
  goes out at once;
* a robot teleop has not touched, or has released (``r``), hears nothing from it: its driver goes back
  to the executor or the mission 450 ms after teleop's last command, or stops;
* ``q`` (or Ctrl-C) quits, and ``r`` releases, each sending a stop for every engaged robot first.

Keys (:data:`HELP`): arrows or WASD step Karel's speed (``SPEED_STEP_MPS``) and turn rate
(``TURN_STEP_RADPS``), ``x`` stops Karel; ``i`` ``,`` ``j`` ``l`` walk the humanoid forward, backward,
turn left, right, ``k`` stops it; space stops both (and holds them), ``r`` releases both, ``h`` shows
the keys.

The status line says what goes out and whether each driver's mux chose teleop (``active_source`` in
``service/wheels/status`` and ``service/ir/status``, which come every second).

The pieces: :class:`Teleop` is the key handling (keys in, commands out: no terminal, no bus, no clock),
:func:`decode_keys` the terminal's bytes into key names, :func:`main` the loop (the terminal in cbreak
mode, a ``select`` with the rate's timeout, the bus as a live tool connects to it, identity ``teleop`` in
a secured deployment). This module is the command line's own output, so it prints.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import signal
import sys
import termios
import time
import tty
from dataclasses import dataclass

from shared import topics
from shared.bus import Bus
from shared.errors import UsageError
from shared.ir_codes import IrCommand
from shared.messages import IrCmd, WheelCmd
from shared.models import KarelModel
from shared.runtime import Deployment
from tandem.introspect import connected

SPEED_STEP_MPS = 0.05
TURN_STEP_RADPS = 0.25
MAX_SPEED_STEPS = 6          # 0.3 m/s
MAX_TURN_STEPS = 6           # 1.5 rad/s
STATUS_STALE_S = 3.0         # a driver's status older than this: it is not running (they come every second)

#: key -> (speed steps, turn steps) added (a turn step is counter-clockwise, to the left)
KAREL_KEYS = {"w": (1, 0), "up": (1, 0), "s": (-1, 0), "down": (-1, 0),
              "a": (0, 1), "left": (0, 1), "d": (0, -1), "right": (0, -1)}
HUMANOID_KEYS = {"i": IrCommand.FORWARD, ",": IrCommand.BACKWARD, "j": IrCommand.TURN_LEFT,
                 "l": IrCommand.TURN_RIGHT, "k": IrCommand.STOP}
ARROWS = {b"A": "up", b"B": "down", b"C": "right", b"D": "left"}
QUIT_KEYS = ("q", "\x03", "\x04")    # q, and Ctrl-C / Ctrl-D should the terminal pass them on

HELP = """keys: Karel  w/up faster  s/down slower (then back)  a/left more left  d/right more right  x stop
      humanoid  i forward  , backward  j turn left  l turn right  k stop
      space stop both (teleop keeps them stopped)  r release both (stops, then the executor or mission again)
      h these keys  q quit (stops first)"""


@dataclass(frozen=True)
class Out:
    """Commands to publish now: Karel's (right, left) wheel speeds in rad/s, the humanoid's IR command."""
    wheels: tuple[float, float] | None = None
    ir: IrCommand | None = None


class Teleop:
    """The key handling: :meth:`press` a key, :meth:`held` at the rate; each says what to publish."""

    def __init__(self, karel: KarelModel):
        self.model = karel
        self.speed_steps = self.turn_steps = 0
        self.karel = False                           # engaged: teleop drives Karel (a motion or a held stop)
        self.humanoid: IrCommand | None = None       # the humanoid's command while engaged
        self.done = False
        self.note = "h: the keys"

    @property
    def speed_mps(self) -> float:
        return self.speed_steps * SPEED_STEP_MPS

    @property
    def turn_radps(self) -> float:
        return self.turn_steps * TURN_STEP_RADPS

    def wheels(self) -> tuple[float, float]:
        """Karel's (right, left) wheel speeds for the current speed and turn rate (rad/s)."""
        return self.model.wheel_speeds(self.speed_mps, self.turn_radps)

    def press(self, key: str) -> Out:
        """One key: the new state, and the commands that go out at once."""
        if key in KAREL_KEYS:
            dv, dw = KAREL_KEYS[key]
            self.speed_steps = max(-MAX_SPEED_STEPS, min(MAX_SPEED_STEPS, self.speed_steps + dv))
            self.turn_steps = max(-MAX_TURN_STEPS, min(MAX_TURN_STEPS, self.turn_steps + dw))
            self.karel, self.note = True, ""
            return Out(wheels=self.wheels())
        if key in HUMANOID_KEYS:
            self.humanoid, self.note = HUMANOID_KEYS[key], ""
            return Out(ir=self.humanoid)
        if key == "x":
            self.speed_steps = self.turn_steps = 0
            self.karel, self.note = True, ""
            return Out(wheels=self.wheels())
        if key == " ":
            self.speed_steps = self.turn_steps = 0
            self.karel, self.humanoid, self.note = True, IrCommand.STOP, ""
            return Out(wheels=self.wheels(), ir=self.humanoid)
        if key == "r":
            self.note = "released: the executor or mission drives again"
            return self.stops()
        if key in QUIT_KEYS:
            self.done = True
            return self.stops()
        if key in ("h", "?"):
            self.note = "help"
            return Out()
        self.note = f"unknown key {key!r} (h: the keys)"
        return Out()

    def held(self) -> Out:
        """What goes out again at the rate: each engaged robot's command."""
        return Out(wheels=self.wheels() if self.karel else None, ir=self.humanoid)

    def stops(self) -> Out:
        """A stop for each engaged robot, which is then released."""
        out = Out(wheels=(0.0, 0.0) if self.karel else None, ir=IrCommand.STOP if self.humanoid else None)
        self.speed_steps = self.turn_steps = 0
        self.karel, self.humanoid = False, None
        return out

    def describe(self) -> str:
        karel = (f"Karel {self.speed_mps:+.2f} m/s {self.turn_radps:+.2f} rad/s" if self.karel else "Karel released")
        humanoid = f"humanoid {self.humanoid}" if self.humanoid else "humanoid released"
        return f"{karel}, {humanoid}"


def decode_keys(data: bytes) -> list[str]:
    """A terminal's bytes as key names: ``up``, ``down``, ``left``, ``right`` for the arrows (``ESC [ A``,
    ``ESC O A``, with or without modifiers), ``esc`` for any other escape sequence, else one character each."""
    keys: list[str] = []
    i = 0
    while i < len(data):
        if data[i] == 0x1B and data[i + 1:i + 2] in (b"[", b"O"):
            j = i + 2
            while j < len(data) and data[j] in b"0123456789;":
                j += 1
            keys.append(ARROWS.get(data[j:j + 1], "esc"))
            i = j + 1
            continue
        keys.append("esc" if data[i] == 0x1B else chr(data[i]))
        i += 1
    return keys


def mux_choice(fields: dict | None, age_s: float) -> str:
    """What a driver's status says of its command mux: the source it obeys, from teleop's view."""
    if fields is None or age_s > STATUS_STALE_S:
        return "not running"
    if (fields.get("unconfigured_sources") or {}).get("teleop"):
        return "ignores teleop (not in its sources)"
    return f"obeys {fields.get('active_source') or 'nobody (stopped)'}"


class Link:
    """Teleop's side of the bus: the two command publishers and the drivers' statuses."""

    def __init__(self, bus: Bus):
        keys = bus.keys
        self.wheels = bus.publisher(keys.of(topics.WHEEL_CMD_TELEOP), WheelCmd.SCHEMA, topics.WHEEL_CMD_TELEOP.frame)
        self.ir = bus.publisher(keys.of(topics.IR_CMD_TELEOP), IrCmd.SCHEMA, topics.IR_CMD_TELEOP.frame)
        self.statuses = {name: bus.subscribe(keys.status_of(name), "status", latest=True) for name in ("wheels", "ir")}
        self.latest: dict[str, tuple[dict, float]] = {}

    def send(self, out: Out) -> None:
        now = time.time_ns()
        if out.wheels is not None:
            right, left = out.wheels
            self.wheels.put(WheelCmd(stamp_ns=now, right_radps=right, left_radps=left).body(), now)
        if out.ir is not None:
            self.ir.put(IrCmd(stamp_ns=now, command=str(out.ir)).body(), now)

    def muxes(self) -> str:
        """Each driver's mux as its latest status says (:func:`mux_choice`)."""
        now = time.monotonic()
        parts = []
        for name, inbox in self.statuses.items():
            msg = inbox.latest()
            if msg is not None and isinstance(msg.body.get("fields"), dict):
                self.latest[name] = (msg.body["fields"], now)
            fields, at = self.latest.get(name, (None, now))
            parts.append(f"{name} {mux_choice(fields, now - at)}")
        return ", ".join(parts)


def columns() -> int:
    """The terminal's width now (it may have been resized; a COLUMNS variable may be stale), 80 if unknown."""
    try:
        return os.get_terminal_size(sys.stdout.fileno()).columns or 80
    except (OSError, ValueError):
        return 80


def read_keys(fd: int) -> list[str]:
    """The keys typed since the last read; ``q`` when the terminal is gone (end of input, hung up)."""
    try:
        data = os.read(fd, 64)
    except OSError:
        data = b""
    return decode_keys(data) if data else ["q"]


def drive(fd: int, teleop: Teleop, link: Link, period_s: float) -> None:
    """Keys as they come, each engaged robot's command every ``period_s``, the status line, until quit."""
    due = time.monotonic()
    while not teleop.done:
        if select.select([fd], [], [], max(0.0, due - time.monotonic()))[0]:
            for key in read_keys(fd):
                link.send(teleop.press(key))
                if teleop.note == "help":
                    print("\n" + HELP, flush=True)
                if teleop.done:
                    break
        if time.monotonic() >= due:
            link.send(teleop.held())
            due = time.monotonic() + period_s
        line = f"{teleop.describe()} | {link.muxes()} | {teleop.note}"
        sys.stdout.write("\r" + line[:columns() - 1] + "\x1b[K")
        sys.stdout.flush()


def interrupt(*_: object) -> None:
    raise KeyboardInterrupt


def main(args: argparse.Namespace) -> int:
    """Connect, then drive until ``q``; the stops go out however it ends (Ctrl-C, SIGTERM, the terminal
    closed)."""
    dep = Deployment.load(args.deploy)
    fd = sys.stdin.fileno()
    if not os.isatty(fd):
        raise UsageError("tandem teleop reads the keyboard: run it in a terminal (its standard input is not one)")
    teleop = Teleop(dep.model.karel)
    with connected(args, dep, identity="teleop") as bus:
        link = Link(bus)
        saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)                  # keys one at a time, no echo; Ctrl-C still interrupts
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, interrupt)
        try:
            print(HELP, flush=True)
            drive(fd, teleop, link, 1.0 / args.rate)
        except (KeyboardInterrupt, OSError):           # Ctrl-C, a signal, a terminal gone
            pass
        finally:
            link.send(teleop.stops())
            with contextlib.suppress(termios.error, OSError):
                termios.tcsetattr(fd, termios.TCSADRAIN, saved)
                print("\nteleop: stops sent, done", flush=True)
    return 0
