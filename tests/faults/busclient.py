"""What the fault tests ask a launched deployment: statuses by query, concurrent plan requests."""

from __future__ import annotations

import threading
import time

import zenoh

from shared import codec
from shared.keys import Keys

K = Keys()


def status(session: zenoh.Session, service: str, timeout_s: float = 5.0) -> dict | None:
    """The latest health status fields of ``service`` (``launcher`` for the launcher's), or None."""
    for reply in session.get(K.status_of(service), timeout=timeout_s):
        if reply.ok is not None:
            return codec.decode(reply.ok.payload.to_bytes())["fields"]
    return None


def services(session: zenoh.Session) -> dict[str, dict]:
    """The launcher's view: service name -> {pid, state, restarts, exit_codes}."""
    return (status(session, "launcher") or {}).get("services", {})


def inbox_total(fields: dict, counter: str) -> int:
    return sum(c.get(counter, 0) for c in fields.get("inboxes", {}).values())


class Ask:
    """One query in a thread: ``outcome`` "ok" (a decoded reply), "error: <text>" or "none"; ``seconds``."""

    def __init__(self, session: zenoh.Session, key: str, payload: bytes, timeout_s: float):
        self.outcome, self.seconds, self.reply = "none", 0.0, None
        self._thread = threading.Thread(target=self._run, args=(session, key, payload, timeout_s), daemon=True)
        self._thread.start()

    def _run(self, session, key, payload, timeout_s):
        t0 = time.monotonic()
        for reply in session.get(key, payload=payload, timeout=timeout_s):
            if reply.ok is not None:
                self.reply = codec.decode(reply.ok.payload.to_bytes())
                self.outcome = "ok"
            else:
                self.outcome = "error: " + reply.err.payload.to_string()
            break
        self.seconds = time.monotonic() - t0

    def wait(self, timeout_s: float) -> Ask:
        self._thread.join(timeout_s)
        return self
