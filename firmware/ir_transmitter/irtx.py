"""IR transmitter firmware logic: the line protocol of docs/protocols.md §1 on one side, Robosapien frames on the other.

Host -> device: ``PING`` (answered ``PONG ir-tx <version>``; also the host's
keep-alive on an idle link), ``IR <HH>`` (one frame of the code, then
``OK <HH>``). Refusals: ``ERR syntax`` / ``ERR code`` (below 0x80: not a
Robosapien V1 code) / ``ERR overflow`` (over 80 bytes with the LF) /
``ERR unknown``. At boot: ``BOOT ir-tx <version>``.

Safety of its own, behind the host's:

- **minimum gap**: two frames start at least ``min_gap_us`` apart (100 ms:
  a floor against a host bug flooding the toy; the host's own gap, 200 ms by
  default, is the policy). A code that comes sooner waits, then goes out;
- **stale stop**: after a code other than stop, when no line at all came from
  the host for ``stale_us`` (1 s: the host pings an idle link every 250 ms),
  the firmware emits stop (0x8E) once and says ``STALE 8E``.

The object owns no hardware: ``io`` (``read()`` -> bytes available now,
``write(bytes)``), ``led`` (``on()``/``off()``) and ``clock`` (the ``utime``
API: ticks_us, ticks_diff, ticks_add, sleep_us) are handed in; main.py
wires the board's, the tests wire stubs (firmware/host).
"""

import lineproto
import robosapien

FIRMWARE = "ir-tx 1.0"
MAX_LINE_BYTES = 80
MIN_GAP_US = 100000
STALE_US = 1000000
STOP = 0x8E
HEX = "0123456789ABCDEF"


class IrFirmware:
    def __init__(self, io, led, clock, min_gap_us=MIN_GAP_US, stale_us=STALE_US):
        self.io = io
        self.led = led
        self.clock = clock
        self.min_gap_us = min_gap_us
        self.stale_us = stale_us
        self.reader = lineproto.LineReader(MAX_LINE_BYTES)
        self.last_start = None       # ticks of the last frame's start
        self.last_line = clock.ticks_us()
        self.moving = False          # the last code emitted was not stop
        self.frames = 0
        self.stale_stops = 0

    def boot(self):
        self.led.off()
        self.say("BOOT " + FIRMWARE)

    def say(self, text):
        self.io.write((text + "\n").encode())

    def step(self):
        """Handle what arrived (one line at a time, in order), then the stale-stop check."""
        data = self.io.read()
        if data:
            for line in self.reader.feed(data):
                self.last_line = self.clock.ticks_us()
                self.handle(line)
        self.check_stale()

    def handle(self, line):
        if line is lineproto.OVERFLOW:
            self.say("ERR overflow")
            return
        try:
            text = line.decode().strip()
        except UnicodeError:
            self.say("ERR syntax")
            return
        word = text.split(" ")[0]
        if word == "PING":
            self.say("PONG " + FIRMWARE)
        elif word == "IR":
            self.on_ir(text[3:])
        else:
            self.say("ERR unknown")

    def on_ir(self, arg):
        code = parse_hex2(arg)
        if code is None:
            self.say("ERR syntax")
        elif code < 0x80:
            self.say("ERR code")
        else:
            self.emit(code)
            self.say("OK " + hex2(code))

    def emit(self, code):
        if self.last_start is not None:
            robosapien.wait_until(self.clock, self.clock.ticks_add(self.last_start, self.min_gap_us))
        self.last_start = robosapien.emit(code, self.led, self.clock)
        self.frames += 1
        self.moving = code != STOP

    def check_stale(self):
        if self.moving and self.clock.ticks_diff(self.clock.ticks_us(), self.last_line) >= self.stale_us:
            self.stale_stops += 1
            self.emit(STOP)
            self.say("STALE " + hex2(STOP))


def parse_hex2(text):
    """Exactly two hex digits (either case) -> int, else None."""
    if len(text) != 2:
        return None
    hi = HEX.find(text[0].upper())
    lo = HEX.find(text[1].upper())
    if hi < 0 or lo < 0:
        return None
    return hi * 16 + lo


def hex2(code):
    return HEX[code >> 4] + HEX[code & 15]
