"""A serial link that survives its device: the one reconnect policy, I/O error set and line framing of the IR
and wheel drivers.

After an I/O error the port is closed and the link is *broken*; a port given as
a URL or device path is reopened by the next use at most every ``reconnect_s``
(``usable()``; ``reopen_now=True`` skips the wait, for a write that must not be
lost), and the driver's ``on_reopen`` resets what it knows of the device. A
port handed in already open (a test's fake) cannot be reopened: the link stays
broken.

An I/O error is any of :data:`IO_ERRORS`: pyserial's ``SerialException``, an
``OSError``, and ``termios.error``, which a hung-up tty raises from
``flush()`` (``tcdrain``) and which is neither of the other two.

:class:`LineSplitter` cuts the byte stream into lines the same way for both
protocols (docs/protocols.md): a line is at most ``max_bytes`` bytes counted
*with* its LF (and a CR before it), whatever chunks the bytes came in.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import serial

from shared.errors import TandemError

try:
    import termios
    IO_ERRORS: tuple[type[BaseException], ...] = (serial.SerialException, OSError, termios.error)
except ImportError:  # not POSIX
    IO_ERRORS = (serial.SerialException, OSError)

log = logging.getLogger(__name__)
OPEN_ERRORS = (*IO_ERRORS, ValueError, TandemError)
OVERLONG = None   # an item of LineSplitter.feed: a line over the limit was discarded


class LineSplitter:
    """Bytes in any chunking -> lines (bytes, without CR/LF; blank lines skipped) and :data:`OVERLONG` items."""

    def __init__(self, max_bytes: int):
        self.max_bytes = max_bytes
        self._buf = bytearray()
        self._discarding = False   # inside an overlong line, until its LF

    def reset(self) -> None:
        self._buf.clear()
        self._discarding = False

    def feed(self, data: bytes) -> list[bytes | None]:
        out: list[bytes | None] = []
        self._buf += data
        while (i := self._buf.find(b"\n")) >= 0:
            line = bytes(self._buf[:i])
            del self._buf[: i + 1]
            if self._discarding:
                self._discarding = False
            elif i + 1 > self.max_bytes:
                out.append(OVERLONG)
            elif line.removesuffix(b"\r").strip():
                out.append(line.removesuffix(b"\r"))
        if len(self._buf) >= self.max_bytes:      # no room left for the LF: over the limit already
            if not self._discarding:
                out.append(OVERLONG)
            self._discarding = True
            self._buf.clear()
        return out


class ReconnectingPort:
    def __init__(self, port: str | serial.SerialBase, opener: Callable[[str], serial.SerialBase], *, label: str,
                 reconnect_s: float = 1.0, clock: Callable[[], float] = time.monotonic,
                 on_reopen: Callable[[], None] = lambda: None, on_error: Callable[[], None] = lambda: None):
        """``opener(url)`` opens the port (its errors propagate from here, at the first open); ``on_error()``
        is called for every I/O error (the driver's counter)."""
        self.label, self.reconnect_s = label, float(reconnect_s)
        self._opener, self._clock, self._on_reopen, self._on_error = opener, clock, on_reopen, on_error
        if isinstance(port, str):
            self.name, self.url = port, port
            self.ser = opener(port)
        else:
            self.name, self.url = getattr(port, "port", None) or repr(port), None
            self.ser = port
        self.broken = False
        self.reconnects = 0
        self._next_reopen = 0.0

    def failed(self, what: str, exc: BaseException) -> None:
        """An I/O error: close the port; it is reopened later (URL ports), or never."""
        self._on_error()
        if not self.broken:
            log.error("%s on %s: I/O error (%s): %s; %s", self.label, self.name, what, exc,
                      f"reopening every {self.reconnect_s:g} s" if self.url else "giving up")
        self.broken = True
        self._next_reopen = self._clock() + self.reconnect_s
        self.close()

    def usable(self, reopen_now: bool = False) -> bool:
        """Open and healthy, or reopened now (then ``on_reopen`` has run)."""
        if not self.broken:
            return True
        if self.url is None or (self._clock() < self._next_reopen and not reopen_now):
            return False
        self._next_reopen = self._clock() + self.reconnect_s
        try:
            self.ser = self._opener(self.url)
        except OPEN_ERRORS as exc:
            log.debug("%s on %s: reopen failed: %s", self.label, self.name, exc)
            return False
        self.broken = False
        self.reconnects += 1
        log.warning("%s on %s: port reopened (%d reconnects)", self.label, self.name, self.reconnects)
        self._on_reopen()
        return True

    def write(self, data: bytes, *, flush: bool = False, reopen_now: bool = False) -> bool:
        """Write (and flush); ``False`` when the link is broken or the write failed (then it is broken)."""
        if not self.usable(reopen_now):
            return False
        try:
            self.ser.write(data)
            if flush:
                self.ser.flush()
            return True
        except IO_ERRORS as exc:
            self.failed("write", exc)
            return False

    def read(self, *, block: bool = True) -> bytes | None:
        """What has arrived (``block``: wait up to the port's timeout for one byte); ``None`` when broken."""
        if not self.usable():
            return None
        try:
            ser = self.ser
            n = ser.in_waiting
            if not n and not block:
                return b""
            return ser.read(max(1, n))
        except IO_ERRORS as exc:
            self.failed("read", exc)
            return None

    def close(self) -> None:
        try:
            self.ser.close()
        except IO_ERRORS as exc:
            log.debug("%s on %s: close failed: %s", self.label, self.name, exc)
