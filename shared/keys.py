"""Every key expression of the bus, built under one namespace from the topic table.

Nothing else in the code spells a key by hand: the paths are
:mod:`shared.topics`'s, and ``docs/bus.md`` (``tandem keys --markdown``) lists
them with their message schemas.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from functools import lru_cache

from shared.errors import UnknownKeyError
from shared.topics import ALL, IR_CMDS, WHEEL_CMDS, Query, Topic, schema_of

# name -> (path under the namespace, schema carried, one-line meaning), from the topic table
KEYS: dict[str, tuple[str, str, str]] = {t.name: (t.path, schema_of(t), t.doc) for t in ALL}
# a command family's name -> every source's key (``tandem echo wheel_cmd`` shows them all)
FAMILIES: dict[str, str] = {name: next(iter(family.values())).path.rsplit("/", 1)[0] + "/*"
                            for name, family in (("wheel_cmd", WHEEL_CMDS), ("ir_cmd", IR_CMDS))}
_NAME_OF_PATH = {path: name for name, (path, _, _) in KEYS.items()}


@dataclass(frozen=True)
class Keys:
    """Key expressions under ``namespace`` (default ``tandem``)."""

    namespace: str = "tandem"

    def __post_init__(self) -> None:
        ns = self.namespace
        if not ns or ns.startswith("/") or ns.endswith("/") or any(c in ns for c in "*$?#"):
            raise ValueError(f"bad namespace {ns!r}")

    def __getattr__(self, name: str) -> str:
        try:
            path = KEYS[name][0]
        except KeyError:
            raise AttributeError(f"no bus key named {name!r}") from None
        return f"{self.namespace}/{path}"

    def of(self, topic: Topic | Query) -> str:
        """The key expression of a topic."""
        return f"{self.namespace}/{topic.path}"

    def status_of(self, service: str) -> str:
        return f"{self.namespace}/service/{service}/status"

    @property
    def clock(self) -> str:
        """Where the simulation clock's traffic lies (shared.lockstep; docs/clock.md)."""
        return f"{self.namespace}/clock"

    def clock_go(self, service: str) -> str:
        """The coordinator's go of a round, to one of its members."""
        return f"{self.namespace}/clock/go/{service}"

    def clock_ack(self, service: str) -> str:
        """A service's acknowledgements of the simulation clock's phases (``*``: everyone's)."""
        return f"{self.namespace}/clock/ack/{service}"

    def alive(self, service: str) -> str:
        """Liveliness token of a running service."""
        return f"{self.namespace}/alive/{service}"

    @property
    def alive_all(self) -> str:
        return f"{self.namespace}/alive/*"

    @property
    def everything(self) -> str:
        return f"{self.namespace}/**"

    def resolve(self, text: str) -> str:
        """The key expression a user means: a short name (``ticks``; ``wheel_cmd``, ``ir_cmd``: every command
        source's key), a path with or without the
        namespace (``karel/pose``, ``tandem/karel/pose``; wildcards and status keys allowed).

        Raises :class:`~shared.errors.UnknownKeyError` naming the closest names and paths.
        """
        if text in KEYS:
            return getattr(self, text)
        if text in FAMILIES:
            return f"{self.namespace}/{FAMILIES[text]}"
        rel = text.removeprefix(self.namespace + "/")
        if rel in _NAME_OF_PATH or any(c in rel for c in "*$") or rel.startswith(("service/", "alive/")):
            return f"{self.namespace}/{rel}"
        close = difflib.get_close_matches(rel, [*KEYS, *_NAME_OF_PATH], n=3, cutoff=0.5)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise UnknownKeyError(f"no bus key {text!r}{hint} (`tandem keys` lists the names and keys)")

    def name_of(self, key: str) -> str | None:
        """Inverse lookup: the KEYS name of a concrete key, or None."""
        return _name_of(self.namespace, key)

    def schema_of(self, key: str) -> str | None:
        name = self.name_of(key)
        return KEYS[name][1] if name else None


@lru_cache(maxsize=1024)
def _name_of(namespace: str, key: str) -> str | None:
    rel = key.removeprefix(namespace + "/")
    if rel in _NAME_OF_PATH:
        return _NAME_OF_PATH[rel]
    if rel.startswith("service/") and rel.endswith("/status"):
        return "service_status"
    return None
