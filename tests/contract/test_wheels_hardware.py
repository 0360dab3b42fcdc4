"""Contract of the wheels hardware backend: wire protocol and the SerialWheels driver.

A fake motor MCU (tests/contract/conftest.py: a thread on a pty) sees the exact
bytes the host writes; the expected lines are framed here independently of
the code under test (:func:`mcu_line`). The tests taking ``device_kind`` run
against the fake and against the firmware (firmware/motor_board under CPython,
with simulated wheels, streaming its 50 Hz reports): the firmware is the device.
"""

from __future__ import annotations

import functools
import math
import operator
import random
import time

import pytest
import serial

from services.wheels.hardware import EncoderSample, SerialWheels, WheelsDeviceError
from services.wheels.hardware_config import WheelsHardwareConfig
from services.wheels.protocol import (
    DeviceError,
    EncoderReport,
    Hello,
    SpeedCommand,
    SpeedEncoder,
    Unwrap32,
    WheelsParser,
    checksum,
    encode_report,
    frame,
)
from shared.config import from_dict
from shared.errors import ConfigError
from shared.models import KarelModel

MODEL = KarelModel(max_wheel_speed_radps=12.0)


def mcu_line(payload: str) -> bytes:
    """A framed line, computed without the code under test."""
    cs = functools.reduce(operator.xor, payload.encode("ascii"), 0)
    return f"{payload}*{cs:02X}\n".encode("ascii")


ZEROS = mcu_line("S 0 0")


def s_lines(dev) -> list[bytes]:
    return [line for line in dev.lines() if line.startswith(b"S ")]


def poll_until(wheels: SerialWheels, n: int, timeout_s: float = 2.0) -> list[EncoderSample]:
    out: list[EncoderSample] = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        out += wheels.poll()
        time.sleep(0.002)
    assert len(out) == n, f"got {len(out)} samples, wanted {n}"
    return out


# -- framing and encoding -------------------------------------------------------------------


def test_checksum_framing_matches_nmea_style_xor():
    assert checksum(b"S 0 0") == 0x53 ^ 0x20 ^ 0x30 ^ 0x20 ^ 0x30
    assert frame("S 1000 -500") == mcu_line("S 1000 -500")
    assert frame("E 1 2 3") == b"E 1 2 3*%02X\n" % (0x45 ^ 0x20 ^ 0x31 ^ 0x20 ^ 0x32 ^ 0x20 ^ 0x33)
    assert encode_report(5, -1, 1 << 31) == mcu_line("E 5 -1 -2147483648")
    with pytest.raises(ValueError):
        frame("S 1*2")


def test_speed_commands_are_clamped_and_encoded():
    enc = SpeedEncoder(12.0)
    assert enc.encode(1.5, -0.25) == mcu_line("S 1500 -250")
    assert enc.encode(0.0004, -0.0006) == mcu_line("S 0 -1")          # nearest mrad/s
    assert enc.encode(24.0, 12.0) == mcu_line("S 12000 6000")         # scaled together: curvature kept
    assert enc.encode(-30.0, 3.0) == mcu_line("S -12000 1200")
    assert enc.encode(12.0, -12.0) == mcu_line("S 12000 -12000")      # at the limit: untouched
    assert enc.stats.clamped == 2
    assert enc.encode(math.nan, 1.0) == ZEROS and enc.encode(1.0, math.inf) == ZEROS
    assert enc.stats.non_finite == 2
    with pytest.raises(ValueError):
        SpeedEncoder(0.0)


# -- the parser ----------------------------------------------------------------------------------


T0 = (1 << 32) - 30_000  # the MCU's µs timer wraps between the 2nd and 3rd report
REPORTS = [  # (time printed, right printed int32, left printed uint32)
    (T0, 2147483600, 5),
    (T0 + 20_000, 2147483640, 1),
    ((T0 + 40_000) % (1 << 32), -2147483606, 4294967294),   # right wraps up, left wraps down
    ((T0 + 60_000) % (1 << 32), -2147483556, 4294967289),
]
EXPECTED = [  # unwrapped: (MCU stamp_ns, right cumulative, left cumulative)
    (T0 * 1000, 2147483600, 5),
    ((T0 + 20_000) * 1000, 2147483640, 1),
    ((T0 + 40_000) * 1000, 2147483690, -2),
    ((T0 + 60_000) * 1000, 2147483740, -7),
]


def report_bytes() -> bytes:
    return b"".join(mcu_line(f"E {t} {r} {l}") for t, r, l in REPORTS)


def test_parser_accepts_any_chunking():
    stream = report_bytes()
    whole = WheelsParser().feed(stream)
    assert whole == [EncoderReport(t, r & 0xFFFFFFFF, l) for t, r, l in REPORTS]
    bytewise = WheelsParser()
    assert [m for b in stream for m in bytewise.feed(bytes([b]))] == whole
    rng = random.Random(7)
    for _ in range(20):
        p, out, i = WheelsParser(), [], 0
        while i < len(stream):
            k = rng.randint(1, 17)
            out += p.feed(stream[i:i + k])
            i += k
        assert out == whole and p.stats.rejected == 0


def test_parser_counts_and_drops_bad_lines_without_raising():
    good = mcu_line("E 100 1 2")
    bad_sum = good.replace(b"*", b"*0")[:-3] + b"\n"    # wrong checksum digits
    stream = b"".join([
        good,
        b"E 120 3 4*00\n",                               # wrong checksum
        b"E 140 5 6\n",                                  # no checksum
        b"\x00\xff\xfe garbage\n",                       # line noise
        b"A" * 300 + b"\n",                              # overlong
        mcu_line("X 1 2"),                               # unknown tag
        mcu_line("E 160 7"),                             # missing field
        mcu_line("E 1.5 7 8"),                           # not an integer
        mcu_line("E 160 7 99999999999"),                 # does not fit 32 bits
        bad_sum,
        b"\r\n",                                         # empty: ignored
        mcu_line("E 180 9 10").replace(b"\n", b"\r\n"),   # CRLF is fine
        mcu_line("HELLO fw 2.0"), mcu_line("ERR watchdog"), mcu_line("S -5 7"),
        b"e 200 1 1*" + b"%02x\n" % checksum(b"e 200 1 1"),  # lower-case tag: unknown
    ])
    p = WheelsParser()
    msgs = [m for i in range(0, len(stream), 5) for m in p.feed(stream[i:i + 5])]
    assert msgs == [EncoderReport(100, 1, 2), EncoderReport(180, 9, 10), Hello("fw 2.0"),
                    DeviceError("watchdog"), SpeedCommand(-5, 7)]
    s = p.stats
    assert (s.bad_checksum, s.overlong, s.malformed, s.messages) == (4, 1, 5, 5)
    assert s.lines == s.messages + s.rejected


def test_unwrap32_signed_and_unsigned():
    u = Unwrap32(signed=True)
    assert [u.update(v) for v in (0xFFFFFFFE, 0xFFFFFFFF, 0, 3, 0xFFFFFFFF)] == [-2, -1, 0, 3, -1]
    u = Unwrap32(signed=True)
    assert [u.update(v & 0xFFFFFFFF) for v in (2**31 - 10, 2**31 + 10, 2**31 - 10)] == \
        [2**31 - 10, 2**31 + 10, 2**31 - 10]
    t = Unwrap32(signed=False)
    assert [t.update(v) for v in (0xFFFFFFF0, 0x10, 0x80000010)] == [0xFFFFFFF0, 2**32 + 0x10, 2**32 + 0x80000010]
    t.rebase()
    assert t.update(5) == 2**32 + 0x80000010 and t.update(6) == 2**32 + 0x80000011


# -- the driver over a pty ------------------------------------------------------------------------


def motor_device(factory, kind: str):
    """A silent fake MCU (it only records) or the firmware, on a pty or TCP (``factory``)."""
    return factory() if kind == "fake" else factory(firmware="motor")


def open_wheels(dev, **kw) -> SerialWheels:
    kw.setdefault("ready_timeout_s", None)
    kw.setdefault("stamps", "mcu")  # the unwrapped MCU timer: exact values to check
    return SerialWheels(dev.port, MODEL, **kw)


def test_open_command_clamp_and_close_bytes(pty_device, device_kind):
    dev = motor_device(pty_device, device_kind)
    w = open_wheels(dev)
    assert w.set_speeds(1.5, -0.25) == (1.5, -0.25)
    assert w.set_speeds(30.0, 15.0) == (12.0, 6.0)
    w.close()
    w.close()  # idempotent
    assert dev.wait_lines(4) == [ZEROS, mcu_line("S 1500 -250"), mcu_line("S 12000 6000"), ZEROS]
    assert w.stats.commands == 2 and w.encoder.stats.clamped == 1
    assert w.poll() == [] and w.tick() is False   # closed: quiet, no exception


def test_encoder_stream_is_unwrapped_across_chunks_and_garbage(pty_device):
    dev = pty_device()
    with open_wheels(dev) as w:
        lines = [mcu_line(f"E {t} {r} {l}") for t, r, l in REPORTS]
        stream = lines[0] + lines[1] + b"E 1 2 3*7F\n" + b"\xff\x00noise\n" + lines[2] + lines[3]
        got: list[EncoderSample] = []
        for i in range(0, len(stream), 7):  # partial lines across reads and polls
            dev.write(stream[i:i + 7])
            time.sleep(0.001)
            got += w.poll()
        got += poll_until(w, 4 - len(got)) if len(got) < 4 else []
    assert [tuple(s) for s in got] == EXPECTED
    assert w.parser.stats.bad_checksum == 2 and w.stats.samples == 4


def test_watchdog_sends_zeros_after_the_timeout_fake_clock(pty_device, device_kind):
    dev = motor_device(pty_device, device_kind)
    now = [0.0]
    w = open_wheels(dev, cmd_timeout_s=0.5, keepalive_s=0.2, clock=lambda: now[0])
    assert w.tick(0.1) is False
    assert w.tick(0.2) is True                        # never commanded: zeros kept up
    w.set_speeds(2.0, 2.0, now=1.0)
    assert w.tick(1.1) is False
    assert w.tick(1.21) is True and not w.stale       # nothing written for keepalive_s: the set point again
    assert w.tick(1.4) is False and w.tick(1.42) is True
    assert w.tick(1.51) is True and w.stale and w.commanded == (0.0, 0.0)   # 0.5 s after the command: zeros
    assert w.tick(1.6) is False
    assert w.tick(1.72) is True                       # repeated while stale
    w.set_speeds(1.0, 1.0, now=2.0)
    assert w.tick(2.1) is False and w.commanded == (1.0, 1.0)
    s2000 = mcu_line("S 2000 2000")
    assert dev.wait_lines(8) == [ZEROS, ZEROS, s2000, s2000, s2000, ZEROS, ZEROS, mcu_line("S 1000 1000")]
    assert w.stats.watchdog_stops == 1 and w.stats.keepalives == 5
    w.close()


def test_the_services_stop_is_repeated_every_keepalive_not_timed_out_again(pty_device):
    """The command mux's stop (zeros 450 ms after the last command) is final: its repeats start keepalive_s
    later, not after another cmd_timeout_s; the board hears a line at least every keepalive_s + one tick."""
    dev = pty_device()
    now = [0.0]
    w = open_wheels(dev, cmd_timeout_s=0.45, keepalive_s=0.2, clock=lambda: now[0])
    writes = [0.0]
    for k in range(300):                              # 3 s ticked at 100 Hz (poll_rate_hz)
        t = k / 100
        if k < 100 and k % 10 == 0:
            w.set_speeds(1.0, 1.0, now=t)             # a source at 10 Hz for 1 s ...
            writes.append(t)
        if k == 135:
            w.set_speeds(0.0, 0.0, now=t)             # ... and the mux's stop 450 ms after its last command
            writes.append(t)
        if w.tick(t):
            writes.append(t)
    gaps = [b - a for a, b in zip(writes, writes[1:], strict=False)]
    assert max(gaps) <= 0.2 + 0.01 + 1e-9
    zeros_after_stop = [t for t in writes if t > 1.35]
    assert zeros_after_stop[0] == pytest.approx(1.55, abs=0.011)   # not 1.35 + 0.45 + ...
    assert w.stats.watchdog_stops == 0 and not w.stale
    assert set(dev.wait_lines(len(writes))[-len(zeros_after_stop) - 1:]) == {ZEROS}
    w.close()


def test_watchdog_sends_zeros_after_the_timeout_real_clock(pty_device, device_kind):
    dev = motor_device(pty_device, device_kind)
    with open_wheels(dev, cmd_timeout_s=0.1, keepalive_s=0.05) as w:
        w.set_speeds(1.0, -1.0)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.25:
            w.tick()
            time.sleep(0.002)
        got = dev.wait_lines(3)
    assert got[:2] == [ZEROS, mcu_line("S 1000 -1000")]
    first_zero = got.index(ZEROS, 2)
    assert set(got[1:first_zero]) == {mcu_line("S 1000 -1000")}   # kept alive until the timeout
    times = [t for t, _ in dev.received]
    assert 0.1 - 0.01 <= times[first_zero] - times[1] < 0.2
    assert w.stats.watchdog_stops == 1


def test_ready_handshake_hello_and_mcu_resets(pty_device):
    def mcu(dev, line):
        if line == ZEROS and len(dev.received) == 1:  # the MCU boots when the port opens
            dev.write(mcu_line("HELLO fake-mcu 2.1") + mcu_line("E 1000000 100 -100"))
    dev = pty_device(mcu)
    with open_wheels(dev, ready_timeout_s=1.0) as w:
        assert w.firmware == "fake-mcu 2.1"
        assert poll_until(w, 1) == [(1_000_000_000, 100, -100)]
        dev.write(mcu_line("E 1020000 150 -150") + mcu_line("ERR watchdog"))
        assert poll_until(w, 1) == [(1_020_000_000, 150, -150)]
        assert w.stats.mcu_errors == 1 and w.last_error == "watchdog"
        dev.write(mcu_line("HELLO fake-mcu 2.1") + mcu_line("E 500 3 -2") + mcu_line("E 20500 13 -12"))
        (a, b) = poll_until(w, 2)
        assert a.right_ticks == 150 and a.left_ticks == -150 and a.stamp_ns > 1_020_000_000
        assert (b.stamp_ns - a.stamp_ns, b.right_ticks, b.left_ticks) == (20_000_000, 160, -160)
        dev.write(mcu_line("E 4000000000 13 -12") + mcu_line("E 4000020000 14 -12"))  # timer jump, no HELLO
        (c, d) = poll_until(w, 2)
        assert c.stamp_ns > b.stamp_ns and c.stamp_ns - b.stamp_ns < 1_000_000_000
        assert (c.right_ticks, d.right_ticks, d.stamp_ns - c.stamp_ns) == (160, 161, 20_000_000)
        assert w.stats.mcu_resets == 2
        assert w.status()["mcu_resets"] == 2 and w.status()["parser_messages"] == 9


def test_device_without_encoder_stream_fails_clearly_and_is_left_stopped(pty_device):
    dev = pty_device()
    t0 = time.monotonic()
    with pytest.raises(WheelsDeviceError, match="no encoder report") as err:
        open_wheels(dev, ready_timeout_s=0.2)
    assert time.monotonic() - t0 < 1.0 and err.value.port == dev.port
    assert dev.wait_lines(2) == [ZEROS, ZEROS]


def test_missing_device_raises_a_clear_error_naming_the_port():
    port = "/dev/tandem-no-such-motor-mcu"
    with pytest.raises(WheelsDeviceError, match="tandem-no-such-motor-mcu") as err:
        SerialWheels(port, MODEL)
    assert err.value.port == port


def test_lost_port_is_reopened_zeros_first_and_counts_continue(tcp_device):
    dev = tcp_device()            # socket://127.0.0.1:PORT
    w = SerialWheels(dev.port, MODEL, ready_timeout_s=None, stamps="mcu", reconnect_s=0.05, keepalive_s=0.02)
    assert dev.wait_lines(1) == [ZEROS]
    dev.write(mcu_line("E 1000 5 -5"))
    assert poll_until(w, 1) == [(1_000_000, 5, -5)]
    dev.drop()                    # the cable is pulled and plugged back in
    deadline = time.monotonic() + 3.0
    while dev.connections < 2 and time.monotonic() < deadline:
        assert w.poll() == []
        time.sleep(0.005)
    assert dev.connections == 2 and w.stats.reconnects == 1 and w.stats.io_errors >= 1
    n = len(dev.received)
    while len(dev.received) <= n and time.monotonic() < deadline:  # a line on the new connection
        w.poll()
        time.sleep(0.005)
    assert dev.received[-1][1] == ZEROS
    dev.write(mcu_line("E 500 1 1"))  # the MCU rebooted meanwhile: counts continue, no jump
    (s,) = poll_until(w, 1)
    assert (s.right_ticks, s.left_ticks) == (5, -5) and s.stamp_ns > 1_000_000
    assert w.stats.mcu_resets == 1
    w.close()


# -- host time stamps (loop://: what the host writes comes back, here as "unexpected") ------------


def test_stamps_are_on_the_host_clock_with_the_minimum_latency():
    ser = serial.serial_for_url("loop://", timeout=0)
    base = 1_700_000_000_000_000_000  # time.time_ns() scale: beyond float64's exact integers
    w = SerialWheels(ser, MODEL, ready_timeout_s=None)
    latencies_ms = [3.0, 1.0, 5.0, 2.0, 4.0]
    stamps = []
    for k, lat in enumerate(latencies_ms):
        t_us = 1_000_000 + 20_000 * k
        ser.write(mcu_line(f"E {t_us} {k} {-k}"))
        (s,) = w.poll(now_ns=base + t_us * 1000 + int(lat * 1e6))  # arrival time on the host
        stamps.append(s.stamp_ns)
        assert (s.right_ticks, s.left_ticks) == (k, -k)
    assert w.stats.unexpected >= 1  # our own S 0 0, looped back
    # the sampling instant plus the smallest latency seen (1 ms), relaxed by 1000 ppm for 3 x 20 ms
    assert stamps[-1] - (base + 1_080_000 * 1000) == 1_000_000 + 60_000
    assert stamps == sorted(stamps)
    w.close()


def test_host_stamps_stay_increasing_when_the_offset_estimate_drops():
    ser = serial.serial_for_url("loop://", timeout=0)
    w = SerialWheels(ser, MODEL, ready_timeout_s=None, host_clock_ns=lambda: 0)
    ser.write(mcu_line("E 0 0 0"))
    (a,) = w.poll(now_ns=10**18 + 50_000_000)        # a first report that sat 50 ms in a buffer
    ser.write(mcu_line("E 20000 1 1"))
    (b,) = w.poll(now_ns=10**18 + 21_000_000)        # the next one arrives after 1 ms
    assert a.stamp_ns == 10**18 + 50_000_000 and b.stamp_ns == a.stamp_ns + 1
    ser.write(mcu_line("E 40000 2 2"))
    (c,) = w.poll(now_ns=10**18 + 41_000_000)
    assert c.stamp_ns == b.stamp_ns + 1                 # still behind what was already published
    ser.write(mcu_line("E 60000 3 3"))
    (d,) = w.poll(now_ns=10**18 + 61_000_000)
    assert d.stamp_ns == 10**18 + 61_000_000          # settled: sampling time + 1 ms latency
    w.close()


# -- config --------------------------------------------------------------------------------------------


def test_wheels_hardware_config_validates():
    cfg = from_dict(WheelsHardwareConfig, {"port": "/dev/ttyUSB3", "cmd_timeout_ms": 300, "ready_timeout_ms": 0},
                    "deploy/x.toml: services.wheels.hardware")
    kw = cfg.driver_kwargs()
    assert kw["cmd_timeout_s"] == 0.3 and kw["ready_timeout_s"] is None and kw["baud"] == 115200
    for bad in ({"port": ""}, {"baud": 100}, {"cmd_timeout_ms": 0}, {"keepalive_ms": 900},
                {"ready_timeout_ms": -1}, {"poll_rate_hz": 1}, {"cmd_timeout_s": 1.0}):
        with pytest.raises(ConfigError, match="services.wheels.hardware"):
            from_dict(WheelsHardwareConfig, bad, "deploy/x.toml: services.wheels.hardware")
