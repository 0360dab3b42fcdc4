"""The bus: a Zenoh session opened from the deploy file.

* ``Bus(config, service)`` opens the session (peer on loopback, multicast
  scouting off by default) and declares the service's liveliness token.
* ``bus.publisher(key, schema)`` declares a publisher whose ``put`` encodes
  the body with a header (source stamp, frame, sequence).
* ``bus.request(key, schema, body, timeout_s)`` asks a queryable.

Services do not use it directly: :func:`shared.serving.serve` binds their node
to it. The tools (``tandem echo``, the benchmarks) read it through
``bus.subscribe(key)``, an :class:`Inbox`: the Zenoh callback only decodes and
appends to a bounded deque, so a slow reader never stalls the session; bad
payloads are counted per key and logged once in a while, never raised.

Two topologies (docs/deploy.md). The default is peer to peer on loopback: the
launcher's hub is a discovery endpoint, the services learn each other by gossip.
A secured deployment (``credentials_dir`` set) is client mode only: every
process connects to a Zenoh router over TLS with mutual authentication and
user/password, presenting its *identity* (the service's name, or ``launcher``,
``tools``...) as its certificate's common name and user name, which the
router's access-control list matches. Such a process listens on nothing and
gossips nothing, so no path bypasses the router.

Always use the bus as a context manager: a Zenoh session left open keeps the
process alive (PLATFORM-NOTES).
"""

from __future__ import annotations

import collections
import json
import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import zenoh

from shared import codec
from shared.errors import ConfigError, DecodeError, TandemError
from shared.keys import Keys

log = logging.getLogger(__name__)


# a client that lost its router looks for it again after 0.25 s, then at least once a second (Zenoh's
# default backs off to 4 s: data resumed ~3 s after a router down for 6 s came back, ~0.1 s with this)
CLIENT_RETRY = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2.0}


@dataclass(frozen=True)
class BusConfig:
    """``[bus]`` of a deploy file."""
    namespace: str = "tandem"
    mode: Literal["peer", "client", "router"] = "peer"   # client: through the router(s) of ``connect``
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])   # client mode: none
    connect: list[str] = field(default_factory=list)
    multicast_scouting: bool = False
    lease_ms: int = 2000
    hub_port: int = 7447            # loopback port of the launcher's discovery hub (0: any free port; peer mode)
    zenoh_config_file: str = ""     # optional JSON5 Zenoh config applied first
    credentials_dir: str = ""       # secured: ca.pem and each identity's <name>.pem/.key/.password (tandem certs)
    connect_timeout_ms: int = 10000  # client mode: how long opening waits for a router (-1: for ever)

    @property
    def secured(self) -> bool:
        return bool(self.credentials_dir)

    def validate(self) -> None:
        Keys(self.namespace)
        for ep in [*self.listen, *self.connect]:
            if "/" not in ep:
                raise ValueError(f"endpoint {ep!r} must look like tcp/127.0.0.1:7447")
        if self.mode == "client" and not self.connect:
            raise ValueError("mode = \"client\" needs the router's endpoint in connect, e.g. "
                             "connect = [\"tls/localhost:7448\"] (or mode = \"peer\" with the launcher's hub)")
        if self.connect_timeout_ms < -1:
            raise ValueError(f"connect_timeout_ms must be >= -1 (-1: wait for ever), got {self.connect_timeout_ms}")
        if self.secured:
            if self.mode != "client":
                raise ValueError(f"credentials_dir is set: mode must be \"client\" (through the router), "
                                 f"got {self.mode!r}")
            if self.listen:
                raise ValueError(f"credentials_dir is set: listen must be [] (a secured process listens on "
                                 f"nothing), got {self.listen}")
            if self.multicast_scouting:
                raise ValueError("credentials_dir is set: multicast_scouting must be false")
            plain = [ep for ep in self.connect if not ep.startswith("tls/")]
            if plain:
                raise ValueError(f"credentials_dir is set: every connect endpoint must be tls/HOST:PORT, "
                                 f"got {plain[0]!r}")

    def credentials(self, identity: str) -> dict[str, Path]:
        """The files of ``identity`` in ``credentials_dir``; ConfigError naming the first one missing."""
        folder = Path(self.credentials_dir)
        files = {"ca": folder / "ca.pem", "cert": folder / f"{identity}.pem", "key": folder / f"{identity}.key",
                 "password": folder / f"{identity}.password"}
        for path in files.values():
            if not path.is_file():
                raise ConfigError(f"bus.credentials_dir: no {path} for identity {identity!r} "
                                  f"(make them with `tandem certs --out {folder}`)")
        return files

    def zenoh_config(self, identity: str = "") -> zenoh.Config:
        """The Zenoh config of a session; ``identity`` names the credentials of a secured one."""
        cfg = zenoh.Config.from_file(self.zenoh_config_file) if self.zenoh_config_file else zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        if self.listen or self.mode != "client":
            cfg.insert_json5("listen/endpoints", json.dumps(self.listen))
        cfg.insert_json5("connect/endpoints", json.dumps(self.connect))
        cfg.insert_json5("transport/link/tx/lease", json.dumps(self.lease_ms))
        if self.mode == "client":
            cfg.insert_json5("connect/timeout_ms", json.dumps(self.connect_timeout_ms))
            cfg.insert_json5("connect/retry", json.dumps(CLIENT_RETRY))
        if self.secured:
            if not identity:
                raise ConfigError("bus.credentials_dir is set: a session needs an identity")
            files = self.credentials(identity)
            for key, value in (("scouting/gossip/enabled", False),
                               ("transport/link/tls/root_ca_certificate", str(files["ca"])),
                               ("transport/link/tls/enable_mtls", True),
                               ("transport/link/tls/connect_certificate", str(files["cert"])),
                               ("transport/link/tls/connect_private_key", str(files["key"])),
                               ("transport/link/tls/verify_name_on_connect", True),
                               ("transport/auth/usrpwd/user", identity),
                               ("transport/auth/usrpwd/password", files["password"].read_text().strip())):
                cfg.insert_json5(key, json.dumps(value))
        return cfg


class BusUnreachable(TandemError):
    """A client-mode session found no router to connect to."""


class Publisher:
    """A declared publisher that encodes bodies under one schema."""

    def __init__(self, pub: zenoh.Publisher, schema: str, frame: str):
        self._pub, self.schema, self.frame, self.seq = pub, schema, frame, 0

    def put(self, body: dict[str, Any], stamp_ns: int, frame: str | None = None) -> None:
        self.seq += 1
        self._pub.put(codec.encode(self.schema, body, stamp_ns, self.frame if frame is None else frame, self.seq))

    def put_raw(self, payload: bytes) -> None:
        """Publish an already encoded payload (replay)."""
        self._pub.put(payload)

    @property
    def matched(self) -> bool:
        return bool(self._pub.matching_status.matching)


class Inbox:
    """Decoded messages from one subscription, waiting for the service loop."""

    def __init__(self, key: str, schema: str | None, depth: int, raw: bool = False):
        self.key, self.schema, self.raw = key, schema, raw
        self._q: collections.deque = collections.deque(maxlen=depth)
        self._cv = threading.Condition()
        self.received = self.dropped_bad = self.dropped_overflow = 0
        self._last_warn = 0.0

    def _on_sample(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        self.received += 1
        if self.raw:
            item: tuple = (str(sample.key_expr), payload, time.time_ns())
        else:
            try:
                item = (str(sample.key_expr), codec.decode(payload, self.schema))
            except DecodeError as exc:
                self.dropped_bad += 1
                now = time.monotonic()
                if now - self._last_warn > 5.0:
                    self._last_warn = now
                    log.warning("dropped bad payload on %s (%d so far): %s", sample.key_expr, self.dropped_bad, exc)
                return
        with self._cv:
            if len(self._q) == self._q.maxlen:
                self.dropped_overflow += 1
            self._q.append(item)
            self._cv.notify()

    def drain(self) -> list:
        """All waiting items, oldest first: (key, Message), or (key, bytes, receive_ns) when raw."""
        with self._cv:
            items = list(self._q)
            self._q.clear()
        return items

    def messages(self) -> list[codec.Message]:
        return [item[1] for item in self.drain()]

    def latest(self) -> codec.Message | None:
        items = self.drain()
        return items[-1][1] if items else None

    def wait(self, timeout: float) -> bool:
        """Block until something is waiting or ``timeout`` s pass."""
        with self._cv:
            return self._cv.wait_for(lambda: bool(self._q), timeout)

    def counters(self) -> dict[str, int]:
        return {"received": self.received, "dropped_bad": self.dropped_bad, "dropped_overflow": self.dropped_overflow}


class RequestError(TandemError):
    """A query that got no reply, an error reply, or a reply that does not decode."""


class NotServed(RequestError):
    """A query that nobody answered at once: no queryable serves the key (its service is down or restarting)."""


class Bus:
    """One service's view of the bus."""

    def __init__(self, config: BusConfig, service: str, identity: str = "", alive_at_open: bool = True):
        """``identity``: whose credentials a secured session presents (default: ``service``).
        ``alive_at_open``: declare the liveliness token with the session; False leaves it to :meth:`announce`
        (a service's runner, once every subscription and queryable of its node is declared)."""
        self.config, self.service, self.keys = config, service, Keys(config.namespace)
        self.identity = identity or service
        self.alive_at_open = alive_at_open
        self.session: zenoh.Session | None = None
        self._token = None
        self._subs: list[tuple[zenoh.Subscriber, Inbox]] = []

    def __enter__(self) -> Bus:
        cfg = self.config.zenoh_config(self.identity)
        try:
            self.session = zenoh.open(cfg)
        except zenoh.ZError as exc:
            if self.config.mode != "client":
                raise
            raise BusUnreachable(f"no router reachable at {', '.join(self.config.connect)} within "
                                 f"{self.config.connect_timeout_ms} ms, or it refused {self.identity!r} "
                                 f"({str(exc).split(' at ')[0]})") from None
        if self.alive_at_open:
            self.announce()
        return self

    def announce(self) -> None:
        """Declare the service's liveliness token (once): it is there to be seen only after what the session
        declared before it (a peer learns a session's declarations in the order they were made)."""
        assert self.session is not None, "open the bus first"
        if self._token is None:
            self._token = self.session.liveliness().declare_token(self.keys.alive(self.service))

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.session is None:
            return
        for sub, _ in self._subs:
            try:
                sub.undeclare()
            except zenoh.ZError:
                pass
        try:
            if self._token is not None:
                self._token.undeclare()
        except zenoh.ZError:
            pass
        self.session.close()
        self.session = None

    def publisher(self, key: str, schema: str, frame: str = "") -> Publisher:
        assert self.session is not None, "open the bus first"
        return Publisher(self.session.declare_publisher(key), schema, frame)

    def subscribe(self, key: str, schema: str | None = None, depth: int = 1000, latest: bool = False,
                  raw: bool = False) -> Inbox:
        """Subscribe ``key``; ``latest`` keeps only the newest; ``raw`` skips decoding."""
        assert self.session is not None, "open the bus first"
        inbox = Inbox(key, schema, 1 if latest else depth, raw)
        sub = self.session.declare_subscriber(key, inbox._on_sample)
        self._subs.append((sub, inbox))
        return inbox

    def request(self, key: str, schema: str, body: dict[str, Any], timeout_s: float) -> codec.Message:
        """Send a query and return the first reply, decoded; raise RequestError on none or an error reply."""
        assert self.session is not None, "open the bus first"
        t0 = time.monotonic()
        replies = self.session.get(key, payload=codec.encode(schema, body, time.time_ns()), timeout=timeout_s)
        for reply in replies:
            if reply.ok is not None:
                try:
                    return codec.decode(reply.ok.payload.to_bytes())
                except DecodeError as exc:
                    raise RequestError(f"{key}: bad reply: {exc}") from None
            raise RequestError(f"{key}: {reply.err.payload.to_string()}")
        if time.monotonic() - t0 < 0.5 * timeout_s:         # the get ended before its time: nobody serves the key
            raise NotServed(f"{key}: nobody serves it (is the service running?)")
        raise RequestError(f"{key}: no reply within {timeout_s:g} s")

    def inbox_counters(self) -> dict[str, dict[str, int]]:
        return {inbox.key: inbox.counters() for _, inbox in self._subs}
