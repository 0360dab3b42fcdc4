"""shared.offload: one object in a child process, its methods called in order, failures as clear errors."""

from __future__ import annotations

import os
import signal
import time

import pytest

from shared.offload import Offloaded, OffloadError


class Counter:
    """State that only the calls' order decides."""

    def __init__(self, start: int):
        self.n = start

    def add(self, k: int) -> tuple[int, int]:
        self.n += k
        return self.n, os.getpid()

    def fail(self) -> None:
        raise ValueError("no such thing")

    def die(self) -> None:
        os._exit(3)


def test_calls_run_in_the_child_in_order_and_their_answers_come_back_to_each():
    worker = Offloaded(Counter, 10, name="counter")
    try:
        first, second, third = worker.call("add", 1), worker.call("add", 2), worker.call("add", 3)
        assert third.result()[0] == 16                       # collecting the last collects the ones before it
        assert first.result()[0] == 11 and second.result()[0] == 13
        assert third.result()[1] != os.getpid()              # not this process
    finally:
        worker.close()


def test_a_failing_call_is_an_error_naming_it_and_the_worker_serves_on():
    worker = Offloaded(Counter, 0, name="counter")
    try:
        with pytest.raises(OffloadError, match="counter: fail failed: ValueError"):
            worker.call("fail").result()
        assert worker.call("add", 5).result()[0] == 5
    finally:
        worker.close()


def test_a_worker_that_dies_is_an_error_not_a_hang():
    worker = Offloaded(Counter, 0, name="counter")
    try:
        with pytest.raises(OffloadError, match="counter: the worker process exited"):
            worker.call("die").result()
        with pytest.raises(OffloadError):
            worker.call("add", 1).result()
    finally:
        worker.close()


def test_the_child_ignores_ctrl_c_and_stops_with_its_parent():
    worker = Offloaded(Counter, 0, name="counter")
    child = worker.call("add", 0).result()[1]
    os.kill(child, signal.SIGINT)                           # the terminal's Ctrl-C reaches the whole group
    assert worker.call("add", 1).result()[0] == 1
    worker.close()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and _alive(child):
        time.sleep(0.05)
    assert not _alive(child)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:                     # a zombie not yet reaped is gone too
        return f.read().split()[2] != "Z"
