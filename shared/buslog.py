"""The raw bus log: every payload as it crossed the bus, in MCAP.

Channel topic = the key expression, message encoding ``msgpack`` (the codec of
docs/bus.md; not one of MCAP's well-known message encodings, which name json and
cbor but not msgpack), schema name = the message schema, schema encoding
``jsonschema`` with the message's JSON Schema as its data (docs/schemas/, from
:mod:`shared.json_schema`), so a generic MCAP reader can describe and validate
every channel. Payloads the recorder could not decode go to channels of the
schema ``undecodable`` (a JSON Schema that promises no structure); a key gets a
channel per schema seen on it. ``log_time`` is the receive time, ``publish_time``
the source stamp of the header.

Segments: a run's bus log is ``bus.mcap``, and when its recorder was restarted
``bus-001.mcap``, ``bus-002.mcap``... in the order written (a writer never
overwrites a file). The writer is flushed every second by the recorder, so a
recorder killed mid-run leaves a segment that is complete up to its last flush
but unfinished (no summary): :func:`read_run_log` says so in one line, and
:func:`recover_bus_log` (``tandem recover``) rewrites it whole.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.well_known import SchemaEncoding
from mcap.writer import CompressionType, Writer

from shared.errors import TandemError
from shared.json_schema import schema_text

BUS_LOG = "bus.mcap"


class UnfinishedLog(TandemError):
    """A bus log segment without its summary: its recorder stopped without closing it."""


def segment(run_dir: str | Path, name: str, index: int) -> Path:
    """Segment ``index`` of a run's file ``name``: the name itself, then ``<stem>-001<suffix>``, ..."""
    first = Path(run_dir) / name
    return first if index == 0 else first.with_name(f"{first.stem}-{index:03d}{first.suffix}")


def segments(run_dir: str | Path, name: str = BUS_LOG) -> list[Path]:
    """The segments of a run's file that exist, in the order they were written."""
    out = []
    for i in itertools.count():
        path = segment(run_dir, name, i)
        if not path.exists():
            return out
        out.append(path)
    raise AssertionError("unreachable")


def next_segment_index(run_dir: str | Path, *names: str) -> int:
    """The first segment index that none of ``names`` has a file for (a restarted recorder writes there)."""
    return next(i for i in itertools.count() if not any(segment(run_dir, n, i).exists() for n in names))


class BusLogWriter:
    def __init__(self, path: str | Path):
        self._fh = open(path, "xb")                   # a new file: an existing log is never overwritten
        self._w = Writer(self._fh, compression=CompressionType.LZ4)   # zstd cost the recorder a tenth of a core
        self._w.start(profile="tandem", library="tandem recorder")
        self._channels: dict[tuple[str, str], int] = {}
        self._schemas: dict[str, int] = {}
        self.count = 0

    def write(self, key: str, schema: str, payload: bytes, log_time_ns: int, stamp_ns: int) -> None:
        """Log one payload; ``schema``: its message schema, or ``shared.json_schema.UNDECODABLE`` when it did
        not decode (a key gets one channel per schema seen on it)."""
        if (key, schema) not in self._channels:
            if schema not in self._schemas:
                self._schemas[schema] = self._w.register_schema(schema, SchemaEncoding.JSONSchema,
                                                                schema_text(schema).encode())
            self._channels[key, schema] = self._w.register_channel(key, "msgpack", self._schemas[schema])
        self._w.add_message(self._channels[key, schema], log_time=log_time_ns, data=payload,
                            publish_time=stamp_ns, sequence=self.count)
        self.count += 1

    def flush(self) -> None:
        """Write out what is buffered (the open chunk closed): a killed process loses nothing before this."""
        self._w.flush()

    def close(self) -> None:
        self._w.finish()
        self._fh.close()


def finished(path: str | Path) -> bool:
    """Does the segment end with its summary (its writer closed it)?"""
    try:
        with open(path, "rb") as fh:
            return make_reader(fh).get_summary() is not None
    except (McapError, OSError, ValueError, EOFError):
        return False


def read_bus_log(path: str | Path) -> Iterator[tuple[str, bytes, int, int]]:
    """(key, payload, log_time_ns, stamp_ns) of one segment, in log-time order; UnfinishedLog if it has no summary."""
    if not finished(path):
        raise _unfinished(path)
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages(log_time_order=True):
            yield channel.topic, message.data, message.log_time, message.publish_time


def check_run_log(run_dir: str | Path) -> list[Path]:
    """A run's bus log segments, every one finished; UnfinishedLog (one line, naming the fix) if not."""
    parts = segments(run_dir)
    if not parts:
        raise UnfinishedLog(f"{run_dir}: no bus log ({BUS_LOG})")
    for path in parts:
        if not finished(path):
            raise _unfinished(path)
    return parts


def read_run_log(run_dir: str | Path) -> Iterator[tuple[str, bytes, int, int]]:
    """A run's whole bus log: every segment's messages, segment after segment (each in log-time order)."""
    for path in check_run_log(run_dir):               # all checked before the first message
        yield from read_bus_log(path)


def read_recording(path: str | Path) -> Iterator[tuple[str, bytes, int, int]]:
    """A run folder's whole bus log (:func:`read_run_log`), or one segment file's (:func:`read_bus_log`)."""
    path = Path(path)
    return read_run_log(path) if path.is_dir() else read_bus_log(path)


def _unfinished(path: Path) -> UnfinishedLog:
    return UnfinishedLog(f"{path} is unfinished (its recorder stopped without closing it): "
                         f"`tandem recover {Path(path).parent}` repairs it")


def recover_bus_log(path: str | Path) -> tuple[int, Path]:
    """Rewrite an unfinished segment whole from the records it holds (everything up to the cut).

    The original is kept beside it as ``<name>.unfinished``. Returns (messages kept, that path).
    """
    path = Path(path)
    kept, schemas, channels = [], {}, {}
    with open(path, "rb") as fh:
        try:
            for record in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    kept.append(record)
        except (McapError, EOFError, ValueError):     # the cut: a record begun and not ended
            pass
    tmp = path.with_name(path.name + ".recovering")
    with open(tmp, "wb") as out:
        w = Writer(out, compression=CompressionType.LZ4)
        w.start(profile="tandem", library="tandem recover")
        schema_ids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in schemas.items()}
        channel_ids = {cid: w.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0))
                       for cid, c in channels.items()}
        for m in sorted(kept, key=lambda m: m.log_time):
            w.add_message(channel_ids[m.channel_id], log_time=m.log_time, data=m.data,
                          publish_time=m.publish_time, sequence=m.sequence)
        w.finish()
    original = path.with_name(path.name + ".unfinished")
    path.rename(original)
    tmp.rename(path)
    return len(kept), original
