"""A node's heavy work on a child process of its own: CPU beside the node's handlers, without sharing its GIL.

The simulated camera renders its next frame while the other processes of the
deployment run their rounds (docs/clock.md §2); on a thread of the camera's
own process the rendering's Python would hold up every acknowledgement the
camera owes the clock meanwhile. :class:`Offloaded` builds one object in a
spawned child (``factory(*args)``, everything picklable) and calls its
methods there, one at a time and in order, so the object's state (a
generator, a cache) goes through the same calls as it would in the parent::

    worker = Offloaded(Renderer, settings)
    pending = worker.call("render", scene)      # returns at once
    ...
    image = pending.result()                    # waits for it (a worker that died: OffloadError)

Calls are answered in the order they were made; :meth:`Pending.result` of a
call collects those before it. The child ignores SIGINT (its parent stops
it: :meth:`close`) and exits when its parent's end of the pipe closes, so a
killed parent leaves no child behind. It runs with the parent's OpenCV thread
count (a launch option).
"""

from __future__ import annotations

import multiprocessing
import signal
import traceback
from collections.abc import Callable
from typing import Any

import cv2

from shared.errors import TandemError


class OffloadError(TandemError):
    """The child process failed a call, or is gone."""


class Pending:
    """One call's answer, to be collected."""

    def __init__(self, worker: Offloaded, n: int):
        self._worker, self._n = worker, n
        self._answer: tuple[bool, Any] | None = None

    def result(self) -> Any:
        if self._answer is None:
            self._answer = self._worker._answer(self._n)
        ok, value = self._answer
        if not ok:
            raise OffloadError(f"{self._worker.name}: {value}")
        return value


class Offloaded:
    def __init__(self, factory: Callable[..., Any], *args: Any, name: str = "offload"):
        ctx = multiprocessing.get_context("spawn")    # never fork a process that runs Zenoh's threads
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, factory, args, cv2.getNumThreads()), name=name,
                                 daemon=True)
        self._proc.start()
        child.close()
        self.name = name
        self._sent = self._got = 0
        self._answers: dict[int, tuple[bool, Any]] = {}

    def call(self, method: str, *args: Any) -> Pending:
        try:
            self._conn.send((method, args))
        except (OSError, ValueError) as exc:
            raise OffloadError(f"{self.name}: the worker process is gone ({exc})") from None
        self._sent += 1
        return Pending(self, self._sent)

    def _answer(self, n: int) -> tuple[bool, Any]:
        while self._got < n:
            try:
                answer = self._conn.recv()
            except (EOFError, OSError) as exc:
                raise OffloadError(f"{self.name}: the worker process exited "
                                   f"(exit code {self._proc.exitcode})") from exc
            self._got += 1
            self._answers[self._got] = answer
        return self._answers.pop(n)

    def close(self) -> None:
        self._conn.close()
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(2.0)


def _serve(conn, factory: Callable[..., Any], args: tuple, cv_threads: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    cv2.setNumThreads(cv_threads)                 # the parent's (a launch option), not OpenCV's default
    obj = factory(*args)
    while True:
        try:
            method, call_args = conn.recv()
        except (EOFError, OSError):
            return
        try:
            answer = (True, getattr(obj, method)(*call_args))
        except Exception as exc:            # the caller raises it; the worker serves on
            answer = (False, f"{method} failed: {exc!r}\n{traceback.format_exc(limit=4)}")
        try:
            conn.send(answer)
        except (OSError, ValueError):
            return
