"""The protocols' rough edges (issue "Hardware in the loop", item 8), each with the firmware as the device.

On the simulated clock (deterministic, no timed assertions): the wheels service (its command mux, the
SerialWheels driver) against the motor board firmware, and the IrTransmitter against the IR firmware, each
over an in-memory serial line (firmware/host SerialPipe). On a real pty: a hung-up device (termios.error)
and a replug under the same name.
"""

from __future__ import annotations

import time

import pytest

from firmware.host import MotorBoardSim, SerialPipe, SimClock, ir_transmitter
from services.ir.commander import Transmitter
from services.ir.config import IrConfig
from services.ir.node import IrNode
from services.ir.protocol import IrTransmitter, frame_s
from services.wheels.config import WheelsConfig
from services.wheels.hardware import SerialWheels
from services.wheels.hardware_config import WheelsHardwareConfig
from services.wheels.node import WheelsNode
from services.wheels.protocol import WheelsParser, frame
from shared import topics
from shared.config import from_dict
from shared.errors import ConfigError
from shared.localbus import LocalBus
from shared.messages import WheelCmd
from shared.models import KarelModel
from shared.serialport import OVERLONG, LineSplitter

from .test_ir_hardware import fake_ir
from .test_wheels_hardware import ZEROS

MS = 1_000_000
MODEL = KarelModel(max_wheel_speed_radps=12.0)


# -- the wheels service with the firmware board, on the bus's simulated clock ---------------------------


class Rig:
    """LocalBus + WheelsNode + SerialWheels + the motor board firmware (stepped every ms on the bus clock)."""

    def __init__(self):
        self.bus = LocalBus()
        self.clock = SimClock(start_us=self.bus.now_ns // 1000, spin_us=0)
        self.pipe = SerialPipe()
        self.writes: list[tuple[int, bytes]] = []
        write = self.pipe.write
        self.pipe.write = lambda data: (self.writes.append((self.bus.now_ns, data)), write(data))[1]
        self.board = self.new_board()
        self.board_alive = True
        self.driver = SerialWheels(self.pipe, MODEL, ready_timeout_s=None, clock=lambda: self.bus.now_ns * 1e-9,
                                   host_clock_ns=lambda: self.bus.now_ns)
        self.ticks = []
        self.bus.tap(topics.TICKS, self.ticks.append)
        self.node = self.bus.add(WheelsNode(WheelsConfig(backend="hardware"), 4096, lambda n: self.driver))
        self.bus.run_for(0.0)
        self.bus.at(self.bus.now_ns + MS, self.step)

    def new_board(self) -> MotorBoardSim:
        board = MotorBoardSim(self.pipe.io, self.clock)
        board.boot()
        return board

    def step(self) -> None:
        self.clock.t_us = self.bus.now_ns // 1000
        if self.board_alive:
            self.board.step()
        self.bus.at(self.bus.now_ns + MS, self.step)

    def command(self, start_s: float, end_s: float, speed: float, period_s: float = 0.1) -> None:
        t0 = self.bus.now_ns
        t = start_s
        while t < end_s:
            ns = t0 + int(t * 1e9)
            self.bus.at(ns, self.bus.publish, topics.WHEEL_CMDS["mission"],
                        WheelCmd(stamp_ns=ns, right_radps=speed, left_radps=speed))
            t += period_s

    def s_line_gaps_s(self) -> list[float]:
        times = [t for t, data in self.writes if data.startswith(b"S ")]
        return [(b - a) * 1e-9 for a, b in zip(times, times[1:], strict=False)]


def test_the_service_keeps_the_board_fed_through_every_stop_so_it_never_trips_its_watchdog():
    rig = Rig()
    rig.command(0.0, 1.0, 2.0)          # 1 s of driving, the mux stops 450 ms after the last command ...
    rig.command(3.0, 4.0, -1.0)         # ... and again
    rig.bus.run_for(6.0)
    assert rig.board.board.watchdog_trips == 0 and rig.driver.stats.mcu_errors == 0
    assert max(rig.s_line_gaps_s()) <= 0.2 + 0.01 + 1e-9        # keepalive_ms + one 100 Hz poll
    assert rig.node.counters["watchdog_stops"] == 2               # the mux's stops
    assert rig.driver.stats.watchdog_stops == 0                   # the backstop never needed
    assert abs(rig.board.wheels[0].omega) < 0.05                  # stopped
    assert rig.writes[-1][1] == ZEROS and len(rig.ticks) >= 0.9 * 6 * 50


def test_a_dead_host_trips_the_board_watchdog_after_500_ms():
    rig = Rig()
    rig.command(0.0, 1.0, 2.0)
    rig.bus.run_for(0.95)
    rig.pipe.write = len                # the host hangs (or the cable is out): nothing reaches the board
    rig.bus.run_for(1.0)
    assert rig.board.board.watchdog_trips == 1 and rig.board.board.setpoints == [0.0, 0.0]
    assert abs(rig.board.wheels[0].omega) < 0.05


def test_protocol_counters_and_a_silent_board_reach_the_health_status():
    rig = Rig()
    rig.bus.run_for(0.5)
    rig.pipe.io.write(b"E 1 2 3*00\n" + frame("X 1") + b"E" * 120 + b"\n")   # bad checksum, malformed, overlong
    rig.bus.run_for(0.1)
    health = rig.node.health()
    assert (health["parser_bad_checksum"], health["parser_malformed"], health["parser_overlong"]) == (1, 1, 1)
    assert health["stream_ok"] and health["silences"] == 0 and health["mcu_resets"] == 0
    rig.board_alive = False             # the board hangs
    rig.bus.run_for(0.3)
    health = rig.node.health()
    assert not health["stream_ok"] and health["silences"] == 1 and health["stream_age_s"] > 0.2
    rig.board = rig.new_board()         # ... and reboots: HELLO, its counters from 0
    rig.board_alive = True
    rig.bus.run_for(0.2)
    health = rig.node.health()
    assert health["stream_ok"] and health["mcu_resets"] == 1 and health["firmware"] == "karel-mcu 1.0"
    assert {"driver_watchdog_stops", "keepalives", "io_errors", "mcu_errors", "last_error"} <= set(health)


def test_the_wheels_service_polls_the_board_at_poll_rate_hz():
    rig = Rig()
    assert [t.period_s for t in rig.node.timers] == [1.0 / WheelsHardwareConfig().poll_rate_hz]


def test_keepalive_ms_must_leave_the_documented_margin_below_the_board_watchdog():
    assert from_dict(WheelsHardwareConfig, {"keepalive_ms": 200}, "x").keepalive_ms == 200
    with pytest.raises(ConfigError, match="watchdog"):
        from_dict(WheelsHardwareConfig, {"keepalive_ms": 250}, "x")


# -- the line-length limit ----------------------------------------------------------------------------


@pytest.mark.parametrize("chunk", [1, 7, 1000])
def test_the_line_limit_counts_the_lf_whatever_the_chunking(chunk):
    ok = frame("HELLO " + "x" * 86)                   # 96 bytes with *CC and the LF
    crlf = frame("HELLO " + "x" * 85)[:-1] + b"\r\n"   # 96 bytes with the CR too: still fine
    too_long = frame("HELLO " + "x" * 87)             # 97
    assert (len(ok), len(crlf), len(too_long)) == (96, 96, 97)
    stream = ok + too_long + crlf + too_long[:-1] + b"\r\n"
    p = WheelsParser()
    msgs = [m for i in range(0, len(stream), chunk) for m in p.feed(stream[i:i + chunk])]
    assert len(msgs) == 2 and (p.stats.overlong, p.stats.messages) == (2, 2)
    lines = LineSplitter(80)
    got = [x for i in range(0, 170, chunk) for x in lines.feed((b"I" * 79 + b"\n" + b"I" * 80 + b"\n")[i:i + chunk])]
    assert got == [b"I" * 79, OVERLONG]


# -- the IR transmitter with the firmware, on a simulated clock ----------------------------------------------


class IrRig:
    def __init__(self, **tx):
        self.clock = SimClock()
        self.alive = True
        self.pipe = SerialPipe(wait=self.wait)
        self.fw = ir_transmitter(self.pipe.io, self.clock)
        self.fw.boot()
        tx.setdefault("min_gap_s", 0.2)
        self.tx = IrTransmitter(self.pipe, clock=self.clock.monotonic, sleep=self.wait, **tx)

    def wait(self, seconds: float) -> None:
        """Time passes for the firmware in 0.5 ms steps, until its answer is there (a blocking read)."""
        end = self.clock.t_us + int(seconds * 1e6)
        while self.clock.t_us < end and not self.pipe.in_waiting:
            self.clock.advance(500)
            if self.alive:
                self.fw.step()

    def idle(self, seconds: float, keep_alive: bool = True) -> None:
        for _ in range(int(seconds / 0.02)):            # the ir service's 50 Hz tick
            self.wait(0.02)
            if keep_alive:
                self.tx.keep_alive()


def test_ir_sent_is_stamped_when_the_frame_ended_not_at_the_ok():
    rig = IrRig()
    assert rig.tx.send(0x86)
    frame_end_us = rig.fw.led.pwm.changes[-1][0]
    assert rig.tx.emitted_age_s() == pytest.approx(rig.clock.monotonic() - frame_end_us * 1e-6, abs=1e-3)
    assert frame_s(0x86) == pytest.approx(0.0275)

    class Tx(Transmitter):
        def send(self, code):
            return True

        def emitted_age_s(self):
            return 0.03
    bus = LocalBus()
    sent = []
    bus.tap(topics.IR_SENT, sent.append)
    bus.add(IrNode(IrConfig(), lambda node: Tx()))
    bus.run_for(0.05)
    assert sent and sent[0].command == "stop" and bus.now_ns - sent[0].stamp_ns >= 30 * MS


def test_an_idle_link_is_pinged_so_the_firmware_never_stops_a_walking_toy_while_the_host_lives():
    rig = IrRig()
    assert rig.tx.send(0x86)
    rig.idle(3.0)
    assert rig.fw.stale_stops == 0 and rig.tx.stats.pings >= 10 and rig.tx.stats.ping_failures == 0
    rig.idle(1.2, keep_alive=False)     # the host hangs: the firmware stops the toy itself
    assert rig.fw.stale_stops == 1 and rig.fw.frames == 2
    rig.idle(0.1)                       # the host is back and hears about it
    assert rig.tx.stats.device_stale_stops == 1 and rig.tx.status()["tx_link_ok"]


def test_a_hung_board_is_found_by_the_keep_alive_and_reported_in_the_health():
    rig = IrRig()
    rig.alive = False
    rig.idle(1.0)
    status = rig.tx.status()
    assert status["tx_ping_failures"] >= 2 and not status["tx_link_ok"]
    rig.alive = True
    rig.idle(0.6)
    assert rig.tx.status()["tx_link_ok"]
    node = IrNode(IrConfig(), lambda node: rig.tx)
    health = node.health()
    assert {"tx_retries", "tx_timeouts", "tx_unexpected", "tx_ping_failures", "tx_io_errors", "sent"} <= set(health)


# -- a device that hangs up (real pty) ---------------------------------------------------------------------


def test_a_hung_up_tty_is_an_io_error_and_the_send_reopens_the_replugged_device(pty_device, device_kind,
                                                                                 tmp_path):
    link = str(tmp_path / "ttyIR")
    dev = pty_device(fake_ir() if device_kind == "fake" else None, "ir" if device_kind == "firmware" else None, link)
    with IrTransmitter(link, min_gap_s=0.0, ack_timeout_s=0.5, reconnect_s=10.0) as tx:
        assert tx.send(0x86)
        ser = tx._link.ser
        write = ser.write

        def write_then_unplug(data):
            n = write(data)
            dev.replug()                # the cable is pulled right after the bytes left: flush() hangs up
            return n
        ser.write = write_then_unplug
        assert tx.send(0x8E)            # no exception: termios.error caught, the port reopened at once, re-sent
        assert tx.stats.io_errors == 1 and tx.stats.reconnects == 1 and tx.stats.retries == 1
        assert dev.lines()[-1] == b"IR 8E\n"


def test_the_wheels_driver_survives_a_hang_up_and_reopens_the_replugged_board(pty_device, device_kind, tmp_path):
    link = str(tmp_path / "ttyKAREL")
    dev = pty_device(None, "motor" if device_kind == "firmware" else None, link)
    w = SerialWheels(link, MODEL, ready_timeout_s=None, stamps="mcu", reconnect_s=0.05)
    dev.replug()
    deadline = time.monotonic() + 3.0
    while w.stats.reconnects == 0 and time.monotonic() < deadline:
        w.poll()
        time.sleep(0.005)
    assert w.stats.reconnects == 1 and w.stats.io_errors >= 1
    w.close()
    assert dev.wait_lines(2)[-1] == ZEROS
