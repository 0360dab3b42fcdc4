"""Contract of the IR hardware backend: code table, transmitter wire protocol, commander.

A fake IR transmitter (tests/contract/conftest.py: a thread on a pty) checks
the exact bytes the host writes and the time between codes. The tests taking
``device_kind`` run against the fake and against the firmware
(firmware/ir_transmitter under CPython): the firmware is the device.
"""

from __future__ import annotations

import socket
import time

import pytest

from services.ir.commander import IrCommander
from services.ir.config import IrConfig
from services.ir.protocol import IrDeviceError, IrHandshakeError, IrTransmitter, format_ir
from shared.config import from_dict
from shared.errors import ConfigError
from shared.ir_codes import (
    CODES,
    NAMES,
    IrCommand,
    UnknownCommandError,
    code_for,
    command_for_code,
    command_velocity,
    parse_command,
)

FW = b"fake-ir 1.0"
FIRMWARE_FW = "ir-tx 1.0"


def fake_ir(answer_ping: bool = True, answer_ir: str = "ok"):
    """Handler of a fake transmitter: ``answer_ir`` is "ok", "err" or "silent"."""
    def handle(dev, line: bytes) -> None:
        if line == b"PING\n" and answer_ping:
            dev.write(b"PONG " + FW + b"\n")
        elif line.startswith(b"IR ") and answer_ir != "silent":
            if answer_ir == "err":
                dev.write(b"ERR code\n")
            else:
                dev.write(b"BOOT noise\n")  # an unsolicited line the host must skip
                dev.write(b"OK " + line[3:5] + b"\n")
    return handle


def ir_device(factory, kind: str, **fake):
    """A transmitter on a pty or TCP (``factory``): the fake (``fake_ir(**fake)``) or the firmware."""
    return factory(fake_ir(**fake)) if kind == "fake" else factory(firmware="ir")


def ir_lines(dev) -> list[bytes]:
    return [line for line in dev.lines() if line.startswith(b"IR ")]


def ir_times(dev) -> list[float]:
    return [t for t, line in dev.received if line.startswith(b"IR ")]


# -- the code table ----------------------------------------------------------------


def test_code_table_is_the_robosapien_v1_table():
    assert {c.value: code for c, code in CODES.items()} == {
        "forward": 0x86, "backward": 0x87, "turn_right": 0x80, "turn_left": 0x88, "stop": 0x8E}
    assert NAMES == ("forward", "backward", "turn_right", "turn_left", "stop")
    assert code_for("turn_left") == 0x88 and command_for_code(0x8E) is IrCommand.STOP
    assert parse_command(IrCommand.FORWARD) is IrCommand.FORWARD
    assert format_ir(0x86) == b"IR 86\n" and format_ir(0x0A) == b"IR 0A\n"
    with pytest.raises(ValueError):
        format_ir(256)


def test_commanded_velocities_follow_thesis_section_6():
    v, w = 0.08, 0.5
    assert command_velocity("forward", v, w) == (0.08, 0.0)
    assert command_velocity("backward", v, w) == (-0.08, 0.0)
    assert command_velocity("turn_left", v, w) == (0.0, 0.5)     # CCW positive
    assert command_velocity("turn_right", v, w) == (0.0, -0.5)
    assert command_velocity(IrCommand.STOP, v, w) == (0.0, 0.0)


@pytest.mark.parametrize("bad", ["jump", "Forward", "", "0x86", None, 0x86])
def test_unknown_command_names_raise_a_value_error(bad):
    with pytest.raises(ValueError, match="unknown humanoid command"):
        parse_command(bad)
    with pytest.raises(UnknownCommandError):
        command_for_code(0x81)


# -- the transmitter on the wire ---------------------------------------------------------


def test_handshake_then_exact_code_bytes(pty_device, device_kind):
    dev = ir_device(pty_device, device_kind)
    fw = FW.decode() if device_kind == "fake" else FIRMWARE_FW
    with IrTransmitter(dev.port, min_gap_s=0.0, ack_timeout_s=0.5) as tx:
        assert tx.firmware == fw
        assert tx.send(0x86) and tx.send(0x8E)
        assert dev.lines() == [b"PING\n", b"IR 86\n", b"IR 8E\n"]
        assert tx.stats.sent == 2 and tx.stats.errors == 0
        # skipped, not fatal: the fake's BOOT line before each OK; the firmware's BOOT banner, unless it came
        # before the port was opened (then the open flushed it, as with a board that does not reset on open)
        assert tx.stats.unexpected == 2 if device_kind == "fake" else tx.stats.unexpected <= 1
        assert tx.ping(0.5) == fw


def test_transmitter_itself_honours_the_minimum_gap(pty_device, device_kind):
    dev = ir_device(pty_device, device_kind)
    with IrTransmitter(dev.port, min_gap_s=0.1, ack_timeout_s=0.5) as tx:
        for code in (0x86, 0x88, 0x8E):
            assert tx.send(code)
        dev.wait_lines(4)
    t = ir_times(dev)
    assert ir_lines(dev) == [b"IR 86\n", b"IR 88\n", b"IR 8E\n"]
    assert min(b - a for a, b in zip(t, t[1:], strict=False)) >= 0.1 - 0.01


def test_device_not_answering_is_retried_once_then_counted(pty_device):
    dev = pty_device(fake_ir(answer_ir="silent"))
    with IrTransmitter(dev.port, min_gap_s=0.0, ack_timeout_s=0.05) as tx:
        t0 = time.monotonic()
        assert tx.send(0x86) is False          # no exception
        assert time.monotonic() - t0 < 0.5
        dev.wait_lines(3)
        assert ir_lines(dev) == [b"IR 86\n", b"IR 86\n"]  # one retry
        assert (tx.stats.errors, tx.stats.retries, tx.stats.timeouts, tx.stats.sent) == (1, 1, 2, 0)
        commander = IrCommander(tx, min_gap_s=0.0, stale_s=10.0)
        commander.command("forward")
        assert commander.tick() is None
        assert commander.stats.errors == 1 and commander.last_sent is None


def test_device_refusing_a_code_is_counted_without_retry(pty_device, device_kind):
    dev = ir_device(pty_device, device_kind, answer_ir="err")   # the firmware refuses codes below 0x80
    with IrTransmitter(dev.port, min_gap_s=0.0, ack_timeout_s=0.3) as tx:
        assert tx.send(0x06) is False
        assert ir_lines(dev) == [b"IR 06\n"]
        assert tx.stats.device_errors == 1 and tx.stats.errors == 1 and tx.stats.retries == 0


def test_silent_device_fails_the_handshake_clearly(pty_device):
    dev = pty_device(fake_ir(answer_ping=False))
    t0 = time.monotonic()
    with pytest.raises(IrHandshakeError, match="PONG") as err:
        IrTransmitter(dev.port, handshake_timeout_s=0.2, ping_interval_s=0.05)
    assert err.value.port == dev.port and dev.port in str(err.value)
    assert time.monotonic() - t0 < 1.0
    assert dev.lines()[:2] == [b"PING\n", b"PING\n"]


def test_missing_device_raises_a_clear_error_naming_the_port():
    port = "/dev/tandem-no-such-ir-transmitter"
    with pytest.raises(IrDeviceError, match="tandem-no-such-ir-transmitter") as err:
        IrTransmitter(port)
    assert err.value.port == port
    with socket.socket() as s:  # a loopback port with nobody listening
        s.bind(("127.0.0.1", 0))
        url = f"socket://127.0.0.1:{s.getsockname()[1]}"
    with pytest.raises(IrDeviceError, match="cannot open"):
        IrTransmitter(url)


def test_transmitter_reopens_a_lost_port(tcp_device, device_kind):
    dev = ir_device(tcp_device, device_kind)   # socket://127.0.0.1:PORT
    with IrTransmitter(dev.port, min_gap_s=0.0, ack_timeout_s=0.1, reconnect_s=0.05) as tx:
        assert tx.send(0x86)
        dev.drop()                # the cable is pulled and plugged back in
        deadline = time.monotonic() + 3.0
        while not tx.send(0x8E) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert dev.connections == 2 and tx.stats.io_errors >= 1
        assert ir_lines(dev)[0] == b"IR 86\n" and ir_lines(dev)[-1] == b"IR 8E\n"


# -- the commander on the wire (real clock) -------------------------------------------------


def run_script(commander: IrCommander, script: list[tuple[float, str]], duration_s: float) -> None:
    """Issue ``(t, name)`` commands at their times while ticking every 2 ms."""
    t0 = time.monotonic()
    todo = list(script)
    while (t := time.monotonic() - t0) < duration_s:
        while todo and todo[0][0] <= t:
            commander.command(todo.pop(0)[1])
        commander.tick()
        time.sleep(0.002)


def test_commander_sends_on_change_in_order_with_the_gap(pty_device, device_kind):
    dev = ir_device(pty_device, device_kind)
    gap = 0.15
    with IrTransmitter(dev.port, min_gap_s=0.0, ack_timeout_s=0.5) as tx:  # the commander gates
        commander = IrCommander(tx, min_gap_s=gap, stale_s=1.0)
        run_script(commander, [
            (0.0, "forward"),      # sent at once (replaces the start-up stop before any tick)
            (0.01, "turn_left"),   # superseded inside the gap ...
            (0.03, "backward"),    # ... by this one, sent when the gap has passed
            (0.35, "turn_right"),
            (0.37, "turn_right"),  # unchanged: not re-sent
            (0.40, "turn_right"),
            (0.45, "stop"),        # within the gap of turn_right: waits
        ], duration_s=0.8)
        dev.wait_lines(5)
    assert ir_lines(dev) == [b"IR 86\n", b"IR 87\n", b"IR 80\n", b"IR 8E\n"]
    t = ir_times(dev)
    assert min(b - a for a, b in zip(t, t[1:], strict=False)) >= gap - 0.01
    s = commander.stats
    assert (s.sent, s.dropped, s.errors, s.stale_stops) == (4, 1, 0, 0)


def test_commander_stops_on_stale_commands_once_and_resumes(pty_device, device_kind):
    dev = ir_device(pty_device, device_kind)
    with IrTransmitter(dev.port, min_gap_s=0.0, ack_timeout_s=0.5) as tx:
        commander = IrCommander(tx, min_gap_s=0.05, stale_s=0.2)
        run_script(commander, [(0.0, "turn_left"), (0.1, "turn_left")], duration_s=0.6)
        assert commander.stale and commander.stats.stale_stops == 1
        run_script(commander, [(0.0, "forward")], duration_s=0.1)
        dev.wait_lines(4)
    assert ir_lines(dev) == [b"IR 88\n", b"IR 8E\n", b"IR 86\n"]
    t = ir_times(dev)
    assert 0.3 - 0.01 <= t[1] - t[0] < 0.6    # stale 0.2 s after the last command at 0.1 s (not before), within the script
    assert commander.stats.sent == 3 and not commander.stale


def test_unknown_command_is_rejected_and_nothing_is_sent(pty_device, device_kind):
    dev = ir_device(pty_device, device_kind)
    with IrTransmitter(dev.port, min_gap_s=0.0, ack_timeout_s=0.5) as tx:
        commander = IrCommander(tx, min_gap_s=0.0, stale_s=1.0, stop_at_start=False)
        with pytest.raises(ValueError, match="moonwalk"):
            commander.command("moonwalk")
        assert commander.tick() is None
        assert commander.stats.rejected == 1 and commander.desired is None
    assert ir_lines(dev) == []


# -- the commander's rules with a fake clock (pure) -------------------------------------


class FakeTx:
    def __init__(self):
        self.codes: list[int] = []
        self.fail = False

    def send(self, code: int) -> bool:
        if self.fail:
            return False
        self.codes.append(code)
        return True


def test_commander_rules_with_a_fake_clock():
    tx = FakeTx()
    c = IrCommander(tx, min_gap_s=0.2, stale_s=0.5, clock=lambda: 0.0)
    assert c.tick(0.0) is IrCommand.STOP               # start-up stop
    c.command("forward", now=0.05)
    assert c.tick(0.05) is None                        # gap since the stop
    assert c.tick(0.2) is IrCommand.FORWARD
    for k in range(1, 5):                              # refreshed, unchanged: nothing re-sent
        c.command("forward", now=0.2 + 0.1 * k)
        assert c.tick(0.2 + 0.1 * k) is None
    assert tx.codes == [0x8E, 0x86]
    c.command("turn_right", now=0.65)
    assert c.tick(0.65) is IrCommand.TURN_RIGHT
    c.command("turn_left", now=0.7)
    assert c.tick(0.7) is None                         # inside the gap: waits
    c.command("backward", now=0.75)                    # turn_left superseded
    c.command("turn_right", now=0.8)                   # backward superseded; back to what is on the wire
    assert c.tick(0.85) is None and c.stats.dropped == 2
    c.command("forward", now=0.9)
    assert c.tick(0.9) is IrCommand.FORWARD
    assert c.tick(1.4) is None                         # 0.5 s after 0.9: not yet stale
    assert c.tick(1.41) is IrCommand.STOP and c.stats.stale_stops == 1 and c.stale
    assert c.tick(5.0) is None and c.stats.stale_stops == 1
    tx.fail = True
    c.command("backward", now=5.0)
    assert c.tick(5.0) is None and c.stats.errors == 1 and c.last_sent is None
    tx.fail = False
    assert c.tick(5.1) is None                          # failed attempts respect the gap too
    assert c.tick(5.2) is IrCommand.BACKWARD
    assert tx.codes == [0x8E, 0x86, 0x80, 0x86, 0x8E, 0x87]
    assert c.status()["sent"] == 6 and c.status()["last_sent"] == "backward"
    assert c.shutdown() and tx.codes[-1] == 0x8E


def test_commander_refreshes_the_current_code_because_ir_is_never_acknowledged():
    tx = FakeTx()
    c = IrCommander(tx, min_gap_s=0.2, stale_s=0.5, clock=lambda: 0.0, refresh_s=1.0)
    assert c.tick(0.0) is IrCommand.STOP
    c.command("forward", now=0.25)
    assert c.tick(0.25) is IrCommand.FORWARD
    sent = []
    for k in range(1, 25):                             # 3 s of the same command, ticked at 8 Hz
        t = 0.25 + 0.125 * k
        c.command("forward", now=t)
        if c.tick(t):
            sent.append(t)
    assert sent == [1.25, 2.25, 3.25]
    assert tx.codes == [0x8E] + [0x86] * 4
    c.command("stop", now=3.4)                         # a change still goes out at once
    assert c.tick(3.5) is IrCommand.STOP
    with pytest.raises(ValueError):
        IrCommander(tx, refresh_s=-1.0)


def test_commander_survives_a_transmitter_that_raises():
    class Boom:
        def send(self, code):
            raise RuntimeError("unplugged")
    c = IrCommander(Boom(), min_gap_s=0.0, stale_s=0.5)
    assert c.tick(0.0) is None and c.stats.errors == 1


# -- config ------------------------------------------------------------------------------


def test_ir_config_validates():
    cfg = from_dict(IrConfig, {"backend": "hardware", "port": "socket://127.0.0.1:9", "min_gap_ms": 150},
                    "deploy/x.toml: services.ir")
    assert cfg.min_gap_s == 0.15 and cfg.transmitter_kwargs()["min_gap_s"] == 0.15
    assert cfg.commander_kwargs() == {"min_gap_s": 0.15, "stale_s": 0.45, "stop_at_start": True, "refresh_s": 1.0,
                                       "repeats": 0}
    for bad in ({"min_gap_ms": -1}, {"stale_ms": 0}, {"min_gap_ms": 600}, {"baud": 1234},
                {"backend": "hardware", "port": " "}, {"rate_hz": 2}, {"backend": "usb"},
                {"retries": 9}, {"gap_ms": 1}, {"refresh_ms": 50.0}, {"refresh_ms": -1.0}):
        with pytest.raises(ConfigError, match="services.ir"):
            from_dict(IrConfig, bad, "deploy/x.toml: services.ir")


def test_commander_repeats_a_new_code_once_unless_a_newer_command_supersedes_it():
    tx = FakeTx()
    c = IrCommander(tx, min_gap_s=0.2, stale_s=0.5, clock=lambda: 0.0, repeats=1)
    assert c.tick(0.0) is IrCommand.STOP
    assert c.tick(0.1) is None and c.tick(0.2) is IrCommand.STOP       # the start's stop, once more
    assert c.tick(0.5) is None                                          # and no more
    c.command("turn_left", now=0.5)
    assert c.tick(0.5) is IrCommand.TURN_LEFT
    c.command("stop", now=0.6)                       # supersedes the repeat of turn_left
    assert c.tick(0.6) is None and c.tick(0.75) is IrCommand.STOP
    for t in (0.8, 1.0, 1.25):
        c.command("stop", now=t)
        assert c.tick(t) is (IrCommand.STOP if t == 1.0 else None)     # the stop's one repeat
    assert tx.codes == [0x8E, 0x8E, 0x88, 0x8E, 0x8E]
    with pytest.raises(ValueError):
        IrCommander(tx, repeats=-1)
