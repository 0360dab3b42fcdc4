"""Playback: one driver's recorded stream, re-published on the live clock (a driver's ``replay`` backend).

A driver (camera, wheels, ir) with ``backend = "replay"`` runs a :class:`PlaybackNode`
in place of its device: it reads the recording named by its ``[services.<driver>.replay]``
section (:class:`ReplaySettings`): a run folder, whose bus log segments are read in
order, or one bus log file (``bus.mcap``), with the reader ``tandem replay`` uses
(:func:`shared.buslog.read_recording`); and it re-publishes the driver's own topic only
(camera: ``image``; wheels: ``ticks``; ir: ``ir_sent``) with the recorded bodies, at the
recorded pace (the recorder's receive times). What else the recording holds is not
published: the rest of the system runs live around it.

Re-stamped onto the live clock: each pass over the recording shifts every message by one
offset D = (the live clock when the pass starts) − (the log time of its first message):
a message is published at its log time + D with its stamp + D (:class:`Pace`). So the
intervals between messages and each message's age on arrival (the camera's latency) are
the recorded ones, and a live chain takes the messages as fresh: the services drop a
message stamped more than 2 s ahead of their clock, and the estimators treat an old stamp
as stale (older than their history, or before the previous wheel sample), so the recorded
stamps themselves would be useless there. (``tandem replay`` keeps the stamps: it replays
a whole run through estimators that see nothing else.)

With ``loop = true`` a new pass (a new D) starts one recorded mean interval after the last
message; the wheels' cumulative counts then jump back, which Karel's EKF drops and counts
as an encoder jump. Without it the node goes quiet after the last message (``ended`` in its
health). A recording that is missing, unfinished or unreadable, or that holds none of the
driver's messages, is a one-line :class:`~shared.errors.ConfigError` at start.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shared import codec
from shared.errors import ConfigError, DecodeError, TandemError
from shared.node import Node
from shared.topics import Topic

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReplaySettings:
    """``[services.<driver>.replay]``: what the driver's ``replay`` backend re-publishes."""
    recording: str = ""      # a run folder (recordings/<run-id>) or one bus log file (its bus.mcap)
    loop: bool = False       # after the last message, start again from the first (re-stamped anew)

    def require(self, backend: str) -> None:
        """For a driver config's ``validate()``: the replay backend needs a recording."""
        if backend == "replay" and not self.recording.strip():
            raise ValueError("replay.recording must name a run folder or its bus.mcap for the replay backend")


@dataclass(frozen=True)
class Pace:
    """Recorded instants onto a live clock: the recorded ``log0_ns`` is the live ``live0_ns``, and the rest keep
    their recorded intervals divided by ``speed``."""
    log0_ns: int
    live0_ns: int
    speed: float = 1.0

    def at(self, recorded_ns: int) -> int:
        """The live instant of a recorded one (a log time, or a stamp)."""
        return self.live0_ns + round((recorded_ns - self.log0_ns) / self.speed)


Recorded = tuple[str, bytes, int, int]      # key, payload, log time ns, stamp ns (shared.buslog)


class PlaybackNode(Node):
    """The driver ``name``'s recorded ``topic`` re-published, re-stamped onto the node's clock; see the module."""

    def __init__(self, name: str, topic: Topic, cfg: ReplaySettings):
        super().__init__(name)
        self.topic, self.cfg = topic, cfg
        self.out = self.publisher(topic)
        self.pace: Pace | None = None
        self.passes = 0
        self.ended = False
        self._first_log = self._last_log = 0
        self._in_pass = 0
        self._messages, self._next = self._open()

    def _open(self) -> tuple[Iterator[Recorded], Recorded]:
        """The recording's messages of the topic from its first one (ConfigError: none, or no recording)."""
        # imported here: every driver's config imports this module, and the MCAP reader would add a sixth to
        # every driver's start (and restart)
        from shared.buslog import read_recording
        path, where = Path(self.cfg.recording), f"services.{self.name}.replay.recording"
        if not path.exists():
            raise ConfigError(f"{where}: {path}: no such run folder or bus log")
        suffix = "/" + self.topic.path            # the recording's namespace may be another one
        try:
            messages = (m for m in read_recording(path) if m[0].endswith(suffix))
            first = next(messages, None)
        except (TandemError, OSError, ValueError, EOFError) as exc:      # unfinished, unreadable, not MCAP
            raise ConfigError(f"{where}: {path}: cannot read it: {exc}") from None
        if first is None:
            raise ConfigError(f"{where}: {path} holds no {self.topic.path} messages: nothing for the {self.name} "
                              f"to replay")
        return messages, first

    def start(self) -> None:
        self._begin(self.now_ns())

    def _begin(self, live0_ns: int) -> None:
        self.pace = Pace(self._next[2], live0_ns)
        self._first_log, self._in_pass = self._next[2], 0
        self._schedule()

    def _schedule(self) -> None:
        assert self.pace is not None
        self.after((self.pace.at(self._next[2]) - self.now_ns()) * 1e-9, self._emit)

    def _emit(self) -> None:
        assert self.pace is not None
        _key, payload, log_ns, _stamp = self._next
        self.passes += self._in_pass == 0
        try:
            msg = codec.decode_as(payload, self.topic.type)
        except DecodeError:
            self.count("undecodable")            # the recorder logs what did not decode too: skipped
        else:
            self.out.put(dataclasses.replace(msg, stamp_ns=self.pace.at(msg.stamp_ns)))
            self.count("replayed")
        self._last_log, self._in_pass = log_ns, self._in_pass + 1
        try:
            nxt = next(self._messages, None)
        except (TandemError, OSError, ValueError, EOFError) as exc:      # a segment that went bad meanwhile
            log.error("%s: the recording stopped reading: %s", self.name, exc)
            nxt = None
        if nxt is not None:
            self._next = nxt
            self._schedule()
            return
        if not self.cfg.loop:
            self.ended = True
            log.info("%s: the recording %s ended after %d messages", self.name, self.cfg.recording, self._in_pass)
            return
        gap_ns = (self._last_log - self._first_log) // max(1, self._in_pass - 1)   # one mean interval
        self._messages, self._next = self._open()
        self._begin(self.pace.at(self._last_log) + gap_ns)

    def health(self) -> dict[str, Any]:
        return {"recording": self.cfg.recording, "passes": self.passes, "ended": self.ended,
                "position_s": (self._last_log - self._first_log) * 1e-9 if self._in_pass else 0.0}
