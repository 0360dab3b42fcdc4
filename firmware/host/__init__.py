"""Run the MicroPython firmware on the host under CPython: clocks, stub hardware, simulated wheels.

The firmware files import each other flat (``import lineproto``), as on the
board's file system; :func:`install` puts their folders on ``sys.path`` and
stub ``machine``/``utime``/``micropython``/``uselect`` modules in
``sys.modules`` (for importing the boards' ``main.py``). The firmware logic
itself takes its clock and I/O as objects, so each instance here gets its own:

- :class:`SimClock`: simulated microseconds (the test decides when time
  passes), ticks wrapping at 2**30 like the RP2040's ``utime.ticks_us``;
- :class:`RealClock`: the host's monotonic clock, same API;
- :class:`StreamIo`: the firmware's serial line as a byte queue in and a
  write callback out (a pty master, a TCP socket, an in-memory pipe);
- :func:`ir_transmitter` and :class:`MotorBoardSim`: a firmware instance wired
  to stub hardware (a recording PWM for the IR LED; two simulated motors
  with quadrature encoders for the motor board);
- :class:`FirmwareThread`: a firmware's main loop in a thread, on a real clock.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
import types

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
FIRMWARE_DIRS = [os.path.join(ROOT, d) for d in ("common", "ir_transmitter", "motor_board")]
TICKS_PERIOD = 1 << 30


def install() -> None:
    """Firmware folders on sys.path and the MicroPython-only modules stubbed (idempotent)."""
    for d in FIRMWARE_DIRS:
        if d not in sys.path:
            sys.path.insert(0, d)
    from firmware.host import stubs
    for name in ("machine", "utime", "micropython", "uselect"):
        sys.modules.setdefault(name, getattr(stubs, name))


# -- clocks ------------------------------------------------------------------------------------


class _Ticks:
    """The utime ticks API on top of ``now_us()`` (unbounded microseconds)."""

    def ticks_us(self) -> int:
        return self.now_us() % TICKS_PERIOD

    def ticks_ms(self) -> int:
        return (self.now_us() // 1000) % TICKS_PERIOD

    @staticmethod
    def ticks_add(t: int, delta: int) -> int:
        return (t + delta) % TICKS_PERIOD

    @staticmethod
    def ticks_diff(a: int, b: int) -> int:
        half = TICKS_PERIOD // 2
        return (a - b + half) % TICKS_PERIOD - half

    def sleep_ms(self, ms: int) -> None:
        self.sleep_us(ms * 1000)


class SimClock(_Ticks):
    """Simulated time: ``sleep_us`` and ``advance`` move it; each ``ticks_us`` read costs ``spin_us`` (a CPU's
    read is not free, so a busy-wait loop ends)."""

    def __init__(self, start_us: int = 0, spin_us: int = 1):
        self.t_us = start_us
        self.spin_us = spin_us

    def now_us(self) -> int:
        self.t_us += self.spin_us
        return self.t_us

    def sleep_us(self, us: int) -> None:
        self.t_us += max(0, int(us))

    def advance(self, us: int) -> None:
        self.t_us += int(us)

    def monotonic(self) -> float:
        """Seconds, for host code sharing this clock (drivers' ``clock=``)."""
        return self.t_us * 1e-6


class RealClock(_Ticks):
    def now_us(self) -> int:
        return time.monotonic_ns() // 1000

    def sleep_us(self, us: int) -> None:
        if us > 0:
            time.sleep(us * 1e-6)


# -- serial line ---------------------------------------------------------------------------------


class StreamIo:
    """The firmware's serial line: ``push`` bytes in (any thread), ``read`` them (non-blocking), ``write`` out."""

    def __init__(self, write=None):
        self._in = bytearray()
        self._lock = threading.Lock()
        self._write = write
        self.out = bytearray()     # what was written when there is no write callback

    def push(self, data: bytes) -> None:
        with self._lock:
            self._in += data

    def read(self) -> bytes:
        with self._lock:
            data, self._in = bytes(self._in), bytearray()
        return data

    def write(self, data: bytes) -> None:
        if self._write is None:
            self.out += data
        else:
            self._write(bytes(data))

    def take(self) -> bytes:
        data, self.out = bytes(self.out), bytearray()
        return data


class SerialPipe:
    """The host's end of an in-memory serial line to a firmware's :class:`StreamIo` (``pipe.io``), for the
    drivers on a simulated clock: what the host writes is pushed to the firmware, what the firmware writes
    waits in ``in_waiting``. A read that finds nothing calls ``wait(timeout)`` first (the test advances its
    clock and steps the firmware there), as a real read blocks up to the port's timeout."""

    def __init__(self, port: str = "sim://board", wait=None):
        self.port = port
        self.timeout = 0
        self.wait = wait
        self._rx = bytearray()
        self.io = StreamIo(self._rx.extend)
        self.written: list[bytes] = []
        self.is_open = True

    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    def read(self, n: int = 1) -> bytes:
        if not self._rx and self.timeout and self.wait is not None:
            self.wait(self.timeout)
        data = bytes(self._rx[:n])
        del self._rx[:n]
        return data

    def write(self, data: bytes) -> int:
        self.written.append(bytes(data))
        self.io.push(bytes(data))
        return len(data)

    def flush(self) -> None:
        pass

    def reset_input_buffer(self) -> None:
        self._rx.clear()

    def close(self) -> None:
        self.is_open = False


# -- the IR transmitter on the host -------------------------------------------------------------------


class RecordingPwm:
    """A stub ``machine.PWM`` that records its duty changes as ``(t_us, duty_u16)`` on a clock."""

    def __init__(self, clock, pin=None):
        self.clock = clock
        self.pin = pin
        self.frequency = None
        self.duty = 0
        self.changes: list[tuple[int, int]] = []

    def freq(self, hz=None):
        if hz is None:
            return self.frequency
        self.frequency = hz

    def duty_u16(self, value=None):
        if value is None:
            return self.duty
        if value != self.duty:
            self.changes.append((self.clock.now_us(), value))
        self.duty = value


def ir_transmitter(io, clock, **kw):
    """An IrFirmware on ``io`` and ``clock`` driving a :class:`RecordingPwm` (``fw.led.pwm``)."""
    install()
    import irtx
    import robosapien
    return irtx.IrFirmware(io, robosapien.CarrierLed(RecordingPwm(clock)), clock, **kw)


# -- the motor board on the host -------------------------------------------------------------------------


GRAY = (0, 1, 3, 2)   # quadrature state (A*2 + B) by count modulo 4, forward = A leading B


class SimWheel:
    """A geared DC motor with its encoder: first-order speed response to the duty, x4 quadrature edges out.

    ``top_radps`` at full duty, time constant ``tau_s``; ``load`` scales the speed reached (a heavier Karel,
    a worn battery), so the PI has something to correct."""

    def __init__(self, quad, ticks_per_rev=4096, top_radps=16.0, tau_s=0.05, load=0.85, reverse=False):
        self.quad = quad
        self.ticks_per_rev = ticks_per_rev
        self.top_radps, self.tau_s, self.load = top_radps, tau_s, load
        self.sign = -1 if reverse else 1
        self.duty = 0.0
        self.omega = 0.0          # rad/s, forward positive
        self.angle = 0.0
        self.count = 0            # true edges, forward positive

    def drive(self, duty: float) -> None:
        self.duty = max(-1.0, min(1.0, duty))

    def advance(self, dt_s: float) -> None:
        target = self.duty * self.top_radps * self.load
        self.omega += (target - self.omega) * min(1.0, dt_s / self.tau_s)
        self.angle += self.omega * dt_s
        count = math.floor(self.angle / (2 * math.pi) * self.ticks_per_rev)
        step = 1 if count > self.count else -1
        while self.count != count:
            self.count += step
            s = GRAY[(self.count * self.sign) % 4]
            self.quad.update(s >> 1, s & 1)


class MotorBoardSim:
    """The motor board firmware with two :class:`SimWheel` (right, left) on one clock: call :meth:`step`."""

    def __init__(self, io, clock, ticks_per_rev=4096, load=(0.85, 0.9), **kw):
        install()
        import encoder
        import motorfw
        self.clock = clock
        quads = [encoder.Quadrature(), encoder.Quadrature(reverse=True)]  # the left encoder mounted mirrored
        self.wheels = [SimWheel(quads[0], ticks_per_rev, load=load[0]),
                       SimWheel(quads[1], ticks_per_rev, load=load[1], reverse=True)]
        self.board = motorfw.MotorBoard(io, clock, self.wheels, quads, ticks_per_rev=ticks_per_rev, **kw)
        self._t = None

    def boot(self) -> None:
        self._t = self.clock.now_us()
        self.board.boot()

    def step(self) -> None:
        now = self.clock.now_us()
        dt_s = (now - self._t) * 1e-6
        self._t = now
        for w in self.wheels:
            w.advance(dt_s)
        self.board.step()


# -- a firmware in a thread ---------------------------------------------------------------------------------


class FirmwareThread:
    """``device.boot()`` then ``device.step()`` every ``period_s`` until :meth:`stop` (a real-clock device)."""

    def __init__(self, device, period_s: float = 0.001, name: str = "firmware"):
        self.device = device
        self.period_s = period_s
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self.device.boot()
            while not self._stop.is_set():
                self.device.step()
                time.sleep(self.period_s)
        except BaseException as exc:   # surfaced by stop(): a firmware bug must fail the test
            self.error = exc

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.error is not None:
            raise RuntimeError("the firmware thread failed") from self.error


def new_module(name: str, **attrs) -> types.ModuleType:
    m = types.ModuleType(name)
    m.__dict__.update(attrs)
    return m
