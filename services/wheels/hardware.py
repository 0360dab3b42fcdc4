"""Karel's motor microcontroller over a serial line: the ``hardware`` wheels driver.

:class:`SerialWheels` speaks the protocol of :mod:`services.wheels.protocol`
(docs/protocols.md §2). It has no bus and no thread of its own; the wheels
service calls, from its loop:

- ``set_speeds(right_radps, left_radps)`` for each wheel command (wheel
  angular speeds, rad/s, positive drives Karel forward);
- ``tick()`` often (>= 10 Hz, ``poll_rate_hz``): the keep-alive and the watchdog.
  The board hears a line at least every ``keepalive_s`` (200 ms): when
  nothing was written for that long, the current set points go out again
  (zeros once stopped), so the board's own 500 ms watchdog never fires while
  the host lives, with a margin of one lost line and 100 ms of latency
  (docs/protocols.md §2.3). When ``set_speeds`` has not been called for
  ``cmd_timeout_s`` with a moving set point, it sends zero speeds itself
  (the backstop behind the service's command mux); zeros commanded by the
  service are its stop, and only repeated, never timed out again;
- the board going silent (no report for ``silence_s``) is counted in
  ``silences`` and reported (``stream_ok`` false in :meth:`status`);
- ``poll(now_ns)`` often (>= 50 Hz): the encoder reports received since the
  last call, as :class:`EncoderSample` ``(stamp_ns, right_ticks, left_ticks)``
  with unwrapped cumulative tick counts. ``stamp_ns`` is the instant the MCU
  sampled the counters, on the host clock (``host_clock_ns``, by default
  ``time.time_ns``, the bus clock; strictly increasing), or with
  ``stamps="mcu"`` the unwrapped MCU timer in ns. ``poll`` also runs
  ``tick()``, so a loop that polls gets the watchdog for free;
- ``close()`` at exit: sends zeros and closes the port.

Failure behaviour: a port that cannot be opened, or (with
``ready_timeout_s``) a device that sends no encoder report in time, raises
:class:`WheelsDeviceError` naming the port. After that nothing raises: I/O
errors, bad lines, ``ERR`` lines and MCU resets are counted in
:attr:`SerialWheels.stats` and logged. A port that fails (USB cable pulled)
is closed and reopened every ``reconnect_s`` by later calls; once back,
zeros are sent first. An MCU reset (``HELLO`` line, or its timer jumping
against the host clock) does not make the cumulative counts jump: counting
continues from the last values.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Literal, NamedTuple

import serial

from services.wheels.protocol import DeviceError, EncoderReport, Hello, SpeedEncoder, Unwrap32, WheelsParser
from shared.config import checked
from shared.errors import TandemError
from shared.models import KarelModel
from shared.serialport import IO_ERRORS, ReconnectingPort

log = logging.getLogger(__name__)

DEFAULT_BAUD = 115200
RESET_TOLERANCE_US = 1_000_000  # MCU time ahead of host time by more than this -> MCU reset


class WheelsDeviceError(TandemError):
    """The motor MCU cannot be used (port missing, no encoder stream); names the port."""

    def __init__(self, port: str, message: str):
        super().__init__(f"wheel MCU on {port}: {message}")
        self.port = port


class EncoderSample(NamedTuple):
    """One encoder report: sampling instant (ns; host or MCU clock) and cumulative ticks."""
    stamp_ns: int
    right_ticks: int
    left_ticks: int


@dataclass
class WheelsStats:
    """Counters of one :class:`SerialWheels` (monotonic); parser and encoder have their own."""
    commands: int = 0        # S lines written for set_speeds
    watchdog_stops: int = 0  # times moving commands went stale (cmd_timeout_s) and zeros were sent
    keepalives: int = 0      # S lines repeated because nothing was written for keepalive_s (or the watchdog's)
    silences: int = 0        # times the encoder stream stopped for silence_s (a silent or hung board)
    samples: int = 0         # encoder reports delivered by poll()
    mcu_errors: int = 0      # ERR lines from the MCU
    mcu_resets: int = 0      # MCU reboots seen (HELLO or timer jump)
    unexpected: int = 0      # well-formed lines the MCU should not send
    io_errors: int = 0       # serial exceptions
    reconnects: int = 0      # successful reopenings after an I/O error


def _open(url: str, baud: int) -> serial.SerialBase:
    ser = serial.serial_for_url(url, baudrate=baud, timeout=0, write_timeout=0.2)
    try:
        ser.reset_input_buffer()  # reports buffered before we opened are stale
    except IO_ERRORS:
        pass
    return ser


class SerialWheels:
    """The motor MCU driver; see the module docstring."""

    def __init__(
        self,
        port: str | serial.SerialBase,
        model: KarelModel,
        cmd_timeout_s: float = 0.45,
        *,
        baud: int = DEFAULT_BAUD,
        keepalive_s: float = 0.2,
        ready_timeout_s: float | None = 3.0,
        clock_drift_ppm: float = 1000.0,
        stamps: Literal["host", "mcu"] = "host",
        reconnect_s: float = 1.0,
        silence_s: float = 0.2,
        clock: Callable[[], float] = time.monotonic,
        host_clock_ns: Callable[[], int] = time.time_ns,
    ):
        checked(model, "model.karel")          # its declared ranges (ConfigError naming the key)
        if cmd_timeout_s <= 0 or keepalive_s <= 0:
            raise ValueError("cmd_timeout_s and keepalive_s must be positive")
        if stamps not in ("host", "mcu"):
            raise ValueError(f"stamps must be 'host' or 'mcu', got {stamps!r}")
        self.stamps = stamps
        self.model = model
        self.cmd_timeout_s = float(cmd_timeout_s)
        self.keepalive_s = float(keepalive_s)
        self.silence_s = float(silence_s)
        self._drift = float(clock_drift_ppm) * 1e-6
        self._clock = clock
        self._host_ns = host_clock_ns
        self.encoder = SpeedEncoder(model.max_wheel_speed_radps)
        self.parser = WheelsParser()
        self.stats = WheelsStats()
        self.firmware: str | None = None
        self.last_error: str | None = None
        self._lock = threading.RLock()
        self._closed = False
        self._last_cmd: float | None = None
        self._last_write = self._clock()
        self._stale = True
        self._silent = False
        self._commanded = (0.0, 0.0)
        self._time = Unwrap32(signed=False)
        self._right = Unwrap32(signed=True)
        self._left = Unwrap32(signed=True)
        self._time_shift_us = 0
        self._last_report_host_ns: int | None = None
        self._last_report_mono: float | None = None
        self._reset_pending = False
        self._offset_ns: int | None = None
        self._offset_mcu_ns = 0
        self._pending: list[EncoderSample] = []   # stamped with unwrapped MCU time
        self._last_out_ns: int | None = None
        # the port failed: reopened every reconnect_s (URL ports only); the MCU's state is then unknown
        try:
            self._link = ReconnectingPort(port, lambda url: _open(url, baud), label="wheel MCU",
                                          reconnect_s=reconnect_s, clock=clock, on_reopen=self._reopened,
                                          on_error=self._io_error)
        except (*IO_ERRORS, ValueError) as exc:
            raise WheelsDeviceError(str(port), f"cannot open the port ({exc}); is the MCU plugged in?") from None
        if not isinstance(port, str):
            port.timeout = 0
        self.port_name = self._link.name
        self._opened = self._clock()
        self._send_zeros(self._opened)
        if ready_timeout_s is not None:
            self._wait_ready(ready_timeout_s)

    # -- commands ---------------------------------------------------------------

    def set_speeds(self, right_radps: float, left_radps: float, now: float | None = None) -> tuple[float, float]:
        """Command wheel speeds (rad/s); returns the speeds sent after the limit."""
        with self._lock:
            now = self._clock() if now is None else now
            r, l = self.encoder.limit(right_radps, left_radps)
            if self._write(self.encoder.encode(r, l), now):
                self.stats.commands += 1
            if self._stale and self._last_cmd is not None:
                log.info("wheel MCU on %s: commands resumed", self.port_name)
            self._last_cmd = now
            self._stale = False
            self._commanded = (r, l)
            return r, l

    def tick(self, now: float | None = None) -> bool:
        """The watchdog and the keep-alive; ``True`` when it wrote a line now."""
        with self._lock:
            if self._closed:
                return False
            now = self._clock() if now is None else now
            self._check_stream(now)
            moving = self._commanded != (0.0, 0.0)
            if not self._stale and moving and now - self._last_cmd > self.cmd_timeout_s:
                self._stale = True
                self.stats.watchdog_stops += 1
                log.warning("wheel MCU on %s: no wheel command for %.2f s, stopping",
                            self.port_name, self.cmd_timeout_s)
            elif now - self._last_write < self.keepalive_s:
                return False
            self._write(self.encoder.encode(*self.commanded), now)
            self.stats.keepalives += 1
            return True

    def close(self) -> None:
        """Send zero speeds and close the port (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._send_zeros(self._clock(), flush=True)
            self._closed = True
            self._link.close()

    def __enter__(self) -> SerialWheels:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- encoder stream -----------------------------------------------------------

    def poll(self, now_ns: int | None = None) -> list[EncoderSample]:
        """Encoder samples received since the last call (never blocks, never raises).

        ``now_ns``: the host time of this poll on the ``host_clock_ns`` clock
        (the arrival time of the bytes read now); by default ``host_clock_ns()``.
        """
        with self._lock:
            if self._closed:
                return []
            self._read(now_ns)
            self.tick()                  # after the read: the stream check sees what had arrived
            raw, self._pending = self._pending, []
            if self.stamps == "mcu":
                return raw
            out = []
            for s in raw:
                stamp = self.host_stamp_ns(s.stamp_ns)
                if self._last_out_ns is not None and stamp <= self._last_out_ns:
                    stamp = self._last_out_ns + 1  # the offset estimate dropped: keep stamps increasing
                self._last_out_ns = stamp
                out.append(s._replace(stamp_ns=stamp))
            return out

    def host_stamp_ns(self, mcu_stamp_ns: int) -> int:
        """An unwrapped MCU stamp (``stamps="mcu"``) on the host clock ``host_clock_ns``.

        The offset is the smallest (arrival - MCU time) seen, relaxed by
        ``clock_drift_ppm`` so it follows the two clocks' drift: the stamp is
        the MCU's sampling instant plus the minimum transport latency.
        """
        off = self._offset_ns
        if off is None:
            return self._host_ns()
        return mcu_stamp_ns + off

    @property
    def commanded(self) -> tuple[float, float]:
        """The last (right, left) speeds sent by ``set_speeds`` (rad/s; zeros when stale)."""
        return (0.0, 0.0) if self._stale else self._commanded

    @property
    def stale(self) -> bool:
        return self._stale

    def stream_age_s(self, now: float | None = None) -> float:
        """Seconds since the last encoder report (``inf`` before the first)."""
        if self._last_report_mono is None:
            return float("inf")
        return (self._clock() if now is None else now) - self._last_report_mono

    def status(self) -> dict[str, object]:
        """Counters of the driver, the parser and the encoder, as one flat dict (the wheels service's health).

        The driver's ``watchdog_stops`` is ``driver_watchdog_stops`` here: the service counts its own."""
        with self._lock:
            stats = asdict(self.stats)
            stats["driver_watchdog_stops"] = stats.pop("watchdog_stops")
            age = self.stream_age_s()
            return {**stats,
                    **{f"parser_{k}": v for k, v in asdict(self.parser.stats).items()},
                    **{f"encoder_{k}": v for k, v in asdict(self.encoder.stats).items()},
                    "stale": self._stale, "firmware": self.firmware, "last_error": self.last_error,
                    "stream_ok": not self._silent, "stream_age_s": None if age == float("inf") else age}

    # -- internals ----------------------------------------------------------------

    def _wait_ready(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            self._read(None)
            if self._pending:
                log.info("wheel MCU on %s: encoder stream up (firmware %r)", self.port_name, self.firmware)
                return
            if time.monotonic() >= deadline:
                self.close()
                raise WheelsDeviceError(
                    self.port_name,
                    f"no encoder report ('E ...') within {timeout_s:g} s; wrong port, baud or firmware?")
            time.sleep(0.005)

    def _io_error(self) -> None:
        self.stats.io_errors += 1

    def _check_stream(self, now: float) -> None:
        """Report a board whose encoder stream stopped for ``silence_s`` (once per silence) and its return."""
        last = self._opened if self._last_report_mono is None else self._last_report_mono
        silent = now - last > self.silence_s
        if silent and not self._silent:
            self.stats.silences += 1
            log.warning("wheel MCU on %s: no encoder report for %.2f s (board silent, hung or unplugged?)",
                        self.port_name, now - last)
        elif self._silent and not silent:
            log.info("wheel MCU on %s: encoder reports are back", self.port_name)
        self._silent = silent

    def _reopened(self) -> None:
        """The port is back, the MCU's state unknown: zeros first, a new baseline for the counts."""
        self.stats.reconnects = self._link.reconnects
        self.parser.reset()
        self._reset_pending = self._last_report_host_ns is not None
        self._send_zeros(self._clock())

    def _send_zeros(self, now: float, flush: bool = False) -> None:
        self._write(self.encoder.encode(0.0, 0.0), now, flush)

    def _write(self, line: bytes, now: float, flush: bool = False) -> bool:
        self._last_write = now      # a failed write counts too: the keep-alive is for the board, not the link
        return not self._closed and self._link.write(line, flush=flush)

    def _read(self, host_ns: int | None) -> None:
        data = None if self._closed else self._link.read(block=False)
        if not data:
            return
        host_ns = self._host_ns() if host_ns is None else host_ns
        mono = self._clock()
        for msg in self.parser.feed(data):
            if isinstance(msg, EncoderReport):
                self._report(msg, host_ns, mono)
            elif isinstance(msg, Hello):
                self.firmware = msg.firmware
                log.info("wheel MCU on %s: HELLO %r", self.port_name, msg.firmware)
                if self._last_report_host_ns is not None:
                    self._reset_pending = True
            elif isinstance(msg, DeviceError):
                self.stats.mcu_errors += 1
                self.last_error = msg.reason
                if self.stats.mcu_errors <= 10 or self.stats.mcu_errors % 100 == 0:
                    log.warning("wheel MCU on %s: ERR %s (%d so far)",
                                self.port_name, msg.reason, self.stats.mcu_errors)
            else:
                self.stats.unexpected += 1

    def _report(self, msg: EncoderReport, host_ns: int, mono: float) -> None:
        if self._last_report_host_ns is not None:
            host_dt_us = max(0, (host_ns - self._last_report_host_ns) // 1000)
            if not self._reset_pending and self._time.delta(msg.mcu_time_us) > host_dt_us + RESET_TOLERANCE_US:
                self._reset_pending = True
                log.warning("wheel MCU on %s: MCU timer jumped, assuming the MCU reset", self.port_name)
            if self._reset_pending:
                self._reset_pending = False
                self.stats.mcu_resets += 1
                self._time.rebase()
                self._right.rebase()
                self._left.rebase()
                self._time_shift_us += max(1, host_dt_us)
        t_us = self._time.update(msg.mcu_time_us) + self._time_shift_us
        sample = EncoderSample(t_us * 1000, self._right.update(msg.right_count), self._left.update(msg.left_count))
        self._last_report_host_ns = host_ns
        self._last_report_mono = mono
        self._track_offset(host_ns, sample.stamp_ns)
        self.stats.samples += 1
        self._pending.append(sample)

    def _track_offset(self, host_ns: int, mcu_ns: int) -> None:
        sample_off = host_ns - mcu_ns
        if self._offset_ns is None:
            self._offset_ns = sample_off
        else:  # integers: host stamps are ~1.7e18 ns, beyond float64's exact range
            relaxed = self._offset_ns + int(self._drift * max(0, mcu_ns - self._offset_mcu_ns))
            self._offset_ns = min(sample_off, relaxed)
        self._offset_mcu_ns = mcu_ns
