"""The IR transmitter firmware under CPython: the pulse train it would emit, decoded back into codes.

The decoder here is written from the published Robosapien timing (docs/protocols.md §1.4, AiboHack's
"RoboSapien IR Codes"), not from firmware/ir_transmitter/robosapien.py: start mark 8 T, then per bit a
space of 1 T (0) or 4 T (1) and a mark of 1 T, MSB first, T = 1/1200 s. Time is simulated (SimClock).
"""

from __future__ import annotations

import pytest

from firmware.host import SimClock, StreamIo, ir_transmitter
from shared.ir_codes import CODES

T_US = 1e6 / 1200


def intervals(changes):
    """PWM duty changes -> [(on, start_us, length_us)] of the LED's on/off intervals (after the first on)."""
    out = []
    for (t0, d0), (t1, _) in zip(changes, changes[1:], strict=False):
        out.append((d0 > 0, t0, t1 - t0))
    return out


def decode(changes, tol=0.1):
    """The frames in a PWM record -> [(code, start_us, end_us)]; fails on any malformed timing."""
    frames, iv = [], intervals(changes)
    i = 0
    while i < len(iv):
        on, start, length = iv[i]
        assert on and abs(length - 8 * T_US) <= tol * T_US, f"no 8 T start mark at {start}: {length} us"
        code = 0
        for bit in range(8):
            _, _, space = iv[i + 1 + 2 * bit]
            mark_on, mark_t, mark = iv[i + 2 + 2 * bit]
            assert mark_on and abs(mark - T_US) <= tol * T_US, f"bit {bit}: mark of {mark} us"
            if abs(space - 4 * T_US) <= tol * T_US:
                code = code << 1 | 1
            else:
                assert abs(space - T_US) <= tol * T_US, f"bit {bit}: space of {space} us"
                code <<= 1
        frames.append((code, start, mark_t + mark))
        i += 18  # the frame's 17 intervals and the idle gap after it
    return frames


def device(**kw):
    clock, io = SimClock(), StreamIo()
    fw = ir_transmitter(io, clock, **kw)
    fw.boot()
    return fw, io, clock


def run(fw, clock, seconds, every_us=500):
    for _ in range(int(seconds * 1e6 / every_us)):
        clock.advance(every_us)
        fw.step()


@pytest.mark.parametrize("name", sorted(CODES))
def test_every_code_of_the_table_is_emitted_as_its_robosapien_frame(name):
    code = CODES[name]
    fw, io, clock = device()
    io.push(b"IR %02X\n" % code)
    fw.step()
    assert io.take() == b"BOOT ir-tx 1.0\nOK %02X\n" % code
    ((got, start, end),) = decode(fw.led.pwm.changes)
    assert got == code
    ones = bin(code).count("1")
    assert end - start == pytest.approx((8 + 5 * ones + 2 * (8 - ones)) * T_US, abs=3)   # 27.5 ms for 0x86
    assert fw.led.pwm.duty == 0                                        # idle: no IR after the frame


def test_the_led_is_modulated_with_a_39_2_khz_carrier_at_a_third_duty():
    fw, io, clock = device()
    io.push(b"IR 86\n")
    fw.step()
    pwm = fw.led.pwm
    assert pwm.frequency == 39200
    assert {d for _, d in pwm.changes} == {0, 65535 // 3}


def test_codes_closer_than_the_minimum_gap_wait_for_it():
    fw, io, clock = device(min_gap_us=100_000)
    io.push(b"IR 86\nIR 8e\n")                  # back to back; hex digits in either case
    fw.step()
    assert io.take().splitlines()[1:] == [b"OK 86", b"OK 8E"]
    (a, b) = decode(fw.led.pwm.changes)
    assert (a[0], b[0]) == (0x86, 0x8E)
    assert 100_000 <= b[1] - a[1] <= 100_000 + 50        # started one gap after the first, not later
    io.push(b"IR 80\n")
    clock.advance(500_000)
    fw.step()
    c = decode(fw.led.pwm.changes)[-1]
    assert c[0] == 0x80 and c[1] - b[1] >= 500_000       # after a longer pause: at once


def test_a_silent_host_gets_the_toy_stopped_once():
    fw, io, clock = device(stale_us=1_000_000)
    io.push(b"IR 86\n")
    fw.step()
    for _ in range(4):                            # the host's idle pings keep it fresh
        run(fw, clock, 0.25)
        io.push(b"PING\n")
        pinged = clock.t_us
    run(fw, clock, 0.9)
    assert [c for c, _, _ in decode(fw.led.pwm.changes)] == [0x86]
    run(fw, clock, 0.2)                           # 1.1 s after the last ping: stopped
    run(fw, clock, 3.0)                           # ... once
    frames = decode(fw.led.pwm.changes)
    assert [c for c, _, _ in frames] == [0x86, 0x8E]
    assert 1_000_000 <= frames[1][1] - pinged <= 1_000_000 + 2_000
    assert io.take().splitlines()[-1] == b"STALE 8E" and fw.stale_stops == 1


def test_a_stopped_toy_needs_no_stale_stop():
    fw, io, clock = device(stale_us=1_000_000)
    io.push(b"IR 8E\n")
    fw.step()
    run(fw, clock, 3.0)
    assert [c for c, _, _ in decode(fw.led.pwm.changes)] == [0x8E] and fw.stale_stops == 0


def test_refusals_and_the_line_length_limit_counted_with_the_lf():
    fw, io, clock = device()
    longest = b"PING" + b" " * 75 + b"\n"        # 80 bytes with the LF: fine
    stream = (b"IR 4G\nIR 06\nIR 8\nHELLO\n" + longest + b"X" * 80 + b"\n"
              + b"PING\r\n" + b"\n")
    for b in stream:                              # byte by byte: the same as in one chunk
        io.push(bytes([b]))
        fw.step()
    assert io.take().splitlines()[1:] == [b"ERR syntax", b"ERR code", b"ERR syntax", b"ERR unknown",
                                          b"PONG ir-tx 1.0", b"ERR overflow", b"PONG ir-tx 1.0"]
    assert fw.frames == 0
