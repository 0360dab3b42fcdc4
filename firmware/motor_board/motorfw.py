"""Motor board firmware logic (docs/protocols.md §2): Karel's two wheel speed loops and the encoder stream.

- Lines ``<payload>*CC`` both ways (lineproto). Host -> board: ``S <right_mrad_s> <left_mrad_s>``.
  Board -> host: ``HELLO karel-mcu <version>`` at boot, ``E <mcu_time_us> <right> <left>`` every
  20 ms from boot, ``ERR checksum|syntax|overflow|range|watchdog``.
- Set points: counts/s = mrad/s * ticks_per_rev / (2 pi 1000); beyond ``max_mrad_s`` (15 rad/s, above the
  host's 12 rad/s) both are clamped and ``ERR range`` is sent, at most once a second.
- Speed loops: a PI per wheel every ``control_us`` (10 ms) on the speed measured from the counts.
- Watchdog: no valid ``S`` for ``watchdog_us`` (500 ms) -> set points 0 (the PI brakes to zero speed),
  ``ERR watchdog`` once; the next valid ``S`` resumes. The host writes a line at least every 200 ms
  (docs/protocols.md §2.3: one lost line and 100 ms of host latency stay within it).
- ``mcu_time_us`` is a 32-bit microsecond counter built from ``ticks_diff`` (MicroPython's ticks wrap
  at 2**30 on the RP2040); both counters are latched together with IRQs off.

Hardware comes in as objects: ``io`` (read()/write(bytes)), ``clock`` (the utime API), ``motors`` (two
objects with ``drive(duty)``, duty in [-1, 1], right then left), ``encoders`` (two encoder.Quadrature,
right then left), ``irq`` (``disable()`` -> state, ``enable(state)``; machine.disable_irq on the board).
"""

import encoder
import lineproto
import pi

FIRMWARE = "karel-mcu 1.0"
MAX_LINE_BYTES = 96
TWO_PI = 6.283185307179586


class NoIrq:
    def disable(self):
        return None

    def enable(self, state):
        pass


class MotorBoard:
    def __init__(self, io, clock, motors, encoders, irq=None, ticks_per_rev=4096, max_mrad_s=15000,
                 watchdog_us=500000, report_us=20000, control_us=10000, kp=0.0005, ki=0.01, kf=None):
        self.io = io
        self.clock = clock
        self.motors = motors
        self.encoders = encoders
        self.irq = irq or NoIrq()
        self.counts_per_mrad = ticks_per_rev / (TWO_PI * 1000.0)
        self.max_mrad_s = max_mrad_s
        self.watchdog_us = watchdog_us
        self.report_us = report_us
        self.control_us = control_us
        top = max_mrad_s * self.counts_per_mrad      # counts/s at full duty, about
        self.loops = [pi.PI(kp, ki, 1.0 / top if kf is None else kf) for _ in motors]
        self.reader = lineproto.LineReader(MAX_LINE_BYTES)
        self.setpoints = [0.0, 0.0]                 # counts per second, right and left
        self.duty = [0.0, 0.0]
        self.speed = [0.0, 0.0]                     # measured, counts per second
        self.counts = [0, 0]
        self.errors_sent = {}
        self.watchdog_armed = False
        self.watchdog_trips = 0
        self.reports = 0

    # -- boot and loop ------------------------------------------------------------

    def boot(self):
        for m in self.motors:
            m.drive(0.0)
        self.t32 = 0
        self.last_tick = self.clock.ticks_us()
        self.last_s = 0
        self.next_report = self.report_us
        self.next_control = 0
        self.control_t = None
        self.last_range = None
        self.say("HELLO " + FIRMWARE)

    def step(self):
        """One pass of the main loop: time, input, control, report, watchdog (call every ~1 ms)."""
        self.advance_time()
        data = self.io.read()
        if data:
            for line in self.reader.feed(data):
                self.handle(line)
        if self.t32_since(self.next_control) >= 0:
            self.control()
        if self.t32_since(self.next_report) >= 0:
            self.report()
        if self.watchdog_armed and self.t32_since(self.last_s) > self.watchdog_us:
            self.trip_watchdog()

    def advance_time(self):
        now = self.clock.ticks_us()
        self.t32 = (self.t32 + self.clock.ticks_diff(now, self.last_tick)) & encoder.MASK
        self.last_tick = now

    def t32_since(self, t):
        """Signed microseconds from the 32-bit instant ``t`` to now."""
        d = (self.t32 - t) & encoder.MASK
        return d - (1 << 32) if d >= (1 << 31) else d

    # -- protocol -----------------------------------------------------------------

    def say(self, payload):
        self.io.write(lineproto.frame(payload))

    def handle(self, line):
        if line is lineproto.OVERFLOW:
            self.say("ERR overflow")
            return
        try:
            payload = lineproto.unframe(line)
            fields = payload.split()
            if not fields or fields[0] != "S" or len(fields) != 3:
                raise ValueError("syntax")
            right = lineproto.parse_int(fields[1])
            left = lineproto.parse_int(fields[2])
        except ValueError as exc:
            self.say("ERR checksum" if str(exc) == "checksum" else "ERR syntax")
            return
        self.set_speeds(right, left)

    def set_speeds(self, right_mrad_s, left_mrad_s):
        peak = max(abs(right_mrad_s), abs(left_mrad_s))
        if peak > self.max_mrad_s:
            k = self.max_mrad_s / peak
            right_mrad_s, left_mrad_s = right_mrad_s * k, left_mrad_s * k
            self.report_range()
        self.setpoints = [right_mrad_s * self.counts_per_mrad, left_mrad_s * self.counts_per_mrad]
        self.last_s = self.t32
        self.watchdog_armed = True

    def report_range(self):
        if self.last_range is None or self.t32_since(self.last_range) >= 1000000:
            self.last_range = self.t32
            self.say("ERR range")

    def trip_watchdog(self):
        self.watchdog_armed = False
        self.watchdog_trips += 1
        self.setpoints = [0.0, 0.0]
        self.say("ERR watchdog")

    # -- control and reports --------------------------------------------------------

    def latch(self):
        """Both counters at the same instant (IRQs off), and that instant on the 32-bit timer."""
        state = self.irq.disable()
        try:
            self.advance_time()
            r = self.encoders[0].latch()
            l = self.encoders[1].latch()
            t = self.t32
        finally:
            self.irq.enable(state)
        return t, r, l

    def control(self):
        t, r, l = self.latch()
        dt_us = self.control_us if self.control_t is None else (t - self.control_t) & encoder.MASK
        dt_s = max(dt_us, 1) * 1e-6
        for i, now_count in enumerate((r, l)):
            moved = encoder.int32(now_count - self.counts[i])
            self.speed[i] = moved / dt_s
            self.counts[i] = now_count
            self.duty[i] = self.loops[i].update(self.setpoints[i], self.speed[i], dt_s)
            self.motors[i].drive(self.duty[i])
        self.control_t = t
        self.next_control = (t + self.control_us) & encoder.MASK

    def report(self):
        t, r, l = self.latch()
        self.say("E {} {} {}".format(t, encoder.int32(r), encoder.int32(l)))
        self.reports += 1
        self.next_report = (self.next_report + self.report_us) & encoder.MASK
        if self.t32_since(self.next_report) >= 0:      # fell behind by a period: resync, no burst
            self.next_report = (t + self.report_us) & encoder.MASK
