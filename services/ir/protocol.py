"""Host side of the serial IR transmitter's line protocol (docs/protocols.md §1).

The transmitter is a small microcontroller on a serial line (USB CDC or a
UART at 115200 baud, 8N1) that emits Robosapien IR codes. The protocol is
ASCII lines ending in ``\\n`` (the device also accepts ``\\r\\n``)::

    host -> device         device -> host
    PING                   PONG <firmware>        handshake, at open
    IR <HH>                OK <HH>                code emitted (echoed)
                           ERR <reason>           refused (bad syntax, bad code, ...)

``<HH>`` is the 8-bit code as two upper-case hex digits (``IR 86``). The
device answers ``OK <HH>`` once the code has been emitted (at most ~40 ms for
an 8-bit Robosapien frame). The echoed code is the end-to-end check: a
corrupted line in either direction shows as a mismatch, so no checksum.

Timing and failure behaviour of :class:`IrTransmitter`:

- At open it sends ``PING`` (every ``ping_interval_s``) until ``PONG`` arrives
  or ``handshake_timeout_s`` passes; an Arduino-style board that resets when
  the port opens needs ~2 s, hence the default. No answer raises
  :class:`IrHandshakeError`; a port that cannot be opened raises
  :class:`IrDeviceError`. Both carry ``.port``.
- ``send(code)`` waits (blocking) until ``min_gap_s`` has passed since the
  previous emission, writes ``IR <HH>``, and waits ``ack_timeout_s`` for
  ``OK <HH>``. No answer: it retries once (same line, same gap rule), then
  counts an error and returns ``False``. ``ERR`` counts an error at once (no
  retry: the device understood and refused). I/O errors are counted and
  logged too; a port that failed (cable pulled) is closed and reopened
  every ``reconnect_s`` by later sends. ``send`` never raises for a device
  problem; only a code that is not 0..255 raises ``ValueError``.
- Lines the host did not expect (a ``BOOT`` banner, a late ``OK`` for an
  earlier attempt) are logged at debug level and counted as ``unexpected``.
- An I/O error is any of :data:`shared.serialport.IO_ERRORS` (a hung-up tty
  raises ``termios.error`` from ``flush``). A send on a broken link reopens
  it at once (a lost shutdown ``stop`` is worse than an open attempt), and a
  write that fails is retried once on the reopened port.
- ``keep_alive()`` (the ``ir`` service calls it at every tick) checks an idle
  link: when nothing was written for ``keepalive_s`` it sends ``PING``
  without waiting; the ``PONG`` is collected by later calls. No ``PONG``
  within ``ack_timeout_s`` counts ``ping_failures`` and marks the link
  down (``status()["tx_link_ok"]``); a broken link is reopened every
  ``reconnect_s``. So a replug is found while idle, not by the next code,
  and the firmware's stale-stop timer (docs/protocols.md §1.4) stays fed.
- ``emitted_age_s()``: how long ago the last acknowledged frame ended (the
  instant the toy has the code): the write of the acknowledged attempt
  plus the frame's length (:func:`frame_s`), not the ``OK``'s arrival.

A retry after a lost ``OK`` may emit the same code twice; Robosapien treats
a repeated walk/turn/stop code as the same command, so that is harmless.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import serial

from services.ir.commander import Transmitter
from shared.errors import TandemError
from shared.serialport import IO_ERRORS, OVERLONG, LineSplitter, ReconnectingPort

log = logging.getLogger(__name__)

DEFAULT_BAUD = 115200
MAX_LINE_BYTES = 80


class IrDeviceError(TandemError):
    """The IR transmitter cannot be used (missing port, no handshake); names the port."""

    def __init__(self, port: str, message: str):
        super().__init__(f"IR transmitter on {port}: {message}")
        self.port = port


class IrHandshakeError(IrDeviceError):
    """The port opened but nothing answered ``PING`` with ``PONG``."""


@dataclass
class IrStats:
    """Counters of one :class:`IrTransmitter` (monotonic, never reset)."""

    sent: int = 0          # codes acknowledged by the device
    errors: int = 0        # codes that failed (no answer twice, ERR, I/O error)
    retries: int = 0       # lines re-sent after a missing answer
    timeouts: int = 0      # answers that did not come within ack_timeout_s
    device_errors: int = 0  # ERR lines received
    unexpected: int = 0    # lines received that answered nothing we asked
    io_errors: int = 0     # serial exceptions on read/write
    pings: int = 0         # keep-alive PINGs on an idle link
    ping_failures: int = 0  # keep-alive PINGs without a PONG within ack_timeout_s
    device_stale_stops: int = 0  # STALE lines: the firmware stopped the toy itself (the host went quiet)
    reconnects: int = 0    # the port reopened after an I/O error


def frame_s(code: int) -> float:
    """Length of the Robosapien frame of ``code`` (docs/protocols.md §1.4): 8 T + 5 T per 1-bit + 2 T per 0-bit."""
    ones = bin(code & 0xFF).count("1")
    return (8 + 5 * ones + 2 * (8 - ones)) / 1200.0


def format_ir(code: int) -> bytes:
    """The host line for one code, e.g. ``b"IR 86\\n"``."""
    if not isinstance(code, int) or isinstance(code, bool) or not 0 <= code <= 0xFF:
        raise ValueError(f"IR code must be an int in 0..255, got {code!r}")
    return f"IR {code:02X}\n".encode("ascii")


def open_port(port: str, baud: int, timeout_s: float) -> serial.SerialBase:
    """``serial.serial_for_url`` with errors turned into :class:`IrDeviceError`."""
    try:
        return serial.serial_for_url(port, baudrate=baud, timeout=timeout_s, write_timeout=0.5)
    except (*IO_ERRORS, ValueError) as exc:
        raise IrDeviceError(port, f"cannot open the port ({exc}); is the transmitter plugged in?") from None


class IrTransmitter(Transmitter):
    """Sends IR codes through the serial IR transmitter; see the module docstring.

    ``port`` is a pyserial URL or device path (``/dev/ttyACM0``, ``socket://host:port``,
    ``loop://``) or an already open serial object (which this class then owns and
    closes). Thread-safe: one ``send`` at a time.
    """

    def __init__(
        self,
        port: str | serial.SerialBase,
        *,
        baud: int = DEFAULT_BAUD,
        min_gap_s: float = 0.2,
        ack_timeout_s: float = 0.15,
        retries: int = 1,
        handshake: bool = True,
        handshake_timeout_s: float = 2.5,
        ping_interval_s: float = 0.25,
        keepalive_s: float = 0.25,
        reconnect_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ):
        if min_gap_s < 0 or ack_timeout_s <= 0 or retries < 0:
            raise ValueError("min_gap_s >= 0, ack_timeout_s > 0 and retries >= 0 required")
        self.min_gap_s = float(min_gap_s)
        self.ack_timeout_s = float(ack_timeout_s)
        self.retries = int(retries)
        self._clock = clock
        self._sleep = sleep
        self.keepalive_s = float(keepalive_s)
        self._poll_s = min(0.02, self.ack_timeout_s / 4)
        self._lines = LineSplitter(MAX_LINE_BYTES)
        # the port failed: reopened every reconnect_s (URL ports only), no handshake (the next answer tells)
        self._link = ReconnectingPort(port, lambda url: open_port(url, baud, self._poll_s), label="IR transmitter",
                                      reconnect_s=reconnect_s, clock=clock, on_reopen=self._reopened,
                                      on_error=self._io_error)
        if not isinstance(port, str):
            port.timeout = self._poll_s
        self.port_name = self._link.name
        self.stats = IrStats()
        self.firmware: str | None = None
        self._last_emit: float | None = None
        self._emitted: float | None = None       # when the last acknowledged frame ended (estimate)
        self._last_write = clock()
        self._ping_due: float | None = None      # a keep-alive PING is out: its PONG is due by then
        self.link_ok = True
        self._lock = threading.Lock()
        self._closed = False
        if handshake:
            try:
                self.firmware = self._handshake(handshake_timeout_s, ping_interval_s)
            except BaseException:
                self._link.close()
                raise
            log.info("IR transmitter on %s: firmware %r", self.port_name, self.firmware)

    # -- public -------------------------------------------------------------

    def send(self, code: int) -> bool:
        """Emit one 8-bit code; ``True`` once the device acknowledged it.

        Blocks for the minimum gap plus the answer (worst case about
        ``min_gap_s + (retries + 1) * (min_gap_s + ack_timeout_s)``).
        """
        line = format_ir(code)
        expect = f"OK {code:02X}"
        with self._lock:
            if self._closed:
                self.stats.errors += 1
                log.warning("IR transmitter on %s: send(0x%02X) after close", self.port_name, code)
                return False
            for attempt in range(self.retries + 1):
                if attempt:
                    self.stats.retries += 1
                    self._log(logging.WARNING, "no answer to %r, retrying", line.decode().strip())
                self._wait_gap()
                if not self._write(line, reopen_now=True):
                    continue                       # the retry reopens the port (a replugged device)
                self._last_emit = self._clock()
                answer = self._wait_for(lambda s: s.upper() == expect or s.startswith("ERR"),
                                        self.ack_timeout_s)
                if answer is not None and answer.upper() == expect:
                    self.stats.sent += 1
                    self._emitted = min(self._last_emit + frame_s(code), self._clock())
                    return True
                if answer is not None:  # ERR ...
                    self.stats.device_errors += 1
                    self._log(logging.WARNING, "%r answered %r", line.decode().strip(), answer)
                    break
                self.stats.timeouts += 1
            self.stats.errors += 1
            self._log(logging.ERROR, "code 0x%02X not sent (%d errors so far)", code, self.stats.errors)
            return False

    def ping(self, timeout_s: float | None = None) -> str | None:
        """Send ``PING``; the firmware string from ``PONG``, or ``None`` on no answer."""
        with self._lock:
            if self._closed or not self._write(b"PING\n"):
                return None
            answer = self._wait_for(lambda s: s.startswith("PONG"), timeout_s or self.ack_timeout_s)
            return None if answer is None else answer[4:].strip()

    def keep_alive(self, now: float | None = None) -> None:
        """Check an idle link (never blocks): a PING when nothing was written for ``keepalive_s``; its PONG,
        the firmware's STALE lines and a port to reopen are handled by the later calls."""
        with self._lock:
            if self._closed:
                return
            now = self._clock() if now is None else now
            self._background(self._read_lines(block=False))
            if self._ping_due is not None and now > self._ping_due:
                self._ping_due = None
                self.stats.ping_failures += 1
                if self.link_ok:
                    log.warning("IR transmitter on %s: no PONG to the keep-alive PING; is it unplugged or hung?",
                                self.port_name)
                self.link_ok = False
            if self._ping_due is None and now - self._last_write >= self.keepalive_s and self._write(b"PING\n"):
                self.stats.pings += 1
                self._ping_due = now + self.ack_timeout_s

    def emitted_age_s(self) -> float | None:
        """Seconds since the last acknowledged frame ended (``None`` before the first)."""
        return None if self._emitted is None else max(0.0, self._clock() - self._emitted)

    def status(self) -> dict[str, object]:
        """The counters as ``tx_<name>`` (the ``ir`` service's health), the link state and the firmware."""
        with self._lock:
            return {**{f"tx_{k}": v for k, v in asdict(self.stats).items()},
                    "tx_link_ok": self.link_ok and not self._link.broken, "tx_firmware": self.firmware}

    def close(self) -> None:
        """Close the port (idempotent). Does not send stop: the commander does that."""
        with self._lock:
            if not self._closed:
                self._closed = True
                self._link.close()

    def __enter__(self) -> IrTransmitter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals ------------------------------------------------------------

    def _log(self, level: int, msg: str, *args: object) -> None:
        """Log at ``level`` for the first 10 errors and every 100th, else at debug (no floods)."""
        n = self.stats.errors
        if n >= 10 and n % 100:
            level = logging.DEBUG
        log.log(level, "IR transmitter on %s: " + msg, self.port_name, *args)

    def _handshake(self, timeout_s: float, interval_s: float) -> str:
        deadline = self._clock() + timeout_s
        while True:
            if not self._write(b"PING\n"):
                raise IrDeviceError(self.port_name, "cannot write to the port")
            wait = min(interval_s, max(0.0, deadline - self._clock()))
            answer = self._wait_for(lambda s: s.startswith("PONG"), wait)
            if answer is not None:
                return answer[4:].strip()
            if self._clock() >= deadline:
                raise IrHandshakeError(
                    self.port_name,
                    f"no 'PONG' answer to 'PING' within {timeout_s:g} s; is it the IR transmitter "
                    f"and is its firmware flashed?")

    def _wait_gap(self) -> None:
        if self._last_emit is None:
            return
        while (left := self._last_emit + self.min_gap_s - self._clock()) > 0:
            self._sleep(left)

    def _io_error(self) -> None:
        self.stats.io_errors += 1

    def _reopened(self) -> None:
        self.stats.reconnects = self._link.reconnects
        self._lines.reset()
        self._ping_due = None

    def _write(self, line: bytes, reopen_now: bool = False) -> bool:
        self._last_write = self._clock()
        return self._link.write(line, flush=True, reopen_now=reopen_now)

    def _background(self, lines: list[str]) -> list[str]:
        """Handle the lines that answer no request (the keep-alive's PONG, STALE); the others are returned."""
        rest = []
        for text in lines:
            if text.startswith("PONG") and self._ping_due is not None:
                self._ping_due = None
                if not self.link_ok:
                    log.info("IR transmitter on %s: answering again", self.port_name)
                self.link_ok = True
            elif text.startswith("STALE"):
                self.stats.device_stale_stops += 1
                log.warning("IR transmitter on %s: the firmware stopped the toy itself (%r): the host was quiet",
                            self.port_name, text)
            else:
                rest.append(text)
        return rest

    def _wait_for(self, accept: Callable[[str], bool], timeout_s: float) -> str | None:
        """Read lines until one satisfies ``accept`` or ``timeout_s`` passes."""
        deadline = self._clock() + timeout_s
        while True:
            for text in self._read_lines():
                if accept(text):
                    return text
                if self._background([text]):
                    self.stats.unexpected += 1
                    log.debug("IR transmitter on %s: ignoring line %r", self.port_name, text)
            if self._clock() >= deadline:
                return None

    def _read_lines(self, block: bool = True) -> list[str]:
        chunk = self._link.read(block=block)
        if chunk is None:                  # broken, not (yet) reopened
            if block:
                self._sleep(self._poll_s)
            return []
        out = []
        for raw in self._lines.feed(chunk):
            if raw is OVERLONG:
                self.stats.unexpected += 1
                log.debug("IR transmitter on %s: discarding a line over %d bytes", self.port_name, MAX_LINE_BYTES)
            else:
                out.append(raw.strip().decode("ascii", errors="replace"))
        return out
