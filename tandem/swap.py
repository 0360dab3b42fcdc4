"""``tandem swap SERVICE --backend B [--set KEY=VALUE ...]``: one driver of a running deployment on another backend.

The launcher serves the swap (``service/launcher/swap``, docs/bus.md; :meth:`tandem.launcher.Launcher.swap`):
it builds the service's new section here (:func:`swapped_section`: the section it runs, with
the backend and the ``--set`` keys replaced) and checks it against the service's config class
before it stops anything, so that an unknown backend, an unknown key or a bad value is refused
with the key named while the old process goes on. Only the drivers (``camera``, ``wheels``,
``ir``) can be swapped: the rest of the system cannot tell which backend runs.

This command sends the request to the deployment's launcher (``--port``: the hub of the
deployment, as for the other live tools; in a secured deployment it connects as the operator,
``teleop``, the one identity the router lets ask a swap) and prints the answer in one line:
exit 0 when the new process is alive, 1 when the swap was refused or rolled back (the old
backend runs again) or nothing runs there.

A ``--set`` value is read as a TOML value when it is one (``rate_hz=30``, ``replay.loop=true``,
``sources=["teleop"]``), else as text (``hardware.port=/dev/ttyACM1``). A path is taken as it
is by the driver process, whose working folder is the launcher's.
"""

from __future__ import annotations

import argparse
import copy
import importlib
import json
import sys
import tomllib
from typing import Any

from shared.bus import RequestError
from shared.config import from_dict
from shared.errors import ConfigError
from shared.messages import SWAPPABLE, LauncherEvent
from shared.topics import DRIVER_SWAP

#: how long ``tandem swap`` waits for the launcher's answer: the old process's stop (its grace), the new one's
#: start, and a roll-back's stop and start again
TIMEOUT_S = 60.0


def parse_settings(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` items as a map of dotted keys to values (a TOML value, else the text)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. hardware.port=/dev/ttyACM1")
        text = text.strip()
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        out[key.strip()] = value
    return out


def swapped_section(section: dict[str, Any], backend: str, settings: dict[str, Any]) -> dict[str, Any]:
    """``section`` (a service's, with its ``launch`` table) with ``backend`` and each dotted key of
    ``settings`` replaced (a sub-table made where there is none); the original is left alone."""
    out = copy.deepcopy(section)
    for dotted, value in settings.items():
        first = dotted.split(".", 1)[0]
        if first in ("backend", "launch"):
            raise ConfigError(f"--set {dotted}: " + ("give the backend as --backend" if first == "backend" else
                                                     "a swap does not change how the launcher runs the service"))
        *parents, last = dotted.split(".")
        table = out
        for part in parents:
            if not isinstance(table.get(part), dict):
                table[part] = {}
            table = table[part]
        table[last] = value
    out["backend"] = backend
    return out


def check_swap(name: str, module: str, section: dict[str, Any]) -> Any:
    """The service's config from its new ``section``; ConfigError naming the key (``services.<name>.<key>``)."""
    if name not in SWAPPABLE:
        raise ConfigError(f"{name}: only a driver can be swapped ({', '.join(SWAPPABLE)})")
    config_cls = importlib.import_module(f"{module}.config").CONFIG
    return from_dict(config_cls, {k: v for k, v in section.items() if k != "launch"}, f"services.{name}")


def describe(event: LauncherEvent) -> str:
    """A swap's answer in one line."""
    changed = "".join(f" {k}={v if isinstance(v, str) else json.dumps(v)}" for k, v in event.settings.items())
    return f"{event.service}: {event.previous} -> {event.backend}{changed} (pid {event.pid}; {event.detail})"


def main(args: argparse.Namespace) -> int:
    from tandem.introspect import connected, keys_of

    dep, keys = keys_of(args)
    settings = parse_settings(args.set)
    with connected(args, dep, identity="teleop") as bus:       # secured: the operator's (router.json5)
        try:
            reply = bus.request(keys.of(DRIVER_SWAP), DRIVER_SWAP.request.SCHEMA,
                                {"service": args.service, "backend": args.backend, "settings": settings},
                                args.timeout)
        except RequestError as exc:
            print(f"tandem swap: {str(exc).removeprefix(keys.of(DRIVER_SWAP) + ': ')}", file=sys.stderr)
            return 1
    if reply.schema != LauncherEvent.SCHEMA:
        print(f"tandem swap: a {reply.schema!r} reply, not {LauncherEvent.SCHEMA!r}", file=sys.stderr)
        return 1
    print(describe(LauncherEvent.from_body(reply.stamp_ns, reply.body)), flush=True)
    return 0
