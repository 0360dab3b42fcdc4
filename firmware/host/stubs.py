"""Stub MicroPython modules (``machine``, ``utime``, ``micropython``, ``uselect``) for importing a board's main.py
under CPython. They record what is done to them; the firmware logic does not use them (it gets its clock and
hardware as objects), only the boards' wiring in main.py does."""

from __future__ import annotations

import select as _select

from firmware.host import RealClock, RecordingPwm, new_module

_clock = RealClock()


class Pin:
    IN, OUT = 0, 1
    PULL_UP, PULL_DOWN = 1, 2
    IRQ_RISING, IRQ_FALLING = 4, 8

    def __init__(self, pin_id, mode=-1, pull=-1, value=None):
        self.id, self.mode, self._value, self.handler = pin_id, mode, 0 if value is None else value, None

    def value(self, v=None):
        if v is None:
            return self._value
        self._value = int(bool(v))

    def irq(self, handler=None, trigger=0):
        self.handler = handler


class PWM(RecordingPwm):
    def __init__(self, pin, freq=None, duty_u16=None):
        super().__init__(_clock, pin)
        if freq is not None:
            self.freq(freq)


class UART:
    def __init__(self, uart_id, baudrate=115200, **kw):
        self.id, self.baudrate, self.sent = uart_id, baudrate, bytearray()

    def read(self, n=None):
        return None

    def write(self, data):
        self.sent += data
        return len(data)

    def any(self):
        return 0


machine = new_module("machine", Pin=Pin, PWM=PWM, UART=UART, disable_irq=lambda: 0, enable_irq=lambda state: None,
                     reset=lambda: None)
utime = new_module("utime", **{n: getattr(_clock, n) for n in (
    "ticks_us", "ticks_ms", "ticks_add", "ticks_diff", "sleep_us", "sleep_ms")})
micropython = new_module("micropython", const=lambda x: x, kbd_intr=lambda c: None,
                         alloc_emergency_exception_buf=lambda n: None, schedule=lambda f, a: f(a))
uselect = new_module("uselect", poll=_select.poll, POLLIN=_select.POLLIN)
