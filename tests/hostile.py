"""Hostile inputs built from the schemas themselves (shared/messages.py): edge values and fuzz payloads.

A new field, topic or queryable is covered without touching this file:

* :func:`edge_bodies` varies one field of a valid body at a time over the edge
  values of its :class:`~shared.messages.Spec` (min, max, just inside, zero,
  negative zero, tiny, huge-but-allowed, empty and long arrays, every allowed
  dtype, every enum value, absent when optional) and the values the schema
  refuses (NaN, infinity, beyond the maximum, below the minimum, a wrong kind,
  a wrong shape, a name not in the enum); then a few bodies with every field at
  an extreme at once. Each comes with whether the codec must accept it.
* :func:`edge_stamps`: header stamps far in the past, 0, just under the
  receivers' future window and beyond it.
* :func:`fuzz_payloads`: random bytes, truncated valid payloads, valid headers
  with another schema's body, bit flips of valid payloads and msgpack bombs.
"""

from __future__ import annotations

import dataclasses
import functools
import random
import struct
import zlib
from collections.abc import Iterator
from typing import Any

import msgpack
import numpy as np

from shared import codec
from shared.codec import DTYPES, array_shape
from shared.messages import MESSAGES, SCHEMAS, VERSION, Msg, Spec
from shared.runner import MAX_FUTURE_NS

S = 1_000_000_000
HOUR_NS, YEAR_NS = 3600 * S, 365 * 86400 * S
BIG = 1.0e300          # a finite float far beyond anything physical (where the schema sets no maximum)


@dataclasses.dataclass(frozen=True)
class Case:
    """One hostile body: ``label`` says what it is, ``ok`` whether the schema allows it."""
    label: str
    body: dict[str, Any]
    ok: bool


# -- values of one field ------------------------------------------------------------------------


def _floats(spec: Spec) -> list[tuple[str, float, bool]]:
    out = [("zero", 0.0, True), ("-zero", -0.0, True), ("tiny", 5e-324, True), ("-tiny", -1e-300, True),
           ("one", 1.0, True), ("-one", -1.0, True), ("nan", float("nan"), False), ("inf", float("inf"), False),
           ("-inf", float("-inf"), False)]
    top = spec.maximum
    if top is not None:
        out += [("max", float(top), True), ("-max", -float(top), True), ("just inside max", float(top) * (1 - 1e-12), True),
                ("beyond max", float(top) * 1.000001, False)]
    else:
        out += [("huge", BIG, True), ("-huge", -BIG, True), ("max float", 1.7976931348623157e308, True)]
    if spec.minimum is not None:
        out += [("min", float(spec.minimum), True), ("below min", float(spec.minimum) - 1.0, False)]
    return [(n, v, ok and (spec.minimum is None or v >= spec.minimum) and (top is None or abs(v) <= top))
            for n, v, ok in out]


def _ints(spec: Spec) -> list[tuple[str, int, bool]]:
    out = [("zero", 0), ("one", 1), ("-one", -1), ("int64 max", 2**63 - 1), ("int64 min", -2**63),
           ("uint64 max", 2**64 - 1), ("2^31", 2**31)]
    if spec.minimum is not None:
        out += [("min", spec.minimum), ("below min", spec.minimum - 1), ("just above min", spec.minimum + 1)]
    if spec.maximum is not None:
        top = int(spec.maximum)
        out += [("max", top), ("beyond max", top + 1), ("just under max", top - 1)]
    return [(n, v, (spec.minimum is None or v >= spec.minimum) and (spec.maximum is None or v <= spec.maximum))
            for n, v in out]


def _strs(spec: Spec) -> list[tuple[str, str, bool]]:
    if spec.enum:
        return [(f"enum {v!r}", v, True) for v in spec.enum if isinstance(v, str)] + [
            ("not in enum", "bogus", False), ("empty not in enum", "", "" in spec.enum),
            ("case", str(spec.enum[0]).upper(), str(spec.enum[0]).upper() in spec.enum)]
    return [("empty", "", True), ("long", "x" * 10_000, True), ("nul and unicode", "\x00é\u202e☃", True)]


def _arrays(spec: Spec, shape: tuple[int | None, ...]) -> list[tuple[str, np.ndarray, bool]]:
    top = spec.maximum

    def full(rows: int, value: float) -> np.ndarray:
        return np.full(tuple(rows if w is None else w for w in shape), value, dtype=float)

    n_star = sum(w is None for w in shape)
    out: list[tuple[str, np.ndarray, bool]] = [("zeros", full(1, 0.0), True), ("-zeros", full(1, -0.0), True),
                                               ("tiny", full(1, 5e-324), True), ("ones", full(1, 1.0), True),
                                               ("-ones", full(1, -1.0), True),
                                               ("nan", full(1, float("nan")), False),
                                               ("inf", full(1, float("inf")), False)]
    if top is not None:
        out += [("max", full(1, top), True), ("-max", full(1, -top), True),
                ("beyond max", full(1, top * 1.000001), False)]
    else:
        out += [("huge", full(1, BIG), True), ("-huge", full(1, -BIG), True)]
    rng = np.random.default_rng(0)
    mixed = full(3, 0.0)
    mixed.flat[:] = rng.normal(0, 1e3, mixed.size) * rng.choice([1e-300, 1.0, 1e100], mixed.size)
    out.append(("mixed magnitudes", np.clip(mixed, -top, top) if top is not None else mixed, True))
    if n_star:
        out += [("empty", full(0, 0.0), True), ("one row", full(1, 0.5), True),
                ("many rows", full(2000, 0.25), spec.max_rows is None or spec.max_rows >= 2000)]
    for dtype in DTYPES:                                   # every dtype a reader accepts
        if dtype == "<f8":
            continue
        out.append((f"dtype {dtype}", full(2, 3.0).astype(dtype), True))
        if np.dtype(dtype).kind in "iu":
            top_int = np.iinfo(dtype).max
            out.append((f"dtype {dtype} max", np.full(full(2, 0.0).shape, top_int, dtype=dtype),
                        top is None or top_int <= top))
    if spec.max_rows is not None:
        out += [("max rows", full(spec.max_rows, 0.5), True), ("beyond max rows", full(spec.max_rows + 1, 0.5), False)]
    if any(w is not None for w in shape):
        out.append(("wrong shape", np.zeros(tuple(3 if w is None else w + 1 for w in shape)), False))
    out.append(("wrong rank", np.zeros((*[1 if w is None else w for w in shape], 1)), False))
    return out


def _wire_array(arr: np.ndarray) -> dict:
    """An array as it travels, in its own dtype (the codec's encoder would widen it)."""
    arr = np.ascontiguousarray(arr)
    return {"dtype": arr.dtype.str, "shape": list(arr.shape), "data": arr.tobytes()}


def field_values(spec: Spec) -> list[tuple[str, Any, bool]]:
    """(label, wire value, the schema allows it) for one field."""
    shape = array_shape(spec.kind)
    wrong_kind = ("wrong kind", "not a number" if spec.kind != "str" else 7, False)
    if shape is not None:
        vals = [(n, _wire_array(a), ok) for n, a, ok in _arrays(spec, shape)]
        vals += [("array as a list", [0.0] * (shape[0] or 1), False),
                 ("array map missing data", {"dtype": "<f8", "shape": [0]}, False),
                 ("array bad dtype", {"dtype": "<c16", "shape": [0], "data": b""}, False),
                 ("array short data", {"dtype": "<f8", "shape": [w or 1 for w in shape], "data": b"\x00"}, False)]
    elif spec.kind == "float":
        vals = _floats(spec) + [("int for float", 3, True), ("bool for float", True, False)]
    elif spec.kind == "int":
        vals = _ints(spec) + [("float for int", 1.5, False), ("bool for int", False, False)]
    elif spec.kind == "str":
        vals = _strs(spec)
    elif spec.kind == "bool":
        vals = [("true", True, True), ("false", False, True), ("int for bool", 1, False)]
    elif spec.kind == "bytes":
        vals = [("empty", b"", True), ("one byte", b"\x00", True), ("random", random.Random(1).randbytes(4096), True),
                ("str for bytes", "abc", False)]
    elif spec.kind == "list[str]":
        names = list(spec.enum) or ["a"]
        vals = [("empty", [], True), ("each", names, True),
                ("many", names * 500, spec.max_rows is None or spec.max_rows >= len(names) * 500),
                ("not in enum", ["bogus"], not spec.enum), ("list of ints", [1], False)]
    elif spec.kind == "map":
        vals = [("empty", {}, True), ("nested", {"a": {"b": [1, 2.5, None, "x"]}, "inf": float("inf")}, True),
                ("list for map", [], False)]
    else:
        vals = [("none", None, True)]
    return [wrong_kind, *vals] if spec.kind not in ("any",) else vals


# -- bodies of one schema -----------------------------------------------------------------------


def synthetic_body(schema: str) -> dict[str, Any]:
    """A valid body made from the schema alone (the first allowed value of every required field)."""
    body = {}
    for name, spec in SCHEMAS[schema].items():
        if spec.optional:
            continue
        ok = [v for label, v, good in field_values(spec) if good and label not in ("wrong kind",)]
        prefer = [v for label, v, good in field_values(spec) if good and label in ("one row", "ones", "one", "empty")]
        body[name] = (prefer or ok)[0]
    return body


def wire_body(msg: Msg) -> dict[str, Any]:
    """A message's body in wire form (arrays as array maps)."""
    return msgpack.unpackb(codec.encode_msg(msg), raw=False)["body"]


def edge_bodies(schema: str, base: dict[str, Any]) -> Iterator[Case]:
    """Every field of ``base`` (a valid wire body) over its edge values, then every field at an extreme."""
    specs = SCHEMAS[schema]
    for name, spec in specs.items():
        if spec.optional and name in base:
            yield Case(f"{name} absent", {k: v for k, v in base.items() if k != name}, True)
        for label, value, ok in field_values(spec):
            yield Case(f"{name} {label}", {**base, name: value}, ok)
        if not spec.optional:
            yield Case(f"{name} missing", {k: v for k, v in base.items() if k != name}, False)
    yield Case("unknown field", {**base, "zz_unknown": [1, 2, 3]}, True)
    for pick in ("max", "huge", "zeros", "zero", "empty", "-max", "-huge", "min", "int64 max"):
        body, changed = dict(base), False
        for name, spec in specs.items():
            for label, value, ok in field_values(spec):
                if ok and (label == pick or label.startswith(pick + " ")):
                    body[name], changed = value, True
                    break
        if changed:
            yield Case(f"every field {pick}", body, True)


def edge_stamps(now_ns: int) -> list[tuple[str, int, str]]:
    """(label, stamp, fate): fate "ok" (handled), "future" (dropped by the runner) or "bad" (refused)."""
    return [("a year ago", now_ns - YEAR_NS, "ok"), ("an hour ago", now_ns - HOUR_NS, "ok"), ("zero", 0, "ok"),
            ("one", 1, "ok"), ("just under the future window", now_ns + MAX_FUTURE_NS - 50_000_000, "ok"),
            ("beyond the future window", now_ns + MAX_FUTURE_NS + S, "future"),
            ("a year ahead", now_ns + YEAR_NS, "future"), ("int64 max", 2**63 - 1, "future"),
            ("negative", -1, "bad"), ("beyond int64", 2**63, "bad")]


def payload(schema: str, body: dict[str, Any], stamp_ns: int, frame: str = "", seq: int = 1) -> bytes:
    """A payload with ``body`` exactly as given (arrays already in wire form)."""
    return msgpack.packb({"v": VERSION, "schema": schema, "stamp_ns": stamp_ns, "frame": frame, "seq": seq,
                          "body": body}, use_bin_type=True)


def hostile_payloads(cls: type[Msg], base: dict[str, Any], now_ns: int) -> Iterator[tuple[str, bytes, str]]:
    """(label, payload, fate) for one message type: every edge body at a normal stamp, the base body at every
    edge stamp, odd headers. fate: "ok", "future" or "bad" (refused at decode)."""
    for case in edge_bodies(cls.SCHEMA, base):
        yield case.label, payload(cls.SCHEMA, case.body, now_ns), "ok" if case.ok else "bad"
    for label, stamp, fate in edge_stamps(now_ns):
        yield f"stamp {label}", payload(cls.SCHEMA, base, stamp), fate
    yield "frame odd", payload(cls.SCHEMA, base, now_ns, frame="\x00" * 300), "ok"
    yield "seq negative", payload(cls.SCHEMA, base, now_ns, seq=-2**63), "ok"
    yield "seq huge", payload(cls.SCHEMA, base, now_ns, seq=2**64 - 1), "ok"


# -- fuzz payloads ------------------------------------------------------------------------------


def msgpack_bombs() -> list[bytes]:
    """Small payloads that claim, or nest, far more than they hold."""
    return [b"\xdd\xff\xff\xff\xff",                      # an array of 4 G items, none there
            b"\xdf\xff\xff\xff\xff",                      # a map of 4 G pairs
            b"\xc6\xff\xff\xff\xff",                      # a bin of 4 GB
            b"\x91" * 100_000,                            # 100 000 nested arrays
            b"\x81\xa1a" * 30_000 + b"\xc0",             # 30 000 nested maps
            b"\xdc\xff\xff" + b"\x90" * 65_535,           # 65 535 empty arrays
            b"\xde\xff\xff" + b"".join(b"\xcd" + struct.pack(">H", i) + b"\xc0" for i in range(65_535)),  # int keys
            msgpack.packb({"v": VERSION, "schema": "pose2d", "stamp_ns": 1, "frame": "", "seq": 0,
                           "body": {"pose": {"dtype": "<f8", "shape": [2**62, 2**62], "data": b""},
                                    "cov": {"dtype": "<f8", "shape": [3, 3], "data": b"\x00" * 72}}}),
            msgpack.packb({"v": VERSION, "schema": "karel.image", "stamp_ns": 1, "frame": "", "seq": 0,
                           "body": {"encoding": "png", "width": 8192, "height": 8192, "data": png_bomb()}})]


@functools.cache
def png_bomb(side: int = 20_000) -> bytes:
    """A PNG of ``side``² black grey pixels in a few hundred kB (a decompression bomb for an image decoder)."""
    comp, rows = zlib.compressobj(9), b"\x00" * ((side + 1) * 1000)     # filter byte 0, then the row
    data = b"".join(comp.compress(rows) for _ in range(side // 1000)) + comp.flush()

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", data) + chunk(b"IEND", b""))


def fuzz_payloads(valid: dict[str, list[bytes]], n: int, seed: int = 0) -> Iterator[tuple[str, bytes]]:
    """``n`` (kind, payload) for a key whose valid payloads are ``valid[schema]`` (keys: the key's own schema
    first): random bytes, truncations, another schema's body under this header, bit flips, bombs."""
    rng = random.Random(seed)
    own = next(iter(valid))
    others = [s for s in SCHEMAS if s != own]
    bombs = msgpack_bombs()
    kinds = ("random", "truncated", "wrong schema", "bit flips", "bomb")
    for i in range(n):
        kind = kinds[i % len(kinds)]
        good = rng.choice(valid[own])
        if kind == "random":
            out = rng.randbytes(rng.choice((0, 1, 2, 7, 40, 300, 3000)))
        elif kind == "truncated":
            out = good[:rng.randrange(len(good))]
        elif kind == "wrong schema":
            raw = msgpack.unpackb(rng.choice(valid.get(s := rng.choice(others)) or [codec.encode(s, {}, 1)]))
            out = msgpack.packb({**raw, "schema": own}, use_bin_type=True)
        elif kind == "bit flips":
            b = bytearray(good)
            for _ in range(rng.choice((1, 1, 2, 8))):
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            out = bytes(b)
        else:
            out = bombs[i // len(kinds) % len(bombs)]
        yield kind, out


def classify(cls: type[Msg], data: bytes) -> str:
    """How a receiver of ``cls`` sees ``data``: "bad" (refused at decode) or "ok" (decodes)."""
    try:
        codec.decode_as(data, cls)
    except codec.DecodeError:
        return "bad"
    return "ok"


__all__ = ["Case", "MESSAGES", "classify", "edge_bodies", "edge_stamps", "field_values", "fuzz_payloads",
           "hostile_payloads", "msgpack_bombs", "payload", "png_bomb", "synthetic_body", "wire_body"]
