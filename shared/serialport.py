"""A serial link that survives its device: the one reconnect policy of the IR and wheel drivers.

After an I/O error the port is closed and the link is *broken*; a port given as
a URL or device path is reopened by the next use at most every ``reconnect_s``
(``usable()``), and the driver's ``on_reopen`` resets what it knows of the
device. A port handed in already open (a test's fake) cannot be reopened: the
link stays broken.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import serial

from shared.errors import TandemError

log = logging.getLogger(__name__)
OPEN_ERRORS = (serial.SerialException, OSError, ValueError, TandemError)


class ReconnectingPort:
    def __init__(self, port: str | serial.SerialBase, opener: Callable[[str], serial.SerialBase], *, label: str,
                 reconnect_s: float = 1.0, clock: Callable[[], float] = time.monotonic,
                 on_reopen: Callable[[], None] = lambda: None):
        """``opener(url)`` opens the port (its errors propagate from here, at the first open)."""
        self.label, self.reconnect_s = label, float(reconnect_s)
        self._opener, self._clock, self._on_reopen = opener, clock, on_reopen
        if isinstance(port, str):
            self.name, self.url = port, port
            self.ser = opener(port)
        else:
            self.name, self.url = getattr(port, "port", None) or repr(port), None
            self.ser = port
        self.broken = False
        self.reconnects = 0
        self._next_reopen = 0.0

    def failed(self, what: str, exc: Exception) -> None:
        """An I/O error: close the port; it is reopened later (URL ports), or never."""
        if not self.broken:
            log.error("%s on %s: I/O error (%s): %s; %s", self.label, self.name, what, exc,
                      f"reopening every {self.reconnect_s:g} s" if self.url else "giving up")
        self.broken = True
        self._next_reopen = self._clock() + self.reconnect_s
        self.close()

    def usable(self) -> bool:
        """Open and healthy, or reopened now (then ``on_reopen`` has run)."""
        if not self.broken:
            return True
        if self.url is None or self._clock() < self._next_reopen:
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

    def close(self) -> None:
        try:
            self.ser.close()
        except (serial.SerialException, OSError) as exc:
            log.debug("%s on %s: close failed: %s", self.label, self.name, exc)
