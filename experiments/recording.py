"""An experiment's Rerun recording, with the same entities and layout as a live run's."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import rerun as rr

from services.recorder.blueprint import default_blueprint
from services.recorder.core import RerunLogger
from shared.arena import Arena
from shared.codec import Message
from shared.keys import KEYS, Keys
from shared.models import Models

LogTo = Callable[[str, int, dict], None]


@contextmanager
def recording(path: Path, recording_id: str, models: Models, arena: Arena) -> Iterator[LogTo]:
    """Yield ``log_to(key name, stamp_ns, body)``: what the bus would carry, drawn as the recorder draws it."""
    rec = rr.RecordingStream("tandem", recording_id=recording_id)
    rec.save(path, default_blueprint=default_blueprint())
    logger, keys = RerunLogger(rec, Keys(), models, arena), Keys()

    def log_to(name: str, stamp_ns: int, body: dict) -> None:
        logger.handle(getattr(keys, name), Message(KEYS[name][1], stamp_ns, "world", 0, body))

    try:
        yield log_to
    finally:
        rec.flush()
        rec.disconnect()
