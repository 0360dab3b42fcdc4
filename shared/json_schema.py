"""JSON Schemas (draft 2020-12) of the bus's payloads, generated from the message declarations.

One schema per message schema describes a whole payload: the header (``v``,
``schema``, ``stamp_ns``, ``frame``, ``seq``) and the ``body``. A payload is
msgpack; a schema describes it read as JSON-like data, where a msgpack bin
value (an array's ``data``, an image's bytes) stands as a base64 string
(``contentEncoding: base64``, as :func:`payload_as_json` shows it). Units are
in each value's description and in ``x-unit`` (``x-columns``: name and unit of
an array's columns), enumerations are ``enum``, ``x-kind`` is the field's kind
in docs/bus.md. What JSON Schema cannot say
is in the descriptions: floats of the body must be finite, an array's data
holds exactly itemsize·∏shape bytes.

docs/schemas/<schema>.json are these (``tandem keys --json-schemas docs/schemas``)
and the recorder stores them in bus.mcap's schema records (:mod:`shared.buslog`).
"""

from __future__ import annotations

import base64
import inspect
import json
from pathlib import Path
from typing import Any

import msgpack

from shared.codec import DTYPES, array_shape
from shared.messages import HEADER, MESSAGES, SCHEMAS, VERSION, Spec
from shared.topics import ALL, Query, Topic

DIALECT = "https://json-schema.org/draft/2020-12/schema"
#: the schema name of bus.mcap's channels whose payloads did not decode
UNDECODABLE = "undecodable"
_TYPES = {"float": "number", "int": "integer", "str": "string", "bool": "boolean", "map": "object",
          "list[str]": "array"}


def describe(spec: Spec) -> str:
    """A value's meaning in one line: its doc, unit (or columns) and special values."""
    text = spec.doc + (f" [{spec.unit}]" if spec.unit else "")
    if spec.columns:
        text += "; columns: " + ", ".join(f"{n} [{u}]" if u else n for n, u in spec.columns)
    return text + (f". Special: {spec.special}" if spec.special else "")


def value_schema(spec: Spec) -> dict[str, Any]:
    """The JSON Schema of one value of ``spec``."""
    shape = array_shape(spec.kind)
    if shape is not None:
        out = _array(shape, spec.max_rows)
    elif spec.kind == "bytes":
        out = {"type": "string", "contentEncoding": "base64"}
    elif spec.kind == "any":
        out = {}
    else:
        out = {"type": _TYPES[spec.kind]}
    if spec.nullable and "type" in out:
        out["type"] = [out["type"], "null"]
    if spec.enum:
        (out.setdefault("items", {"type": "string"}) if spec.kind == "list[str]" else out)["enum"] = list(spec.enum)
    elif spec.kind == "list[str]":
        out["items"] = {"type": "string"}
    if spec.max_rows is not None and spec.kind == "list[str]":
        out["maxItems"] = spec.max_rows
    if spec.minimum is not None:
        out["minimum"] = spec.minimum
    if spec.maximum is not None:
        if spec.kind in ("int", "float"):
            out["maximum"] = spec.maximum
        else:
            out["x-max-abs"] = spec.maximum        # an array's elements: JSON Schema cannot see into its bytes
    if spec.kind == "map":
        out.update(_map(spec))
    out = {"description": describe(spec), **out, "x-kind": spec.kind}
    if spec.unit:
        out["x-unit"] = spec.unit
    if spec.columns:
        out["x-columns"] = [{"name": n, "unit": u} for n, u in spec.columns]
    return out


def _array(shape: list[int | None], max_rows: int | None = None) -> dict[str, Any]:
    dims = [{"type": "integer", "minimum": 0} if n is None else {"const": n} for n in shape]
    if max_rows is not None:
        dims[0] = {**dims[0], "maximum": max_rows}
    return {"type": "object", "required": ["dtype", "shape", "data"], "additionalProperties": False,
            "properties": {
                "dtype": {"enum": list(DTYPES), "description": "numpy dtype string (tandem writes <f8 for floats)"},
                "shape": {"type": "array", "prefixItems": dims, "items": False, "minItems": len(dims),
                          "description": "the length of each axis (* in docs/bus.md: any length)"},
                "data": {"type": "string", "contentEncoding": "base64",
                         "description": "the elements' raw little-endian bytes, row-major: itemsize·∏shape "
                                        "bytes; floats finite"}}}


def _object(fields: dict[str, Spec]) -> dict[str, Any]:
    return {"properties": {name: value_schema(s) for name, s in fields.items()},
            "required": [name for name, s in fields.items() if not s.optional]}


def _map(spec: Spec) -> dict[str, Any]:
    out = _object(spec.keys) if spec.keys else {}
    if spec.others is not None:
        out["additionalProperties"] = value_schema(spec.others)
    return out


def _carriers(schema: str) -> list[Topic | Query]:
    return [t for t in ALL if schema in ((t.type.SCHEMA,) if isinstance(t, Topic) else
                                         (t.request.SCHEMA, t.reply.SCHEMA))]


def message_schema(schema: str) -> dict[str, Any]:
    """The JSON Schema of a whole ``schema`` payload, header and body."""
    cls = MESSAGES[schema]
    carriers = _carriers(schema)
    head = {name: value_schema(spec) for name, spec in HEADER.items()}
    head["schema"]["const"] = schema
    body = {"type": "object", "description": "the message's fields; fields not listed here are ignored by "
                                             "readers (forward compatible)", **_object(SCHEMAS[schema])}
    out: dict[str, Any] = {
        "$schema": DIALECT,
        "$id": f"urn:tandem:bus:v{VERSION}:{schema}",
        "title": f"tandem {schema} ({cls.__name__})",
        "description": f"{inspect.cleandoc(cls.__doc__ or '')} A msgpack payload on the tandem bus (docs/bus.md); "
                       f"bin values are shown as base64 strings. Keys: "
                       + "; ".join(f"<namespace>/{t.path}" + (f" (frame {t.frame!r})" if isinstance(t, Topic) else
                                                              " (queryable)") for t in carriers) + ".",
        "type": "object",
        "required": [*HEADER, "body"],
        "properties": {**head, "body": body},
        "x-keys": [t.path for t in carriers],
        "x-max-bytes": cls.MAX_BYTES,             # a larger msgpack payload is refused before it is unpacked
    }
    states = {t.name: t.status for t in carriers if isinstance(t, Topic) and t.status is not None}
    if states:
        out["$defs"] = {name: {"description": f"the body on {name}'s key", "type": "object",
                               "required": ["state", "fields"],
                               "properties": {"state": {"enum": list(st.states)}, "fields": value_schema(st.fields)}}
                        for name, st in states.items()}
    return out


def undecodable_schema() -> dict[str, Any]:
    """The schema record of bus.mcap's payloads that did not decode: kept as received, no structure promised."""
    return {"$schema": DIALECT, "$id": f"urn:tandem:bus:v{VERSION}:{UNDECODABLE}", "title": "tandem undecodable",
            "description": "a payload that did not decode as a tandem message (not msgpack, an unknown version or "
                           "schema, a bad header): its bytes as they crossed the bus, for inspection"}


def schema_text(schema: str) -> str:
    """A schema as shipped in docs/schemas and stored in bus.mcap (UTF-8 JSON, one trailing newline)."""
    doc = undecodable_schema() if schema == UNDECODABLE else message_schema(schema)
    return json.dumps(doc, indent=2, ensure_ascii=False) + "\n"


def write_schemas(directory: str | Path) -> list[Path]:
    """Write ``<schema>.json`` of every message schema into ``directory``; the paths written."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{name}.json" for name in MESSAGES]
    for name, path in zip(MESSAGES, paths):
        path.write_text(schema_text(name), encoding="utf-8")
    return paths


def payload_as_json(payload: bytes) -> Any:
    """A payload as the JSON-like data its schema describes: msgpack unpacked, bin values as base64 strings."""
    def plain(v: Any) -> Any:
        if isinstance(v, bytes):
            return base64.b64encode(v).decode("ascii")
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, list):
            return [plain(x) for x in v]
        return v
    return plain(msgpack.unpackb(payload, raw=False))
