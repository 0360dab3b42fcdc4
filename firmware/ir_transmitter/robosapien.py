"""The Robosapien V1 IR frame: pulse timing, and the LED drivers that emit it.

Source of the timing: the "RoboSapien IR Codes" page of AiboHack
(aibohack.com/robosap/ir_codes.htm, mirrored e.g. at markcra.com/robot/ir_codes.php),
the reference the hobbyist Arduino/mbed ``RSSendCommand`` routines implement.
It describes the toy's *receiver output*, normally high (idle, no IR):

- a 1/1200 s clock (T = 833.3 us);
- start: low for 8 T;
- 8 data bits, most significant first: high for 1 T (bit 0) or 4 T (bit 1),
  then low for 1 T;
- then high again (no stop bit); "minimal [gap] between signals is not known".

Low on the receiver output is IR *on* at the LED, modulated with the 39.2 kHz
carrier. So the frame is: mark 8 T, then per bit a space of 1 T or 4 T and a
mark of 1 T (docs/protocols.md §1.4). Edges are placed at round(k * T) us from
the frame's start, so the frame does not drift (833 or 834 us per T).

MicroPython subset; no hardware access here except through the ``led`` and
``clock`` objects handed in (``machine.PWM``/``machine.Pin`` and ``utime`` on
the board, stubs on the host).
"""

CLOCK_HZ = 1200
CARRIER_HZ = 39200
CARRIER_DUTY_U16 = 65535 // 3       # about 1/3 duty
START_T = 8
ONE_SPACE_T = 4
ZERO_SPACE_T = 1
MARK_T = 1


def periods(code):
    """The frame as ``[(ir_on, periods), ...]``: the start mark, then a space and a mark per bit."""
    out = [(True, START_T)]
    for i in range(7, -1, -1):
        out.append((False, ONE_SPACE_T if (code >> i) & 1 else ZERO_SPACE_T))
        out.append((True, MARK_T))
    return out


def us(k):
    """The instant of k clock periods, in whole microseconds (rounded)."""
    return (k * 1000000 + CLOCK_HZ // 2) // CLOCK_HZ


def edges_us(code):
    """``[(ir_on, t_us), ...]`` from the frame's start, then ``(False, end_us)``: when to switch the LED."""
    out = []
    k = 0
    for on, n in periods(code):
        out.append((on, us(k)))
        k += n
    out.append((False, us(k)))
    return out


def length_us(code):
    return edges_us(code)[-1][1]


def emit(code, led, clock):
    """Emit one frame: switch ``led`` at the edges, timed on ``clock`` (ticks_us/ticks_diff/ticks_add/sleep_us)."""
    edges = edges_us(code)
    t0 = clock.ticks_us()
    try:
        for on, t in edges:
            wait_until(clock, clock.ticks_add(t0, t))
            if on:
                led.on()
            else:
                led.off()
    finally:
        led.off()
    return t0


def wait_until(clock, deadline):
    """Sleep most of the way, then spin: an edge is late by a few us at most (no GC: frames allocate nothing)."""
    while True:
        left = clock.ticks_diff(deadline, clock.ticks_us())
        if left <= 0:
            return
        if left > 1500:
            clock.sleep_us(left - 1000)


class CarrierLed:
    """An IR LED (through a transistor) on a PWM pin: IR on = the 39.2 kHz carrier at 1/3 duty, off = 0."""

    def __init__(self, pwm):
        self.pwm = pwm
        pwm.freq(CARRIER_HZ)
        pwm.duty_u16(0)

    def on(self):
        self.pwm.duty_u16(CARRIER_DUTY_U16)

    def off(self):
        self.pwm.duty_u16(0)


class DirectLine:
    """Carrier-less: the envelope on the toy's IR receiver output line, active low (low = IR on)."""

    def __init__(self, pin):
        self.pin = pin
        pin.value(1)

    def on(self):
        self.pin.value(0)

    def off(self):
        self.pin.value(1)
