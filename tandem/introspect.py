"""The live tools: ``tandem echo``, ``list``, ``hz``, ``bw`` and ``info``.

Each opens a short-lived bus session connected to a deployment's hub (the
launcher's loopback port: ``[bus] hub_port`` of the deploy file, or
``--port``), does its work and closes the session. Exit codes:

* 0: done;
* 1: nothing is running there (no peer answered on the hub's endpoint);
* 2: a user error (an unknown key, a bad deploy file), one line naming it;
* 3: connected, but nothing was published on the key within the time window.

Where the answers come from: ``list`` asks every service's status key
(``service/<name>/status``: a service answers with its latest health at once,
the launcher with each service's process id, state and restarts) and the
liveliness tokens (``alive/<name>``); ``info`` names the publishers and
subscribers the running services declare in that status (Zenoh gives no list
of remote subscribers); ``hz`` and ``bw`` time the messages as they arrive here.

This module is the command line's own output, so it prints.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import statistics
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import zenoh

from shared import codec
from shared.bus import Bus, BusUnreachable
from shared.errors import DecodeError, TandemError
from shared.keys import Keys
from shared.messages import SCHEMAS
from shared.runtime import Deployment
from shared.topics import BY_NAME, Query

NOT_RUNNING, USER_ERROR, NOTHING_MATCHED = 1, 2, 3


class NothingRunning(TandemError):
    """No peer answers on the hub's endpoint."""
    exit_code = NOT_RUNNING


class NothingMatched(TandemError):
    """Connected, but no message arrived on the key within the window."""
    exit_code = NOTHING_MATCHED


# -- the session ------------------------------------------------------------------------------------


def endpoint_of(args: argparse.Namespace, dep: Deployment) -> str:
    """Where a live tool connects: ``--connect``, else the hub on ``--port``, else the deploy file's hub port;
    in client mode the deploy file's router(s)."""
    if args.connect:
        return args.connect
    if dep.bus.mode == "client":
        return ", ".join(dep.bus.connect)
    return f"tcp/127.0.0.1:{args.port or dep.bus.hub_port}"


@contextmanager
def connected(args: argparse.Namespace, dep: Deployment, wait_s: float = 0.3, identity: str = "tools") -> Iterator[Bus]:
    """An open bus session with at least one peer or router; :class:`NothingRunning` if none comes.
    In client mode the tool is a client of the router (as ``identity`` when secured: ``tools``, or ``teleop``
    for ``tandem teleop``, which commands, and ``tandem swap``, which changes a driver)."""
    endpoint = endpoint_of(args, dep)
    if dep.bus.mode == "client":
        cfg = dataclasses.replace(dep.bus, connect=[args.connect] if args.connect else dep.bus.connect,
                                  connect_timeout_ms=2000)
    else:
        cfg = dataclasses.replace(dep.bus, connect=[endpoint], listen=["tcp/127.0.0.1:0"])
    try:
        bus = Bus(cfg, f"cli-{os.getpid()}", identity=identity).__enter__()
    except BusUnreachable as exc:
        raise NothingRunning(str(exc)) from None
    with bus:
        assert bus.session is not None
        deadline = time.monotonic() + wait_s
        while not (bus.session.info.peers_zid() or bus.session.info.routers_zid()):
            if time.monotonic() > deadline:
                raise NothingRunning(f"nothing is running on {endpoint} (start one with tandem launch, or pass --port)")
            time.sleep(0.01)
        yield bus


def keys_of(args: argparse.Namespace) -> tuple[Deployment, Keys]:
    dep = Deployment.load(args.deploy)
    return dep, Keys(dep.bus.namespace)


def stop_on_signal() -> threading.Event:
    """An event set by Ctrl-C or SIGTERM (the tools then finish their output and exit 0)."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


# -- echo --------------------------------------------------------------------------------------------


def echo(args: argparse.Namespace) -> int:
    dep, keys = keys_of(args)
    key = keys.resolve(args.key)
    with connected(args, dep) as bus:
        inbox = bus.subscribe(key, raw=True, depth=10000)
        stop = stop_on_signal()
        t0 = time.monotonic()
        end = t0 + args.seconds if args.seconds else math.inf
        wait = min(args.wait, args.seconds) if args.seconds else args.wait
        shown = 0
        while not stop.is_set() and time.monotonic() < end and (args.count == 0 or shown < args.count):
            inbox.wait(0.05)
            for k, payload, _ in inbox.drain():
                print(json.dumps(_plain(k, payload)) if args.json else _pretty(_plain(k, payload)), flush=True)
                shown += 1
                if args.count and shown >= args.count:
                    break
            if shown == 0 and time.monotonic() - t0 >= wait:
                raise NothingMatched(f"nothing published on {key} within {wait:g} s "
                                     f"(tandem list shows what runs, tandem keys the keys)")
    return 0


def _plain(key: str, payload: bytes) -> dict:
    try:
        msg = codec.decode(payload)
    except DecodeError as exc:
        return {"key": key, "error": str(exc), "bytes": len(payload)}
    return {"key": key, "schema": msg.schema, "stamp_ns": msg.stamp_ns, "frame": msg.frame, "seq": msg.seq,
            "body": codec.to_plain(msg.body)}


def _pretty(out: dict) -> str:
    if "error" in out:
        return f"--- {out['key']}  UNDECODABLE ({out['bytes']} B): {out['error']}"
    body = json.dumps(out["body"], separators=(", ", ": "))
    if len(body) > 400:
        body = body[:400] + " ..."
    return f"--- {out['key']}  {out['schema']}  stamp={out['stamp_ns']}  seq={out['seq']}\n{body}"


# -- list --------------------------------------------------------------------------------------------


@dataclass
class Row:
    """One service as ``tandem list`` shows it."""
    name: str
    state: str
    pid: int | None = None
    restarts: int | None = None
    overruns: int | None = None
    drops: int | None = None
    age_s: float | None = None          # how old its latest status is


def alive_names(bus: Bus) -> set[str]:
    """The services holding a liveliness token (the tools' own ``cli-*`` left out)."""
    assert bus.session is not None
    replies = bus.session.liveliness().get(bus.keys.alive_all, timeout=0.2)
    names = {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None}
    return {n for n in names if not n.startswith("cli-")}


def ask_statuses(bus: Bus, timeout_s: float = 0.2) -> dict[str, codec.Message]:
    """Every service's latest status, asked on ``service/*/status`` (each answers at once)."""
    assert bus.session is not None
    replies = bus.session.get(bus.keys.status_of("*"), target=zenoh.QueryTarget.ALL,
                              consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout_s)
    out = {}
    for r in replies:
        if r.ok is None:
            continue
        try:
            out[str(r.ok.key_expr).split("/")[-2]] = codec.decode(r.ok.payload.to_bytes(), "status")
        except DecodeError:
            continue
    return out


def survey(bus: Bus, budget_s: float = 0.8) -> tuple[dict[str, codec.Message], set[str]]:
    """The live services' statuses and names, asked again until they are complete or ``budget_s`` passes.

    Complete: every service the launcher runs has answered; without a launcher, every one holding a
    liveliness token has, and that set has held still for 0.1 s (the mesh forms as we connect). A
    token without a status (a tool's session, the replay's publisher) is shown, not waited for.
    """
    t_end = time.monotonic() + budget_s
    statuses: dict[str, codec.Message] = {}
    alive: set[str] = set()
    steady_since = time.monotonic()
    while True:
        now_alive = alive_names(bus)
        if now_alive != alive:
            alive, steady_since = now_alive, time.monotonic()
        statuses.update(ask_statuses(bus))
        launched = _launched(statuses.get("launcher"))
        running = {n for n, c in launched.items() if c.get("state") == "running"}
        if launched:
            done = running <= set(statuses)
        else:
            done = alive <= set(statuses) and time.monotonic() - steady_since >= 0.1
        if done or time.monotonic() >= t_end:
            return statuses, alive
        time.sleep(0.02)


def _launched(launcher: codec.Message | None) -> dict[str, dict]:
    fields = launcher.body.get("fields") if launcher is not None else None
    services = fields.get("services") if isinstance(fields, dict) else None
    return services if isinstance(services, dict) else {}


def rows_of(statuses: dict[str, codec.Message], alive: set[str], now_ns: int) -> list[Row]:
    """A row per service: its state and counters from its status, its process and restarts from the launcher's."""
    launched = _launched(statuses.get("launcher"))
    rows = []
    for name in sorted(set(statuses) | alive | set(launched)):
        status, child = statuses.get(name), launched.get(name, {})
        row = Row(name, state="alive, no status" if name in alive else str(child.get("state", "gone")),
                  pid=child.get("pid") or None, restarts=child.get("restarts"))
        if status is not None:
            fields = status.body.get("fields") if isinstance(status.body.get("fields"), dict) else {}
            row.state = str(status.body.get("state", "?"))
            if child.get("state") not in (None, "running"):
                row.state = str(child["state"])            # the launcher saw it exit after that status
            row.overruns = fields.get("overruns")
            if name == "launcher":
                row.pid = fields.get("pid")
            inboxes = fields.get("inboxes")
            if isinstance(inboxes, dict):
                row.drops = sum(int(c.get("dropped_bad", 0)) + int(c.get("dropped_overflow", 0))
                                for c in inboxes.values() if isinstance(c, dict))
            row.age_s = max(0.0, (now_ns - status.stamp_ns) * 1e-9)
        rows.append(row)
    return rows


def format_rows(rows: list[Row]) -> str:
    def cell(v: object) -> str:
        return "-" if v is None else f"{v:.1f} s" if isinstance(v, float) else str(v)
    table = [("service", "state", "pid", "restarts", "overruns", "drops", "status age")]
    table += [(r.name, r.state, cell(r.pid), cell(r.restarts), cell(r.overruns), cell(r.drops), cell(r.age_s))
              for r in rows]
    widths = [max(len(line[i]) for line in table) for i in range(len(table[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(line, widths)).rstrip() for line in table)


def list_services(args: argparse.Namespace) -> int:
    t0 = time.monotonic()
    dep, _ = keys_of(args)
    with connected(args, dep) as bus:
        statuses, alive = survey(bus, args.timeout)
    rows = rows_of(statuses, alive, time.time_ns())
    print(format_rows(rows))
    print(f"{len(rows)} services, asked in {time.monotonic() - t0:.2f} s "
          f"(state, overruns, drops: each service's status; pid, restarts: the launcher's)")
    return 0


# -- hz, bw -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Stats:
    """What arrived on one key within a window: message rate and period (s), throughput and sizes (B)."""
    count: int
    rate_hz: float | None                 # 1 / mean period; None with fewer than 2 messages
    period_mean_s: float | None
    period_min_s: float | None
    period_max_s: float | None
    period_std_s: float | None
    bytes_per_s: float                    # every byte received over the window
    size_mean: float | None
    size_min: int | None
    size_max: int | None


def stats_of(arrivals_ns: list[int], sizes: list[int], window_s: float) -> Stats:
    periods = [(b - a) * 1e-9 for a, b in zip(arrivals_ns, arrivals_ns[1:])]
    mean = statistics.fmean(periods) if periods else None
    return Stats(count=len(arrivals_ns), rate_hz=1.0 / mean if mean else None, period_mean_s=mean,
                 period_min_s=min(periods) if periods else None, period_max_s=max(periods) if periods else None,
                 period_std_s=statistics.pstdev(periods) if periods else None,
                 bytes_per_s=sum(sizes) / window_s if window_s > 0 else 0.0,
                 size_mean=statistics.fmean(sizes) if sizes else None,
                 size_min=min(sizes) if sizes else None, size_max=max(sizes) if sizes else None)


class Arrivals:
    """Arrival times (this process's monotonic clock) and sizes, per concrete key, of one key expression."""

    def __init__(self) -> None:
        self.by_key: dict[str, tuple[list[int], list[int]]] = {}

    def __call__(self, sample: zenoh.Sample) -> None:     # Zenoh's thread: append and return
        times, sizes = self.by_key.setdefault(str(sample.key_expr), ([], []))
        times.append(time.monotonic_ns())
        sizes.append(len(sample.payload))


def measure(bus: Bus, keys: list[str], seconds: float, stop: threading.Event | None = None
            ) -> tuple[dict[str, Arrivals], float]:
    """Listen to every key expression for ``seconds``; the arrivals of each, and the window's length."""
    assert bus.session is not None
    arrivals = {k: Arrivals() for k in keys}
    subs = [bus.session.declare_subscriber(k, arrivals[k]) for k in keys]
    t0 = time.monotonic()
    (stop or threading.Event()).wait(seconds)
    window = time.monotonic() - t0
    for s in subs:
        s.undeclare()
    return arrivals, window


def _measured(args: argparse.Namespace) -> tuple[list[tuple[str, str, Stats | None]], float]:
    """(asked, key, stats) rows for the keys of ``args`` (stats None: no message), and the window in s."""
    dep, keys = keys_of(args)
    resolved = [keys.resolve(k) for k in args.keys]
    with connected(args, dep) as bus:
        arrivals, window = measure(bus, resolved, args.seconds, stop_on_signal())
    rows = []
    for asked, key in zip(args.keys, resolved):
        got = arrivals[key].by_key
        if not got:
            rows.append((asked, key, None))
        for concrete in sorted(got):
            rows.append((asked, concrete, stats_of(*got[concrete], window)))
    return rows, window


def _table(header: tuple[str, ...], lines: list[tuple[str, ...]]) -> str:
    widths = [max(len(line[i]) for line in [header, *lines]) for i in range(len(header))]
    return "\n".join("  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(line, widths))).rstrip()
                     for line in [header, *lines])


def _num(v: float | None, scale: float = 1.0, digits: int = 2) -> str:
    return "-" if v is None else f"{v * scale:.{digits}f}"


def _check_silent(rows: list[tuple[str, str, Stats | None]], seconds: float) -> None:
    """:class:`NothingMatched` naming the keys that got no message, if any."""
    silent = [key for _, key, st in rows if st is None]
    if silent:
        raise NothingMatched(f"nothing published on {', '.join(silent)} within {seconds:g} s "
                             f"(tandem list shows what runs)")


def hz(args: argparse.Namespace) -> int:
    rows, window = _measured(args)
    lines = [(key, "0", *["-"] * 5) if st is None else
             (key, str(st.count), _num(st.rate_hz), _num(st.period_mean_s, 1e3), _num(st.period_min_s, 1e3),
              _num(st.period_max_s, 1e3), _num(st.period_std_s, 1e3)) for _, key, st in rows]
    print(_table(("key", "msgs", "rate Hz", "mean ms", "min ms", "max ms", "std ms"), lines))
    print(f"over {window:.1f} s; periods between arrivals here")
    _check_silent(rows, args.seconds)
    return 0


def bw(args: argparse.Namespace) -> int:
    rows, window = _measured(args)
    lines = [(key, "0", *["-"] * 4) if st is None else
             (key, str(st.count), _num(st.bytes_per_s, digits=0), _num(st.size_mean, digits=0), str(st.size_min),
              str(st.size_max)) for _, key, st in rows]
    print(_table(("key", "msgs", "B/s", "mean B", "min B", "max B"), lines))
    print(f"over {window:.1f} s")
    _check_silent(rows, args.seconds)
    return 0


# -- info --------------------------------------------------------------------------------------------


def declared_by(statuses: dict[str, codec.Message], key: str) -> dict[str, list[str]]:
    """Which services declare a key expression intersecting ``key``: per role (publishes, subscribes,
    serves, asks), the services' names, as they state in their status."""
    target = zenoh.KeyExpr(key)
    roles: dict[str, list[str]] = {"publishes": [], "subscribes": [], "serves": [], "asks": []}
    for name, status in sorted(statuses.items()):
        fields = status.body.get("fields")
        declared = fields.get("declared") if isinstance(fields, dict) else None
        if not isinstance(declared, dict):
            continue
        for role, names in roles.items():
            if any(target.intersects(zenoh.KeyExpr(k)) for k in declared.get(role, [])):
                names.append(name)
    return roles


def info(args: argparse.Namespace) -> int:
    dep, keys = keys_of(args)
    key = keys.resolve(args.key)
    name = keys.name_of(key)
    topic = BY_NAME.get(name) if name else None
    with connected(args, dep) as bus:
        assert bus.session is not None
        arrivals = Arrivals()
        sub = bus.session.declare_subscriber(key, arrivals)
        t0 = time.monotonic()
        statuses, _ = survey(bus)
        stop_on_signal().wait(max(0.0, args.seconds - (time.monotonic() - t0)))
        window = time.monotonic() - t0
        sub.undeclare()
    roles = declared_by(statuses, key)
    out = [("key", key + (f"  ({name})" if name else ""))]
    if topic is not None:
        schema = topic.request.SCHEMA if isinstance(topic, Query) else topic.type.SCHEMA
        fields = ", ".join(f"{f} {spec.kind}" for f, spec in SCHEMAS[schema].items())
        out += [("schema", f"{schema}: {fields}"), ("meaning", topic.doc)]
        if isinstance(topic, Query):
            reply = topic.reply.SCHEMA
            out.append(("reply", f"{reply}: " + ", ".join(f"{f} {spec.kind}" for f, spec in SCHEMAS[reply].items())))
        else:
            out.append(("frame", topic.frame or "-"))
    else:
        out.append(("schema", "- (not a key of the topic table; tandem keys lists them)"))
    if isinstance(topic, Query):
        out += [("served by", ", ".join(roles["serves"]) or "-"), ("asked by", ", ".join(roles["asks"]) or "-")]
    else:
        out += [("publishers", ", ".join(roles["publishes"]) or "-"),
                ("subscribers", ", ".join(roles["subscribes"]) or "-")]
    got = arrivals.by_key
    if isinstance(topic, Query):
        pass                                   # asked, not published: no rate
    elif got:
        for concrete in sorted(got):
            st = stats_of(*got[concrete], window)
            rate = f"{st.rate_hz:.2f} Hz" if st.rate_hz else "one message"
            label = "rate" if len(got) == 1 else f"rate {concrete}"
            out.append((label, f"{rate}, {st.size_mean:.0f} B a message ({st.count} in {window:.1f} s)"))
    else:
        out.append(("rate", f"no message in {window:.1f} s"))
    width = max(len(k) for k, _ in out)
    print("\n".join(f"{k.ljust(width)}  {v}" for k, v in out))
    print(f"(publishers and subscribers: as the {len(statuses)} running services declare them in their status)")
    return 0


def exit_code(exc: TandemError) -> int:
    """The exit code of a deliberate error (see the module docstring)."""
    return getattr(exc, "exit_code", USER_ERROR)


def fail(exc: TandemError) -> int:
    print(f"tandem: {exc}", file=sys.stderr)
    return exit_code(exc)
