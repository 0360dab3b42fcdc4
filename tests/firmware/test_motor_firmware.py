"""Karel's motor board firmware under CPython on a simulated clock, with simulated motors and encoders.

The board's lines are read back with the host's own parser (services/wheels/protocol.py), so what is
checked is what the driver would see.
"""

from __future__ import annotations

import math

import pytest

from firmware.host import MotorBoardSim, SimClock, StreamIo, install
from services.wheels.protocol import DeviceError, EncoderReport, Hello, Unwrap32, WheelsParser, frame

install()
import encoder  # noqa: E402  (a firmware module, importable once install() ran)

TPR = 4096


def board(start_us=0, **kw):
    clock, io = SimClock(start_us=start_us, spin_us=0), StreamIo()
    sim = MotorBoardSim(io, clock, ticks_per_rev=TPR, **kw)
    sim.boot()
    return sim, io, clock


def run(sim, clock, seconds, step_us=1000, every=None):
    """Advance ``seconds`` in ``step_us`` steps; ``every=(period_s, fn)`` calls fn that often (a host)."""
    n = int(round(seconds * 1e6 / step_us))
    k = 0 if every is None else int(round(every[0] * 1e6 / step_us))
    for i in range(n):
        if k and i % k == 0:
            every[1]()
        clock.advance(step_us)
        sim.step()


def messages(io, parser=None):
    return (parser or WheelsParser()).feed(io.take())


# -- the encoder -------------------------------------------------------------------------------


def test_quadrature_counts_x4_both_ways_and_flags_double_steps():
    q = encoder.Quadrature()
    for a, b in [(0, 1), (1, 1), (1, 0), (0, 0)] * 3:        # forward: A leads B
        q.update(a, b)
    assert q.latch() == 12
    for a, b in [(1, 0), (1, 1), (0, 1), (0, 0)]:            # backward
        q.update(a, b)
    assert q.latch() == 8
    q.update(1, 1)                                            # 00 -> 11: a lost edge
    assert q.latch() == 8 and q.errors == 1
    r = encoder.Quadrature(reverse=True)                      # a mirrored wheel
    r.update(0, 1)
    assert encoder.int32(r.latch()) == -1


def test_the_32_bit_counter_wraps_in_twos_complement():
    q = encoder.Quadrature()
    q.total = (1 << 31) - 2
    for a, b in [(0, 1), (1, 1), (1, 0), (0, 0)]:
        q.update(a, b)
    assert q.latch() == (1 << 31) + 2 and encoder.int32(q.total) == -(1 << 31) + 2
    q.total = 0
    q.update(1, 0)                                            # 00 -> 10: backward from 0
    assert q.latch() == 0xFFFFFFFF and encoder.int32(q.total) == -1


# -- the stream ------------------------------------------------------------------------------------


def test_hello_then_a_report_every_20_ms_from_boot():
    sim, io, clock = board()
    run(sim, clock, 0.2)
    msgs = messages(io)
    assert msgs[0] == Hello("karel-mcu 1.0")
    times = [m.mcu_time_us for m in msgs[1:]]
    assert all(isinstance(m, EncoderReport) for m in msgs[1:]) and len(times) == 10
    assert [b - a for a, b in zip(times, times[1:], strict=False)] == [20_000] * 9


def test_timer_and_counts_wrap_and_the_host_unwraps_them():
    sim, io, clock = board(start_us=(1 << 30) - 100_000)      # the RP2040's ticks_us wraps at 2**30 here too
    b = sim.board
    b.t32 = (1 << 32) - 50_000
    b.next_report = b.next_control = (b.t32 + 20_000) & encoder.MASK
    for q in b.encoders:
        q.total = (1 << 31) - 500                             # both just below int32's top
    b.counts = [q.total for q in b.encoders]
    io.take()
    feed = lambda: io.push(frame("S 4000 4000"))              # noqa: E731
    run(sim, clock, 0.5, every=(0.1, feed))
    reports = [m for m in messages(io) if isinstance(m, EncoderReport)]
    t, r, l = Unwrap32(signed=False), Unwrap32(), Unwrap32()
    times = [t.update(m.mcu_time_us) for m in reports]
    rights = [r.update(m.right_count) for m in reports]
    lefts = [l.update(m.left_count) for m in reports]
    assert reports[0].mcu_time_us > reports[-1].mcu_time_us           # the timer wrapped ...
    assert [b - a for a, b in zip(times, times[1:], strict=False)] == [20_000] * (len(times) - 1)   # ... unnoticed
    assert max(m.right_count for m in reports) > 1 << 31 > rights[0]  # printed int32: went negative
    assert rights == sorted(rights) and lefts == sorted(lefts) and rights[-1] - rights[0] > 1000


# -- the speed loops ---------------------------------------------------------------------------------


def speeds_radps(reports, last_s):
    """Mean wheel speeds over the last ``last_s`` of reports (rad/s) from the counts."""
    a, b = reports[-1 - int(last_s / 0.02)], reports[-1]
    dt = (b.mcu_time_us - a.mcu_time_us) * 1e-6
    to_rad = 2 * math.pi / TPR
    return tuple(encoder.int32(y - x) * to_rad / dt for x, y in ((a.right_count, b.right_count),
                                                                 (a.left_count, b.left_count)))


def test_pi_loops_reach_the_set_points_against_unequal_loads():
    sim, io, clock = board(load=(0.8, 0.95))                  # feed-forward alone would be 20 % and 5 % off
    feed = lambda: io.push(frame("S 1500 -250"))              # noqa: E731
    run(sim, clock, 1.5, every=(0.1, feed))
    reports = [m for m in messages(io) if isinstance(m, EncoderReport)]
    right, left = speeds_radps(reports, 0.5)
    assert right == pytest.approx(1.5, rel=0.03)
    assert left == pytest.approx(-0.25, abs=0.03)
    assert right > 0 and sim.wheels[0].omega > 0 and sim.wheels[1].omega < 0


def test_set_points_beyond_the_limit_are_clamped_together_and_reported_once_a_second():
    sim, io, clock = board()
    feed = lambda: io.push(frame("S 30000 -15000"))           # noqa: E731
    run(sim, clock, 2.05, every=(0.1, feed))
    errors = [m for m in messages(io) if isinstance(m, DeviceError)]
    assert errors == [DeviceError("range")] * 3               # at 0, 1 and 2 s
    per_mrad = TPR / (2 * math.pi * 1000)
    assert sim.board.setpoints == pytest.approx([15000 * per_mrad, -7500 * per_mrad])


# -- the line protocol ----------------------------------------------------------------------------


def test_bad_lines_are_answered_with_the_documented_errors():
    sim, io, clock = board()
    longest = frame("S 1 1" + " " * 87)                       # 96 bytes with *CC and LF: accepted
    assert len(longest) == 96
    stream = (b"S 1500 -25O*4D\n" + b"S 0 0\n" + frame("S 1") + frame("X 1 2") + frame("S 1.5 2")
              + longest + b"S" * 96 + b"\n" + frame("S 0 0"))
    for i in range(len(stream)):                              # byte by byte: as in one chunk
        io.push(stream[i:i + 1])
        sim.step()
    errors = [m.reason for m in messages(io) if isinstance(m, DeviceError)]
    assert errors == ["checksum", "checksum", "syntax", "syntax", "syntax", "overflow"]


# -- the watchdog ------------------------------------------------------------------------------------


def test_watchdog_brakes_to_zero_after_500_ms_without_a_valid_line_once_then_resumes():
    sim, io, clock = board()
    io.push(frame("S 3000 3000"))
    run(sim, clock, 0.5)                                       # the S was read at 1 ms
    assert not [m for m in messages(io) if isinstance(m, DeviceError)] and sim.wheels[0].omega > 2.5
    run(sim, clock, 0.002)
    assert [m for m in messages(io) if isinstance(m, DeviceError)] == [DeviceError("watchdog")]
    run(sim, clock, 1.0)
    assert [m for m in messages(io) if isinstance(m, DeviceError)] == []        # once
    assert abs(sim.wheels[0].omega) < 0.05 and sim.board.setpoints == [0.0, 0.0]
    io.push(frame("S 1000 1000"))
    run(sim, clock, 0.3)
    assert sim.wheels[0].omega > 0.8


def test_a_line_every_200_ms_keeps_the_watchdog_fed():
    sim, io, clock = board()
    feed = lambda: io.push(frame("S 0 0"))                    # noqa: E731
    run(sim, clock, 3.0, every=(0.2, feed))
    assert sim.board.watchdog_trips == 0
