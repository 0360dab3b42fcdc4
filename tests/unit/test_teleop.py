"""``tandem teleop``'s key handling, without a terminal or a bus: keys in, the commands to publish out."""

from __future__ import annotations

import subprocess
import sys

import pytest

from shared.ir_codes import IrCommand
from shared.models import KarelModel
from tandem.teleop import Out, Teleop, decode_keys, mux_choice
from tests.integration.harness import ROOT

KAREL = KarelModel()          # wheels of 5 cm, 30 cm apart


def test_terminal_bytes_become_keys_arrows_included():
    assert decode_keys(b"w\x1b[A\x1b[Bx") == ["w", "up", "down", "x"]
    assert decode_keys(b"\x1bOC\x1bOD") == ["right", "left"]             # the application cursor mode
    assert decode_keys(b"\x1b[1;5A ") == ["up", " "]                     # with a modifier
    assert decode_keys(b"\x1b[15~q") == ["esc", "q"]                     # F5: one unknown key, then q
    assert decode_keys(b"\x1b") == ["esc"]


def test_karel_speed_and_turn_go_in_steps_and_are_held_until_changed():
    t = Teleop(KAREL)
    assert t.held() == Out()                                              # nothing engaged: nothing goes out
    assert t.press("w") == Out(wheels=(1.0, 1.0))                        # 0.05 m/s on 5 cm wheels
    assert t.press("up") == Out(wheels=(2.0, 2.0))
    right, left = t.press("a").wheels                                    # +0.25 rad/s: the right wheel faster
    assert (right, left) == pytest.approx(((0.1 + 0.0375) / 0.05, (0.1 - 0.0375) / 0.05))
    assert t.held() == Out(wheels=(right, left)) and t.held().ir is None  # repeated as it is
    assert t.press("x") == Out(wheels=(0.0, 0.0)) and t.held() == Out(wheels=(0.0, 0.0))   # a stop that holds
    for _ in range(20):
        t.press("s")
    assert t.speed_mps == pytest.approx(-0.3)                            # the limit, backwards


def test_the_humanoid_gaits_and_space_stops_both():
    t = Teleop(KAREL)
    assert t.press("i") == Out(ir=IrCommand.FORWARD) and t.held() == Out(ir=IrCommand.FORWARD)
    assert t.press("j").ir == IrCommand.TURN_LEFT and t.press("l").ir == IrCommand.TURN_RIGHT
    assert t.press(",").ir == IrCommand.BACKWARD
    t.press("d")
    assert t.press(" ") == Out(wheels=(0.0, 0.0), ir=IrCommand.STOP)
    assert t.held() == Out(wheels=(0.0, 0.0), ir=IrCommand.STOP)        # both held stopped


def test_release_and_quit_stop_only_what_teleop_drives_and_then_send_nothing():
    t = Teleop(KAREL)
    t.press("i")
    assert t.press("r") == Out(ir=IrCommand.STOP)                        # Karel was never driven: left alone
    assert t.held() == Out() and not t.done
    t.press("w")
    assert t.press("q") == Out(wheels=(0.0, 0.0)) and t.done
    assert t.held() == Out()


def test_an_unknown_key_is_said_and_changes_nothing():
    t = Teleop(KAREL)
    t.press("w")
    assert t.press("z") == Out() and t.note == "unknown key 'z' (h: the keys)"
    assert t.held() == Out(wheels=(1.0, 1.0)) and not t.done


def test_the_status_line_says_which_source_each_driver_obeys():
    assert mux_choice({"active_source": "teleop", "unconfigured_sources": {}}, 0.5) == "obeys teleop"
    assert mux_choice({"active_source": None}, 0.5) == "obeys nobody (stopped)"
    assert mux_choice({"active_source": "executor", "unconfigured_sources": {"teleop": 12}}, 0.5) == \
        "ignores teleop (not in its sources)"
    assert mux_choice({"active_source": "teleop"}, 4.0) == "not running"     # its last status is old
    assert mux_choice(None, 0.0) == "not running"


def test_teleop_without_a_terminal_says_so_in_one_line_and_connects_to_nothing():
    out = subprocess.run([sys.executable, "-m", "tandem", "teleop"], stdin=subprocess.DEVNULL, cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.splitlines() == ["tandem: tandem teleop reads the keyboard: run it in a terminal (its "
                                       "standard input is not one)"]
