"""The one codec of the bus: msgpack maps with a versioned header.

``encode`` builds a payload; ``decode`` validates it against
:data:`shared.messages.SCHEMAS` and raises :class:`DecodeError` (only that) on
anything wrong: truncated bytes, a wrong version, a missing or mistyped field,
a value outside its field's enumeration, a NaN or infinite float. Arrays travel
as raw little-endian bytes with dtype and shape, never as lists.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from functools import cache
from typing import Any, TypeVar

import msgpack
import numpy as np

from shared.errors import DecodeError
from shared.messages import HEADER, MESSAGES, SCHEMAS, VERSION, Msg, Spec

M = TypeVar("M", bound=Msg)

#: the array dtypes a reader accepts (a writer sends <f8 for floats, <i8 for integers, |u1 for bytes)
DTYPES = ("<f8", "<f4", "<i4", "<i8", "|u1", "<u2")
_ARRAY = re.compile(r"array\[([0-9*,]+)\]")


@cache
def array_shape(kind: str) -> tuple[int | None, ...] | None:
    """The shape of an ``array[...]`` kind (None for a ``*`` axis); None for other kinds."""
    m = _ARRAY.fullmatch(kind)
    return None if m is None else tuple(None if w == "*" else int(w) for w in m.group(1).split(","))


@dataclass
class Message:
    schema: str
    stamp_ns: int
    frame: str
    seq: int
    body: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> Any:
        return self.body[name]

    def get(self, name: str, default: Any = None) -> Any:
        return self.body.get(name, default)


def _pack_value(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        if arr.dtype.kind == "f":
            arr = arr.astype("<f8", copy=False)
        elif arr.dtype.kind in "iu" and arr.dtype.itemsize > 1:
            arr = arr.astype("<i8", copy=False)
        return {"dtype": arr.dtype.str, "shape": list(arr.shape), "data": arr.tobytes()}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _pack_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_pack_value(v) for v in value]
    return value


def encode(schema: str, body: dict[str, Any], stamp_ns: int, frame: str = "", seq: int = 0) -> bytes:
    """Pack a message. ``body`` may hold numpy arrays and scalars."""
    if schema not in SCHEMAS:
        raise ValueError(f"unknown schema {schema!r}")
    return msgpack.packb(
        {"v": VERSION, "schema": schema, "stamp_ns": int(stamp_ns), "frame": frame, "seq": int(seq),
         "body": _pack_value(body)},
        use_bin_type=True,
    )


_NP_DTYPES = {d: np.dtype(d) for d in DTYPES}
#: the largest payload any schema allows
LARGEST = max(cls.MAX_BYTES for cls in MESSAGES.values())


_ARRAY_KEYS = frozenset(("dtype", "shape", "data"))


def _unpack_array(value: Any, want: tuple[int | None, ...], kind: str, where: str) -> np.ndarray:
    if not isinstance(value, dict) or value.keys() != _ARRAY_KEYS:
        raise DecodeError(f"{where}: expected an array map with dtype, shape, data")
    dtype, shape, data = value["dtype"], value["shape"], value["data"]
    if dtype not in DTYPES or not isinstance(shape, list) or not isinstance(data, bytes):
        raise DecodeError(f"{where}: bad array header dtype={dtype!r} shape={shape!r}")
    if not all(type(n) is int and n >= 0 for n in shape):          # (msgpack gives plain ints, never bools)
        raise DecodeError(f"{where}: bad array shape {shape!r}")
    if len(want) != len(shape) or any(w is not None and w != n for w, n in zip(want, shape)):
        raise DecodeError(f"{where}: shape {shape} does not match {kind}")
    dt = _NP_DTYPES[dtype]
    if dt.itemsize * math.prod(shape) != len(data):
        raise DecodeError(f"{where}: {len(data)} bytes do not fill shape {shape} of {dtype}")
    arr = np.frombuffer(data, dtype=dt).reshape(shape)
    if dt.kind == "f" and not (all(map(math.isfinite, arr.ravel().tolist())) if arr.size <= 32
                               else np.isfinite(arr).all()):          # small arrays: Python is faster
        raise DecodeError(f"{where}: array holds NaN or infinity")
    return arr


def _check(value: Any, spec: Spec, where: str) -> Any:
    value = _check_kind(value, spec.kind, where)
    if spec.minimum is not None and value < spec.minimum:
        raise DecodeError(f"{where}: {value!r} is below {spec.minimum}")
    if spec.maximum is not None:
        big = _largest(value) if isinstance(value, np.ndarray) else value
        if big > spec.maximum:
            raise DecodeError(f"{where}: {big!r} is beyond {spec.maximum:g}")
    if spec.max_rows is not None and len(value) > spec.max_rows:
        raise DecodeError(f"{where}: {len(value)} rows, beyond {spec.max_rows}")
    if spec.enum:
        items = value if spec.kind == "list[str]" else [value]
        bad = [v for v in items if v not in spec.enum]
        if bad:
            raise DecodeError(f"{where}: {bad[0]!r} is not one of {', '.join(map(repr, spec.enum))}")
    return value


def _largest(arr: np.ndarray) -> float:
    """The largest magnitude in an array (0 for none); a small float array's in Python, which is faster."""
    if arr.dtype.kind == "f" and arr.size <= 32:
        return max(map(abs, arr.ravel().tolist()), default=0.0)
    return float(np.abs(arr).max(initial=0.0))


_KINDS = {"str": str, "bool": bool, "bytes": bytes, "map": dict}


def _check_kind(value: Any, kind: str, where: str) -> Any:
    shape = array_shape(kind)
    if shape is not None:
        return _unpack_array(value, shape, kind, where)
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise DecodeError(f"{where}: expected float, got {type(value).__name__}")
        if not math.isfinite(value):
            raise DecodeError(f"{where}: not a finite number")
        return float(value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise DecodeError(f"{where}: expected int, got {type(value).__name__}")
        return value
    if kind in _KINDS:
        if not isinstance(value, _KINDS[kind]):
            raise DecodeError(f"{where}: expected {kind}, got {type(value).__name__}")
        return value
    if kind == "list[str]":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise DecodeError(f"{where}: expected a list of str")
        return value
    if kind == "any":
        return value
    raise DecodeError(f"{where}: schema uses unknown kind {kind!r}")


def decode(payload: bytes | bytearray | memoryview, expect: str | None = None) -> Message:
    """Unpack and validate a payload; raise DecodeError on anything wrong (a payload larger than its schema's
    ``MAX_BYTES`` among them: larger than any schema's, it is not even unpacked)."""
    if len(payload) > LARGEST:
        raise DecodeError(f"a payload of {len(payload)} bytes, beyond the largest of any schema ({LARGEST})")
    try:
        raw = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several types: normalize to one
        raise DecodeError(f"not a msgpack payload: {exc}") from None
    if not isinstance(raw, dict):
        raise DecodeError("payload is not a map")
    if raw.get("v") != VERSION:
        raise DecodeError(f"unsupported version {raw.get('v')!r} (this build speaks {VERSION})")
    schema = raw.get("schema")
    if schema not in SCHEMAS:
        raise DecodeError(f"unknown schema {schema!r}")
    if expect is not None and schema != expect:
        raise DecodeError(f"expected schema {expect!r}, got {schema!r}")
    if len(payload) > MESSAGES[schema].MAX_BYTES:
        raise DecodeError(f"a {schema} payload of {len(payload)} bytes, beyond its {MESSAGES[schema].MAX_BYTES}")
    stamp, frame, seq = _header_field(raw, "stamp_ns"), _header_field(raw, "frame"), _header_field(raw, "seq")
    body = raw.get("body")
    if not isinstance(body, dict):
        raise DecodeError("body must be a map")
    out: dict[str, Any] = {}
    for name, spec, where in _fields(schema):
        if name not in body:
            if spec.optional:
                continue
            raise DecodeError(f"{where}: missing")
        out[name] = _check(body[name], spec, where)
    return Message(schema, stamp, frame, seq, out)


@cache
def _fields(schema: str) -> tuple[tuple[str, Spec, str], ...]:
    """A schema's body fields: (name, spec, the name errors give it)."""
    return tuple((name, spec, f"{schema}.{name}") for name, spec in SCHEMAS[schema].items())


def header(payload: bytes | bytearray | memoryview) -> tuple[str, int]:
    """The schema and source stamp of a payload, without validating its body; DecodeError if it has none."""
    try:
        raw = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several types: normalize to one
        raise DecodeError(f"not a msgpack payload: {exc}") from None
    if not isinstance(raw, dict) or raw.get("v") != VERSION or raw.get("schema") not in SCHEMAS:
        raise DecodeError("not a tandem payload (version, schema)")
    return raw["schema"], _header_field(raw, "stamp_ns")


def _header_field(raw: dict, name: str) -> Any:
    return _check(raw.get(name), HEADER[name], _HEADER_WHERE[name])


_HEADER_WHERE = {name: f"header {name}" for name in HEADER}


def encode_msg(msg: Msg, frame: str = "", seq: int = 0) -> bytes:
    """Pack a typed message (its schema, stamp and body)."""
    return encode(msg.SCHEMA, msg.body(), msg.stamp_ns, frame, seq)


def decode_as(payload: bytes | bytearray | memoryview, cls: type[M]) -> M:
    """Unpack, validate against ``cls``'s schema and build the typed message; DecodeError on anything wrong."""
    if len(payload) > cls.MAX_BYTES:                  # refused before it is unpacked
        raise DecodeError(f"a {cls.SCHEMA} payload of {len(payload)} bytes, beyond its {cls.MAX_BYTES}")
    m = decode(payload, cls.SCHEMA)
    return cls.from_body(m.stamp_ns, m.body)


def to_plain(value: Any) -> Any:
    """A decoded body as JSON-friendly data (arrays as nested lists)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, bytes):
        return f"<{len(value)} bytes>"
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [to_plain(v) for v in value]
    return value
