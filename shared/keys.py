"""Every key expression of the bus, built under one namespace from the topic table.

Nothing else in the code spells a key by hand: the paths are
:mod:`shared.topics`'s, and ``docs/bus.md`` (``tandem keys --markdown``) lists
them with their message schemas.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from shared.topics import ALL, Query, Topic, schema_of

# name -> (path under the namespace, schema carried, one-line meaning), from the topic table
KEYS: dict[str, tuple[str, str, str]] = {t.name: (t.path, schema_of(t), t.doc) for t in ALL}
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

    def alive(self, service: str) -> str:
        """Liveliness token of a running service."""
        return f"{self.namespace}/alive/{service}"

    @property
    def alive_all(self) -> str:
        return f"{self.namespace}/alive/*"

    @property
    def everything(self) -> str:
        return f"{self.namespace}/**"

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
