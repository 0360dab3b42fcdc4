"""``tandem router CONFIG``: the Zenoh router of a client-mode deployment.

A secured deployment (deploy/multihost/, docs/deploy.md) has no peer-to-peer
path: every process is a client of one router, which authenticates each link
(TLS with mutual authentication, user/password) and applies the
access-control list of its config. There is no ``zenohd`` in the Python
wheel, so this is one: a Zenoh session in router mode from ``CONFIG`` (a
JSON5 Zenoh config), open until SIGINT or SIGTERM. ``--credentials DIR``
takes the CA, the router's certificate and key and the user dictionary from
a ``tandem certs`` folder, and ``--listen`` replaces the endpoints (a test's
free port, another host's address). It logs one line when it is ready.
"""

from __future__ import annotations

import json
import logging
import signal
import threading
from pathlib import Path

import zenoh

from shared.errors import ConfigError

log = logging.getLogger("router")


def router_config(path: str | Path, credentials: str | Path | None = None,
                  listen: list[str] | None = None) -> zenoh.Config:
    """The router's Zenoh config: ``path`` with the credentials and listen endpoints replaced if given;
    a ConfigError in one line for a file that does not load, or a TLS file that is not there."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    try:
        cfg = zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ConfigError(f"{path}: not a valid Zenoh config: {exc}") from None
    cfg.insert_json5("mode", '"router"')
    if listen:
        cfg.insert_json5("listen/endpoints", json.dumps(listen))
    if credentials is not None:
        folder = Path(credentials)
        for key, name in (("transport/link/tls/root_ca_certificate", "ca.pem"),
                          ("transport/link/tls/listen_certificate", "router.pem"),
                          ("transport/link/tls/listen_private_key", "router.key"),
                          ("transport/auth/usrpwd/dictionary_file", "users.txt")):
            cfg.insert_json5(key, json.dumps(str(folder / name)))
    for key in ("transport/link/tls/root_ca_certificate", "transport/link/tls/listen_certificate",
                "transport/link/tls/listen_private_key", "transport/auth/usrpwd/dictionary_file"):
        value = json.loads(cfg.get_json(key))
        if value is not None and not Path(value).is_file():
            raise ConfigError(f"{path}: {key.replace('/', '.')}: no file {value} "
                              f"(make the credentials with `tandem certs --out {Path(value).parent}`)")
    return cfg


def describe(cfg: zenoh.Config) -> str:
    """What the router enforces, in a few words."""
    get = lambda key: json.loads(cfg.get_json(key))    # noqa: E731
    parts = []
    if get("transport/link/tls/enable_mtls"):
        parts.append("mutual TLS")
    if get("transport/auth/usrpwd/dictionary_file"):
        parts.append("user/password")
    acl = get("access_control")
    if acl.get("enabled"):
        parts.append(f"access control: {len(acl.get('rules') or [])} rules, default {acl['default_permission']}")
    return ", ".join(parts) or "no authentication, no access control"


def run_router(path: str | Path, credentials: str | Path | None = None, listen: list[str] | None = None,
               stop: threading.Event | None = None) -> int:
    """Serve until SIGINT/SIGTERM (or ``stop``); 0."""
    cfg = router_config(path, credentials, listen)
    stop = stop or threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    endpoints = json.loads(cfg.get_json("listen/endpoints"))
    try:
        session = zenoh.open(cfg)
    except zenoh.ZError as exc:
        raise ConfigError(f"{path}: the router cannot start on {endpoints}: {str(exc).split(' at ')[0]}") from None
    with session:
        log.info("router ready on %s (%s)", ", ".join(endpoints) if isinstance(endpoints, list) else endpoints,
                 describe(cfg))
        while not stop.wait(0.5):
            pass
        log.info("router stopping")
    return 0
