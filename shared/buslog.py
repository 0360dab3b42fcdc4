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
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from mcap.reader import make_reader
from mcap.well_known import SchemaEncoding
from mcap.writer import CompressionType, Writer

from shared.json_schema import schema_text


class BusLogWriter:
    def __init__(self, path: str | Path):
        self._fh = open(path, "wb")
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

    def close(self) -> None:
        self._w.finish()
        self._fh.close()


def read_bus_log(path: str | Path) -> Iterator[tuple[str, bytes, int, int]]:
    """(key, payload, log_time_ns, stamp_ns) in log-time order."""
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages(log_time_order=True):
            yield channel.topic, message.data, message.log_time, message.publish_time
