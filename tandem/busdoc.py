"""docs/bus.md, generated from the bus's tables (``tandem keys --markdown``).

Everything specific comes from the code: the keys and frames from
:mod:`shared.topics`, the header and the messages' fields (kind, unit, values,
special values) from :mod:`shared.messages`, the status topics' structure from :mod:`shared.statuses`.
What is written here is the prose that ties them together.
"""

from __future__ import annotations

import inspect
import json

from shared import codec
from shared.json_schema import UNDECODABLE
from shared.messages import HEADER, MESSAGES, SCHEMAS, VERSION, Spec
from shared.topics import (
    ALL,
    COMMAND_SOURCES,
    DRIVER_SWAP,
    FRAMES,
    IR_CMDS,
    LAUNCHER_EVENT,
    WHEEL_CMDS,
    Query,
    Topic,
)

UNITS = """\
Lengths are in metres (m) and angles in radians (rad), counter-clockwise positive, headings wrapped to
[−π, π); the one exception is the planner's lattice, whose poses (the `plan` message) are in degrees,
(−180, 180]. A name ending in `_m`, `_rad`, `_radps` (rad/s), `_deg`, `_s`, `_ns` or `_px` says its unit.
Stamps are integer nanoseconds since the Unix epoch, durations seconds. Image values are pixels (px).
Each field's unit is in the tables below (for an array whose columns differ: each column's name and
unit), and in the JSON Schemas (`x-unit`, `x-columns`)."""

PAYLOAD = """\
Every payload is a msgpack map of a header and a `body` (a map of the schema's fields):

| key | kind | unit | values | meaning |
|---|---|---|---|---|
{header}
| `body` | `map` |  |  | the message's fields (Schemas) |

An array is a map `{{dtype, shape, data}}`: `dtype` one of {dtypes} (a writer
sends `<f8` for floats), `shape` the length of each axis (the kind's `*`: any length), `data` the elements'
raw little-endian bytes in row-major order, exactly itemsize·∏shape bytes. A `bytes` field is a msgpack bin.
Floats, and the floats of an array, must be finite. A `str` field with values listed must hold one of them
(of a `list[str]`: every item). An optional field is absent when it has no value, never nil. Fields the schema
does not name are ignored by readers (forward compatible); a missing or mistyped field, or one outside its
values, makes the whole message invalid (`shared.codec.decode` raises `DecodeError`)."""

SCHEMA_FILES = f"""\
`docs/schemas/<schema>.json` is a JSON Schema (draft 2020-12) of each message schema, generated from the
same declarations as this page (`tandem keys --json-schemas docs/schemas`). It describes the whole payload
read as JSON-like data, a msgpack bin value standing as a base64 string (`contentEncoding: base64`); units
are in `x-unit` and `x-columns`, the kinds of this page in `x-kind`, the values in `enum`; `status.json`'s
`$defs` hold each status topic's body. What JSON Schema cannot say is in the descriptions (finite floats,
an array's byte count).

The recorder's bus log (`bus.mcap`) stores every payload as it crossed the bus: channel topic = the key,
message encoding `msgpack` (MCAP's well-known message encodings include `json` and `cbor` but not msgpack:
a reader must unpack msgpack itself), schema name = the message schema, schema encoding `jsonschema` with
that schema's JSON Schema as data. The recorder checks each payload's header (and its body only when
it draws the message): a payload that fails goes to a channel of the schema `{UNDECODABLE}` (a JSON
Schema that promises no structure); a key gets one channel per schema seen on it."""

QUERY = """\
A queryable is asked with a Zenoh query (`get`) on its key, whose payload is the request message (header
`frame` "", `seq` 0). It answers with exactly one reply on the same key:

- a reply whose payload is the reply message (header `frame` "", `seq` 0, `stamp_ns` the answer's time);
- or an error reply whose payload is UTF-8 text, not msgpack: `bad <queryable name>: <why>` when the request
  does not decode (e.g. `bad plan request: plan.request.humanoid_goal: missing`), `<service> failed: <error>`
  when the service failed to answer, or the service's own words when it refuses.

- or, when the service's queue of waiting queries on that key is full, at once an error reply
  `<service> busy: <n> queries waiting on <key>` (counted `queries_refused_busy`): the newest is refused,
  never a waiting one dropped.

No reply within the asker's timeout means the service is not running or is too slow. `shared.bus.Bus.request` returns the decoded reply, and raises
`RequestError` on an error reply (with its text), on a reply that does not decode, and on no reply."""

COMMANDS = """\
The robots' commands have one key per command source: {wheels} for Karel's wheel speeds, {ir} for the
humanoid's IR commands. The key names the source, so an access-control list can say who may publish as
which; the message carries no source of its own. Each actuator driver (`wheels`, `ir`) obeys the sources of
its `sources` setting through a command mux (`shared/mux.py`, [drivers.md](drivers.md)): it applies every
command of the highest-priority source still fresh ({order}), a source being fresh for its timeout
(`source_timeout_ms`; 450 ms by default) after its newest command; a quiet source hands over to the next
fresh one at that instant, and when none is fresh the driver stops the robot at once (zero speeds, the IR
`stop`), within 0.5 s of the last command. A command on the key of a source the driver does not obey is
counted and ignored. The driver's service status reports `active_source` and per-source counts."""

SWAP = """\
The launcher serves {swap} (`tandem swap SERVICE --backend B [--set KEY=VALUE ...]`,
[drivers.md](drivers.md) §5): the request (`launcher.swap`) names a driver (`camera`, `wheels`, `ir`), the
backend it should run (`sim`, `hardware`, `replay`) and settings of its section by dotted key (`hardware.port`,
`replay.recording`). The launcher checks the new section against the driver's config class before it stops
anything: an unknown service or backend, an unknown key or a bad value gets at once an error reply naming it
(e.g. `services.wheels.hardware: unknown key 'prot' (known: baud, ...)`), and so does a swap while another is
under way or the deployment stops. Otherwise it stops the old process, starts the new one and waits for its
liveliness token as at launch, then replies with the `swapped` event (a `launcher.event`: the new pid and the
deploy file it runs, `<run>/config.<service>-<n>.toml` for the run's n-th swap); when the new process exits
(a config error: a port that is not there, a recording without the driver's stream) or is not alive within
20 s, it starts the old one again and replies with an error: `<service>: the <backend> backend did not start
(<why>): rolled back to <previous> (pid <pid>)`. The reply can take the old process's stop (up to the
launcher's grace, 5 s) and the new one's start: ask with a timeout of a minute. Each step goes out on
{event} (`swapping`, then `swapped` or `rolled back`), which the recorder keeps (the bus log; a text line
on `events/launcher` in the Rerun recording), and the launcher's status shows each driver's `backend` and
`swaps`."""

GENERAL_SPECIAL = """\
- NaN and ±infinity never appear in a float field or an array (a payload with one is invalid); only the
  values of a status map may be ±infinity (a msgpack float; JSON has no such number).
- An optional field is absent, never nil; nil appears only as a status map's value (see there).
- An array with 0 rows (shape `[0, …]`) means "none": no line seen, no marker, no path."""


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _unit(spec: Spec) -> str:
    return ", ".join(f"{n} {u}".strip() for n, u in spec.columns) if spec.columns else spec.unit


def _values(spec: Spec) -> str:
    shown = " \\| ".join("nil" if v is None else f"`{json.dumps(v, ensure_ascii=False)}`" for v in spec.enum)
    if spec.minimum is not None:
        shown = " ".join(filter(None, [shown, f"≥ {spec.minimum}"]))
    if spec.maximum is not None:
        top = str(int(spec.maximum)) if float(spec.maximum).is_integer() else f"{spec.maximum:g}"
        bound = f"≤ {top}" if spec.kind in ("int", "float") else f"\\|each\\| ≤ {top}"
        shown = " ".join(filter(None, [shown, bound]))
    if spec.max_rows is not None:
        shown = ", ".join(filter(None, [shown, f"≤ {spec.max_rows} {'items' if spec.kind == 'list[str]' else 'rows'}"]))
    return f"each: {shown}" if spec.kind == "list[str]" and shown else shown


def _row(name: str, spec: Spec) -> str:
    kind = f"`{spec.kind}`" + (" or nil" if spec.nullable else "")
    flag = " (optional)" if spec.optional else ""
    return f"| `{name}`{flag} | {kind} | {_cell(_unit(spec))} | {_values(spec)} | {_cell(spec.doc)} |"


def _map_rows(prefix: str, spec: Spec) -> list[str]:
    """A map's known keys, nested maps flattened (``inboxes.<other>.received``), and its other keys."""
    rows = []
    for key, sub in spec.keys.items():
        rows.append(_row(prefix + key, sub))
        if sub.kind == "map":
            rows += _map_rows(f"{prefix}{key}.", sub)
    if spec.others is not None:
        rows.append(_row(f"{prefix}<other>", spec.others))
        if spec.others.kind == "map":
            rows += _map_rows(f"{prefix}<other>.", spec.others)
    return rows


def _specials(prefix: str, specs: dict[str, Spec]) -> list[str]:
    out = []
    for name, spec in specs.items():
        if spec.special:
            out.append(f"- `{prefix}{name}`: {spec.special}.")
        if spec.kind == "map":
            out += _specials(f"{prefix}{name}.", dict(spec.keys))
    return out


TABLE = ["| field | kind | unit | values | meaning |", "|---|---|---|---|---|"]


def keys_markdown(namespace: str = "tandem") -> str:
    """The bus reference (docs/bus.md)."""
    topics = [t for t in ALL if isinstance(t, Topic)]
    queries = [t for t in ALL if isinstance(t, Query)]
    status_topics = [t for t in topics if t.status is not None]
    lines = ["# The bus: keys, frames, message schemas, queryables", "",
             "Generated by `tandem keys --markdown` from `shared/topics.py` (each key bound to one message type, its",
             "frame and, for a status topic, its structure from `shared/statuses.py`) and `shared/messages.py` (the",
             "message classes: each field's kind, unit, values and special values). The same declarations drive the",
             "codec's validation and the JSON",
             "Schemas in [schemas/](schemas/) (one per message schema).",
             f"Every key lives under the namespace (default `{namespace}`).", "",
             "The tools (`tandem echo`, `hz`, `bw`, `info`) take the short name, the key with or without the",
             "namespace, or a key expression with `*` or `**` (`wheel_cmd`, `ir_cmd`: every command source's key).",
             "",
             "| name | key | schema | frame | meaning |", "|---|---|---|---|---|"]
    for t in ALL:
        schema = f"`{t.type.SCHEMA}`" if isinstance(t, Topic) else f"`{t.request.SCHEMA}` → `{t.reply.SCHEMA}`"
        frame = f"`{t.frame}`" if isinstance(t, Topic) and t.frame else "" if isinstance(t, Topic) else "(queryable)"
        lines.append(f"| `{t.name}` | `{namespace}/{t.path}` | {schema} | {frame} | {t.doc} |")
    lines += ["", f"Liveliness tokens: `{namespace}/alive/<service>`. A query on `{namespace}/service/<name>/status`",
              "gets that service's latest status at once; the launcher answers on",
              f"`{namespace}/service/launcher/status` with each service's process id, state and restarts (a",
              "driver's also its `backend` and `swaps`; state `swapping` while a swap replaces it).", "",
              "On the simulation clock ([clock.md](clock.md)) the launcher's coordinator sends each round's go to",
              f"its members, each on `{namespace}/clock/go/<service>`, and each service acknowledges it on",
              f"`{namespace}/clock/ack/<service>` (msgpack maps,",
              "not the codec's messages; the recorder leaves them out); a query between services travels as two",
              "messages, `<query key>/ask/<asker>` (the request) and `<query key>/answer/<asker>` (the reply, or a",
              "`status` message whose `fields.error` says why not).", "",
              "## Command sources", "",
              COMMANDS.format(wheels=", ".join(f"`{namespace}/{t.path}`" for t in WHEEL_CMDS.values()),
                              ir=", ".join(f"`{namespace}/{t.path}`" for t in IR_CMDS.values()),
                              order=" > ".join(COMMAND_SOURCES)), "",
              "## Units and frames", "", UNITS, "",
              "The header's `frame` names what a message's geometry is relative to:", "",
              "| frame | meaning |", "|---|---|"]
    lines += [f"| `{name}` | {text} |" if name else f"| \"\" | {text} |" for name, text in FRAMES.items()]
    header = "\n".join(_row(name, spec) for name, spec in HEADER.items())
    lines += ["", "## Payload", "", PAYLOAD.format(header=header, dtypes=", ".join(f"`{d}`" for d in codec.DTYPES)), "",
              f"This build speaks version {VERSION}.", "",
              "## JSON Schemas and the bus log", "", SCHEMA_FILES, "",
              "## Schemas", ""]
    for name, cls in MESSAGES.items():
        lines += [f"### `{name}` ({cls.__name__})", "", inspect.cleandoc(cls.__doc__ or "") +
                  f" A payload is at most {cls.MAX_BYTES} bytes (a larger one is refused before it is unpacked).",
                  "", *TABLE]
        lines += [_row(field, spec) for field, spec in SCHEMAS[name].items()]
        lines.append("")
    lines += ["## Status topics", "",
              "A `status` message's `state` and `fields` depend on its key. Each known key of `fields` is listed",
              "(`<other>`: the keys not listed; a nested map's keys as `map.key`).", ""]
    for t in status_topics:
        assert t.status is not None
        states = " \\| ".join(f"`{json.dumps(s)}`" for s in t.status.states)
        lines += [f"### `{namespace}/{t.path}`", "", f"{t.doc}. `state`: {states}. `fields`: {t.status.fields.doc}.",
                  "", "| key | kind | unit | values | meaning |", "|---|---|---|---|---|",
                  *_map_rows("", t.status.fields), ""]
    others = [t for t in topics if t.type.SCHEMA == "status" and t.status is None]
    lines += [f"No structure is declared for {', '.join(f'`{namespace}/{t.path}`' for t in others)}: "
              + "; ".join(t.doc for t in others) + ".", ""] if others else []
    lines += ["## Queryables", "", QUERY, ""]
    for q in queries:
        lines += [f"- `{namespace}/{q.path}` ({q.name}): {q.doc}; request `{q.request.SCHEMA}`, reply "
                  f"`{q.reply.SCHEMA}`."]
    lines += ["", "### Swapping a driver", "",
              SWAP.format(swap=f"`{namespace}/{DRIVER_SWAP.path}`", event=f"`{namespace}/{LAUNCHER_EVENT.path}`")]
    lines += ["", "## Special values", "", GENERAL_SPECIAL]
    lines += _specials("header.", HEADER)
    for name in MESSAGES:
        lines += _specials(f"{name}.", SCHEMAS[name])
    for t in status_topics:
        assert t.status is not None
        lines += _specials(f"{t.path}: fields.", dict(t.status.fields.keys))
    return "\n".join(lines)
