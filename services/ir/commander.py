"""IR commander: turns a stream of desired humanoid commands into IR codes.

Pure logic, no bus and no serial port: it drives any object with
``send(code: int) -> bool`` (an :class:`~services.ir.protocol.IrTransmitter`,
or a fake in tests) and reads time only from the ``now`` it is given (or the
injected ``clock``).

Rules (docs/protocols.md §1.5):

- ``command(name)`` records the latest desired command and when it came.
  An unknown name raises :class:`~shared.ir_codes.UnknownCommandError` (a
  ``ValueError``) before anything changes; it is also counted in
  ``stats.rejected``, so the caller only needs to catch and log it.
- ``tick(now)`` (call it often, e.g. at 50 Hz) sends the desired command's
  code when it differs from the last code sent and at least ``min_gap_s`` has
  passed since the previous code went out. Robosapien keeps walking or
  turning until the next code, so an unchanged command is re-sent only to
  refresh it: IR is never acknowledged by the toy, and a lost code would
  otherwise leave it in its previous gait for good. With ``refresh_s`` > 0
  the current code goes out again ``refresh_s`` after it was last sent (the
  toy treats a repeated walk/turn/stop code as the same command). With
  ``repeats`` > 0 a new code also goes out again that many times, each
  ``min_gap_s`` after the previous one, unless a new command supersedes it
  (which is then sent at once, the gap allowing): a code lost with
  probability p stays lost with p^(1 + repeats), and a lost ``stop`` costs a
  gap instead of a refresh period of walking on.
  Commands replaced before they could be sent count as ``dropped`` (only the
  latest matters).
- Staleness: when no ``command()`` came within ``stale_s``, the desired
  command becomes ``stop`` (counted once per episode in ``stale_stops``) and
  the commander remembers that: it does not repeat the stop, and the next
  ``command()`` resumes normal operation. So the caller (the executor) must
  repeat its command faster than ``stale_s`` to keep the humanoid walking.
- A caller with staleness of its own (the IR driver's command mux, which
  knows when its sources go quiet) passes ``stale_s=None``, calls
  :meth:`IrCommander.expire` at the instant to stop, and gives each command
  the instant that stop is due (``command(name, stop_at=...)``): a code other
  than ``stop`` is then not sent within ``min_gap_s`` of that instant (a
  refresh, a repeat or a late new code would otherwise hold the stop back by
  the gap), so the stop goes out at the instant itself.
- At start the state of the humanoid is unknown, so the first tick sends
  ``stop`` (unless ``stop_at_start=False``).
- A failed send (the transmitter already retried) counts in ``errors``; the
  humanoid's state is then unknown, so the desired code is sent again at the
  next tick allowed by the gap, whatever it is.

``command`` and ``tick`` may be called from different threads; the send
itself happens outside the internal lock.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

from shared.ir_codes import CODES, IrCommand, UnknownCommandError, parse_command

log = logging.getLogger(__name__)
HOLD_S = 1e-3      # the hold before a stop instant is a millisecond longer than the gap (clocks, timers)


class Transmitter:
    """A transmitter of IR codes: ``send`` is what the commander needs and each must do; the rest is what the
    ``ir`` node asks of a serial link, no-ops for a link without them (the sim)."""

    def send(self, code: int) -> bool:
        raise NotImplementedError

    def keep_alive(self) -> None:
        """Check an idle link (called every tick)."""

    def emitted_age_s(self) -> float | None:
        """Seconds since the last code's frame ended, if the link knows (``ir/sent`` is stamped then)."""
        return None

    def status(self) -> dict[str, object]:
        """The link's counters for the service's health."""
        return {}

    def close(self) -> None:
        """Release the link."""


@dataclass
class CommanderStats:
    """Counters of one :class:`IrCommander` (monotonic, never reset)."""

    sent: int = 0         # codes the transmitter confirmed (refreshes included)
    errors: int = 0       # sends that failed
    stale_stops: int = 0  # times staleness turned a command into stop
    dropped: int = 0      # commands superseded before they could be sent
    rejected: int = 0     # unknown command names (also raised as ValueError)


class IrCommander:
    """Send-on-change IR commanding with a minimum gap and a stale-command stop."""

    def __init__(
        self,
        transmitter: Transmitter,
        min_gap_s: float = 0.2,
        stale_s: float | None = 0.5,
        clock: Callable[[], float] = time.monotonic,
        *,
        stop_at_start: bool = True,
        refresh_s: float = 0.0,
        repeats: int = 0,
    ):
        if min_gap_s < 0:
            raise ValueError(f"min_gap_s must be >= 0, got {min_gap_s}")
        if stale_s is not None and stale_s <= 0:
            raise ValueError(f"stale_s must be > 0 or None, got {stale_s}")
        self._tx = transmitter
        self.min_gap_s = float(min_gap_s)
        self.stale_s = None if stale_s is None else float(stale_s)
        if refresh_s < 0:
            raise ValueError(f"refresh_s must be >= 0, got {refresh_s}")
        self.refresh_s = float(refresh_s)
        if repeats < 0:
            raise ValueError(f"repeats must be >= 0, got {repeats}")
        self.repeats = int(repeats)
        self._repeats_left = 0
        self._clock = clock
        self.stats = CommanderStats()
        self._lock = threading.Lock()
        self._desired: IrCommand | None = IrCommand.STOP if stop_at_start else None
        self._from_caller = False          # is _desired a caller's command?
        self._last_sent: IrCommand | None = None  # None: humanoid state unknown
        self._last_attempt: float | None = None
        self._last_command: float | None = None
        self._stale = False
        self._stop_at: float | None = None      # the caller's stop instant (see expire)

    # -- inputs ---------------------------------------------------------------

    def command(self, name: str | IrCommand, now: float | None = None, stop_at: float | None = None) -> IrCommand:
        """Record the desired command (``now`` on the same clock as ``tick``); ``stop_at``: when the caller
        will :meth:`expire` it unless another command comes (no code but stop goes out within the gap of it)."""
        try:
            cmd = parse_command(name)
        except UnknownCommandError:
            with self._lock:
                self.stats.rejected += 1
            raise
        with self._lock:
            now = self._clock() if now is None else now
            if self._from_caller and self._desired != self._last_sent and cmd != self._desired:
                self.stats.dropped += 1
                log.debug("IR commander: %s superseded by %s before it was sent", self._desired, cmd)
            if self._stale:
                log.info("IR commander: commands resumed with %s", cmd)
            self._desired = cmd
            self._from_caller = True
            self._last_command = now
            self._stop_at = stop_at
            self._stale = False
        return cmd

    def expire(self) -> None:
        """The caller's commands went stale: the desired command becomes ``stop`` now (a stale stop, counted
        once per episode); the next :meth:`tick` sends it."""
        with self._lock:
            if not self._stale:
                self._go_stale()

    def tick(self, now: float | None = None) -> IrCommand | None:
        """Apply the rules once; the command whose code was sent now, or ``None``."""
        with self._lock:
            now = self._clock() if now is None else now
            self._check_stale(now)
            cmd = self._desired
            refresh = (self.refresh_s > 0 and self._last_attempt is not None
                       and now - self._last_attempt >= self.refresh_s)
            repeat = cmd == self._last_sent and self._repeats_left > 0
            if cmd is None or (cmd == self._last_sent and not refresh and not repeat):
                return None
            if self._last_attempt is not None and now - self._last_attempt < self.min_gap_s:
                return None
            if cmd != IrCommand.STOP and self._stop_at is not None and now + self.min_gap_s > self._stop_at - HOLD_S:
                return None                        # it would hold back the stop due at _stop_at
            self._last_attempt = now
            if repeat:
                self._repeats_left -= 1
            elif cmd != self._last_sent:           # a new code: its repeats follow (a refresh has none)
                self._repeats_left = self.repeats
        ok = self._send(cmd)
        with self._lock:
            if ok:
                self.stats.sent += 1
                self._last_sent = cmd
            else:
                self.stats.errors += 1
                self._last_sent = None
        if ok:
            log.debug("IR commander: sent %s (0x%02X)", cmd, CODES[cmd])
            return cmd
        return None

    def shutdown(self) -> bool:
        """Send ``stop`` now (the transmitter still honours its own gap); for process exit."""
        with self._lock:
            self._desired = IrCommand.STOP
            self._from_caller = False
        ok = self._send(IrCommand.STOP)
        with self._lock:
            if ok:
                self.stats.sent += 1
                self._last_sent = IrCommand.STOP
            else:
                self.stats.errors += 1
                self._last_sent = None
            self._last_attempt = self._clock()
        return ok

    # -- state ------------------------------------------------------------------

    @property
    def desired(self) -> IrCommand | None:
        return self._desired

    @property
    def last_sent(self) -> IrCommand | None:
        """The last code confirmed on the wire; ``None`` when unknown (start, failure)."""
        return self._last_sent

    @property
    def stale(self) -> bool:
        """True once staleness forced a stop, until the next ``command()``."""
        return self._stale

    def status(self) -> dict[str, object]:
        """A plain dict for a status message: state names and counters."""
        with self._lock:
            return {
                "desired": None if self._desired is None else str(self._desired),
                "last_sent": None if self._last_sent is None else str(self._last_sent),
                "stale": self._stale,
                **asdict(self.stats),
            }

    # -- internals ----------------------------------------------------------------

    def _check_stale(self, now: float) -> None:
        if self._stale or self.stale_s is None:
            return
        if self._last_command is not None and now - self._last_command <= self.stale_s:
            return
        if self._last_command is None:
            return  # nothing was ever commanded: the start-up stop (if any) covers it
        self._go_stale()

    def _go_stale(self) -> None:
        self._stale = True
        self._stop_at = None
        if self._desired != IrCommand.STOP:
            if self._from_caller and self._desired != self._last_sent:
                self.stats.dropped += 1
            self.stats.stale_stops += 1
            log.warning("IR commander: commands went stale, stopping the humanoid")
        self._desired = IrCommand.STOP
        self._from_caller = False

    def _send(self, cmd: IrCommand) -> bool:
        try:
            return bool(self._tx.send(CODES[cmd]))
        except Exception:  # a transmitter must not raise; if one does, count it, never crash
            log.exception("IR commander: transmitter raised while sending %s", cmd)
            return False
