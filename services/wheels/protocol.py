"""Wire protocol between the host and Karel's motor microcontroller (docs/protocols.md §2).

ASCII lines, NMEA-style checksum, 115200 baud 8N1::

    <payload>*<CC>\\n

``<CC>`` is the XOR of every byte of ``<payload>`` as two hex digits (upper
case on send; either case accepted). ``\\r\\n`` is accepted. Messages::

    host -> MCU   S <right_mrad_s> <left_mrad_s>     wheel speed set points, signed ints, mrad/s
    MCU -> host   E <mcu_time_us> <right> <left>     encoder counts at 50 Hz
                  HELLO <firmware>                   once after the MCU (re)boots
                  ERR <reason>                       a problem the MCU noticed

``mcu_time_us`` is the MCU's free-running 32-bit microsecond timer
(0..4294967295, wraps every ~71.6 min). ``right``/``left`` are the low 32
bits of free-running tick counters, printed signed (int32) or unsigned
(uint32): both are accepted; :class:`Unwrap32` turns them into unbounded
cumulative counts.

Nothing here raises on bad input: :class:`WheelsParser` counts and drops bad
lines; :class:`SpeedEncoder` clamps and counts.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from shared.serialport import OVERLONG, LineSplitter

log = logging.getLogger(__name__)

MAX_LINE_BYTES = 96
WRAP = 1 << 32
MASK = WRAP - 1
INT32_MIN, UINT32_MAX = -(1 << 31), MASK


def checksum(payload: bytes) -> int:
    """XOR of all bytes of ``payload``."""
    c = 0
    for b in payload:
        c ^= b
    return c


def frame(payload: str) -> bytes:
    """``payload`` framed as one line: ``b"<payload>*CC\\n"``."""
    raw = payload.encode("ascii")
    if b"*" in raw or b"\n" in raw or b"\r" in raw:
        raise ValueError(f"payload may not contain '*' or line breaks: {payload!r}")
    return raw + b"*%02X\n" % checksum(raw)


# -- messages -------------------------------------------------------------------


@dataclass(frozen=True)
class EncoderReport:
    """``E``: raw counts as sent (reduced to 0..2**32-1), MCU time in µs."""
    mcu_time_us: int
    right_count: int
    left_count: int


@dataclass(frozen=True)
class Hello:
    """``HELLO``: the MCU booted; its counters and timer restarted."""
    firmware: str


@dataclass(frozen=True)
class DeviceError:
    """``ERR``: the MCU reports a problem (``checksum``, ``syntax``, ``watchdog``, ...)."""
    reason: str


@dataclass(frozen=True)
class SpeedCommand:
    """``S``: wheel speed set points in mrad/s (host -> MCU; parsed for fakes and simulators)."""
    right_mrad_s: int
    left_mrad_s: int


Message = EncoderReport | Hello | DeviceError | SpeedCommand


@dataclass
class ParserStats:
    lines: int = 0          # non-empty lines seen
    messages: int = 0       # lines that parsed into a message
    bad_checksum: int = 0   # missing, malformed or wrong checksum
    malformed: int = 0      # checksum fine, content not a known message
    overlong: int = 0       # lines longer than MAX_LINE_BYTES, discarded

    @property
    def rejected(self) -> int:
        return self.bad_checksum + self.malformed + self.overlong


def _u32(v: int) -> int:
    """A 32-bit count printed as int32 or uint32 -> 0..2**32-1."""
    if not INT32_MIN <= v <= UINT32_MAX:
        raise ValueError(f"{v} does not fit 32 bits")
    return v & MASK


def _int(text: str) -> int:
    if not text or not (text.isdigit() or (text[0] in "+-" and text[1:].isdigit())):
        raise ValueError(f"not an integer: {text!r}")
    return int(text, 10)


def parse_payload(payload: str) -> Message:
    """One checked payload (without ``*CC``) -> message; ``ValueError`` if not one."""
    tag, _, rest = payload.partition(" ")
    fields = rest.split()
    if tag == "E":
        if len(fields) != 3:
            raise ValueError("E needs 3 fields")
        t, r, l = (_int(f) for f in fields)
        if not 0 <= t <= UINT32_MAX:
            raise ValueError("mcu_time_us out of range")
        return EncoderReport(t, _u32(r), _u32(l))
    if tag == "S":
        if len(fields) != 2:
            raise ValueError("S needs 2 fields")
        r, l = (_int(f) for f in fields)
        if max(abs(r), abs(l)) > (1 << 31) - 1:
            raise ValueError("speed out of range")
        return SpeedCommand(r, l)
    if tag == "HELLO":
        return Hello(rest.strip())
    if tag == "ERR":
        return DeviceError(rest.strip() or "unspecified")
    raise ValueError(f"unknown message tag {tag!r}")


class WheelsParser:
    """Incremental line parser: feed bytes in any chunking, get messages out.

    ``feed`` never raises: bad lines are counted in :attr:`stats` (and logged
    at debug level) and dropped. A line is at most ``max_line_bytes`` bytes
    with its LF (:class:`~shared.serialport.LineSplitter`, as the firmware counts).
    """

    def __init__(self, max_line_bytes: int = MAX_LINE_BYTES):
        self.max_line_bytes = max_line_bytes
        self.stats = ParserStats()
        self._lines = LineSplitter(max_line_bytes)

    def reset(self) -> None:
        """Forget a partial line (after the port was reopened); counters are kept."""
        self._lines.reset()

    def feed(self, data: bytes) -> list[Message]:
        out: list[Message] = []
        for line in self._lines.feed(data):
            self.stats.lines += 1
            if line is OVERLONG:
                self.stats.overlong += 1
                log.debug("wheels parser: discarding an overlong line")
                continue
            msg = self._line(line)
            if msg is not None:
                out.append(msg)
        return out

    def _line(self, line: bytes) -> Message | None:
        star = line.rfind(b"*")
        if star < 0 or len(line) - star != 3:
            self.stats.bad_checksum += 1
            log.debug("wheels parser: no checksum in %r", line)
            return None
        payload, cc = line[:star], line[star + 1:]
        try:
            want = int(cc.decode("ascii"), 16)
        except (UnicodeDecodeError, ValueError):
            want = -1
        if want != checksum(payload):
            self.stats.bad_checksum += 1
            log.debug("wheels parser: bad checksum in %r", line)
            return None
        try:
            msg = parse_payload(payload.decode("ascii"))
        except (UnicodeDecodeError, ValueError) as exc:
            self.stats.malformed += 1
            log.debug("wheels parser: malformed %r: %s", line, exc)
            return None
        self.stats.messages += 1
        return msg


class Unwrap32:
    """Unbounded cumulative value from a wrapping 32-bit counter.

    Each step adds the difference to the previous raw value modulo 2**32,
    read as signed (``signed=True``, for counters that go both ways: valid
    while a counter moves less than 2**31 between two reports) or unsigned
    (``signed=False``, for timers). The first raw value starts the cumulative
    value (as int32 when signed). :meth:`rebase` makes the next raw value a
    new baseline that continues from the current cumulative value (after an
    MCU reset).
    """

    def __init__(self, signed: bool = True):
        self.signed = signed
        self.value: int | None = None
        self._last: int | None = None

    def update(self, raw: int) -> int:
        raw &= MASK
        if self.value is None:
            self.value = raw - WRAP if self.signed and raw >= (1 << 31) else raw
        elif self._last is not None:
            d = (raw - self._last) & MASK
            if self.signed and d >= (1 << 31):
                d -= WRAP
            self.value += d
        self._last = raw
        return self.value

    def delta(self, raw: int) -> int:
        """What :meth:`update` would add for ``raw``, without updating."""
        if self._last is None:
            return 0
        d = (raw - self._last) & MASK
        return d - WRAP if self.signed and d >= (1 << 31) else d

    def rebase(self) -> None:
        self._last = None


@dataclass
class EncoderStats:
    encoded: int = 0
    clamped: int = 0      # commands scaled down to the speed limit
    non_finite: int = 0   # NaN/inf commands replaced by zeros


class SpeedEncoder:
    """Wheel speed commands (rad/s) -> ``S`` lines, limited to ``max_speed_radps``.

    A command above the limit is scaled down as a whole (both wheels by the
    same factor) so the path's curvature is kept; NaN or infinite speeds give
    zeros. Values are rounded to integer mrad/s.
    """

    def __init__(self, max_speed_radps: float):
        if not max_speed_radps > 0 or not math.isfinite(max_speed_radps):
            raise ValueError(f"max_speed_radps must be positive and finite, got {max_speed_radps}")
        self.max_speed_radps = float(max_speed_radps)
        self._max_mrad_s = int(round(self.max_speed_radps * 1000.0))
        self.stats = EncoderStats()

    def limit(self, right_radps: float, left_radps: float) -> tuple[float, float]:
        """The speeds actually commanded (rad/s) after the limits."""
        r, l = float(right_radps), float(left_radps)
        if not (math.isfinite(r) and math.isfinite(l)):
            self.stats.non_finite += 1
            log.warning("wheels: non-finite speed command (%r, %r) replaced by zeros", right_radps, left_radps)
            return 0.0, 0.0
        peak = max(abs(r), abs(l))
        if peak > self.max_speed_radps:
            self.stats.clamped += 1
            k = self.max_speed_radps / peak
            r, l = r * k, l * k
        return r, l

    def to_mrad_s(self, right_radps: float, left_radps: float) -> tuple[int, int]:
        r, l = self.limit(right_radps, left_radps)
        m = self._max_mrad_s
        return (max(-m, min(m, int(round(r * 1000.0)))), max(-m, min(m, int(round(l * 1000.0)))))

    def encode(self, right_radps: float, left_radps: float) -> bytes:
        """The framed ``S`` line for these speeds."""
        r, l = self.to_mrad_s(right_radps, left_radps)
        self.stats.encoded += 1
        return frame(f"S {r} {l}")


def encode_report(mcu_time_us: int, right_count: int, left_count: int) -> bytes:
    """The framed ``E`` line (for fakes and simulators); counts printed as int32."""
    def i32(v: int) -> int:
        v &= MASK
        return v - WRAP if v >= (1 << 31) else v
    return frame(f"E {mcu_time_us & MASK} {i32(right_count)} {i32(left_count)}")
