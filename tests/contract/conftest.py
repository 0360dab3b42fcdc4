"""Shared plumbing for device contract tests: a fake serial device on a pseudo-terminal (or loopback TCP).

The code under test opens ``device.port`` (the pty's slave path) like a real
serial port; the fake device runs in a thread on the master side, sees the
exact bytes the host wrote and answers through ``handler(device, line)``.
Loopback only, no network, threads always stopped by the fixture.

With ``firmware="ir"`` or ``firmware="motor"`` the device is the firmware
itself (firmware/, run under CPython by firmware/host on the real clock, the
motor board with simulated wheels): the bytes the host writes go to it, what
it writes goes back to the host; ``received`` still records the host's lines.
The ``device_kind`` fixture runs a test against both, the fake and the firmware.
"""

from __future__ import annotations

import os
import select
import socket
import threading
import time
import tty
from collections.abc import Callable, Iterator

import pytest

from firmware.host import FirmwareThread, MotorBoardSim, RealClock, StreamIo, ir_transmitter

Handler = Callable[["PtyDevice", bytes], None]


FIRMWARES = {
    "ir": lambda io, clock: ir_transmitter(io, clock),
    "motor": lambda io, clock: MotorBoardSim(io, clock),
}


def start_firmware(kind: str | None, write: Callable[[bytes], None]) -> tuple[StreamIo | None, FirmwareThread | None]:
    if kind is None:
        return None, None
    io = StreamIo(write)
    return io, FirmwareThread(FIRMWARES[kind](io, RealClock()), name=f"firmware-{kind}")


class PtyDevice:
    """A fake serial device; ``received`` holds ``(monotonic_time, line)`` in order."""

    def __init__(self, handler: Handler | None = None, firmware: str | None = None, link: str | None = None):
        """``link``: the port is this symlink to the pty (as udev's /dev/serial/by-id/...), so :meth:`replug`
        can bring the device back under the same name."""
        self.handler = handler
        self._nonblocking = firmware is not None
        self._fd_lock = threading.Lock()   # a select() in progress holds the file open: hang_up waits for it
        self._open_pty()
        self.link = link
        if link is not None:
            os.symlink(self.pty_path, link)
        self.port = link or self.pty_path
        self.received: list[tuple[float, bytes]] = []
        self.dropped = 0
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._buf = bytearray()
        self.io, self.firmware = start_firmware(firmware, self.write)
        self._thread = threading.Thread(target=self._run, name="pty-device", daemon=True)
        self._thread.start()

    def _open_pty(self) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no newline translation, before the host opens it
        if self._nonblocking:
            os.set_blocking(self.master, False)   # a UART does not wait for its reader: full buffer, bytes lost
        self.pty_path = os.ttyname(self._slave)

    def write(self, data: bytes) -> None:
        try:
            os.write(self.master, data)
        except BlockingIOError:
            self.dropped += len(data)
        except OSError:            # unplugged (between hang_up and replug): the bytes go nowhere
            self.dropped += len(data)

    def hang_up(self) -> None:
        """The device disappears: the host's open tty hangs up (EIO; ``termios.error`` from its flush)."""
        with self._fd_lock:
            for fd in (self.master, self._slave):
                try:
                    os.close(fd)
                except OSError:
                    pass

    def replug(self) -> None:
        """Hang up and come back as a new pty under the same symlink (the firmware keeps running)."""
        self.hang_up()
        self._open_pty()
        tmp = self.link + ".new"
        os.symlink(self.pty_path, tmp)
        os.replace(tmp, self.link)

    def lines(self) -> list[bytes]:
        with self._cond:
            return [line for _, line in self.received]

    def wait_lines(self, n: int, timeout_s: float = 2.0) -> list[bytes]:
        """Block until at least ``n`` lines came in (or fail the test)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while len(self.received) < n:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"device got {len(self.received)} lines, wanted {n}: "
                                         f"{[line for _, line in self.received]}")
                self._cond.wait(left)
            return [line for _, line in self.received]

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.firmware is not None:
            self.firmware.stop()
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                with self._fd_lock:
                    ready, _, _ = select.select([self.master], [], [], 0.01)
                    chunk = os.read(self.master, 4096) if ready else b""
                if not chunk:
                    time.sleep(0.0005)      # let a hang_up waiting for the lock have it
                    continue
            except (OSError, ValueError):   # hung up (replug swaps the fds): wait for the new one
                time.sleep(0.005)
                continue
            now = time.monotonic()
            if self.io is not None:
                self.io.push(chunk)
            self._buf += chunk
            while (i := self._buf.find(b"\n")) >= 0:
                line = bytes(self._buf[: i + 1])
                del self._buf[: i + 1]
                with self._cond:
                    self.received.append((now, line))
                    self._cond.notify_all()
                if self.handler is not None:
                    try:
                        self.handler(self, line)
                    except OSError:
                        pass


class TcpDevice:
    """The same fake device behind ``socket://127.0.0.1:PORT`` (pyserial's TCP URL).

    One client at a time; :meth:`drop` closes the current connection (a
    pulled cable), and the device accepts the client's next connection.
    """

    def __init__(self, handler: Handler | None = None, firmware: str | None = None):
        self.handler = handler
        self._srv = socket.create_server(("127.0.0.1", 0))
        self._srv.settimeout(0.01)
        self.port = f"socket://127.0.0.1:{self._srv.getsockname()[1]}"
        self.received: list[tuple[float, bytes]] = []
        self.connections = 0
        self._conn: socket.socket | None = None
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self.io, self.firmware = start_firmware(firmware, self.write)
        self._thread = threading.Thread(target=self._run, name="tcp-device", daemon=True)
        self._thread.start()

    def write(self, data: bytes) -> None:
        conn = self._conn
        if conn is not None:
            try:
                conn.sendall(data)
            except OSError:      # the cable is out: the firmware's bytes go nowhere
                pass

    def drop(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None:
            conn.close()

    lines = PtyDevice.lines
    wait_lines = PtyDevice.wait_lines

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.firmware is not None:
            self.firmware.stop()
        self.drop()
        self._srv.close()

    def _run(self) -> None:
        buf = bytearray()
        while not self._stop.is_set():
            conn = self._conn
            if conn is None:
                try:
                    conn, _ = self._srv.accept()
                except OSError:  # timeout: look at the stop flag again
                    continue
                conn.settimeout(0.01)
                buf.clear()
                self._conn = conn
                with self._cond:
                    self.connections += 1
                    self._cond.notify_all()
                continue
            try:
                chunk = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                self._conn = None
                continue
            if not chunk:  # the host closed its end
                self._conn = None
                conn.close()
                continue
            now = time.monotonic()
            if self.io is not None:
                self.io.push(chunk)
            buf += chunk
            while (i := buf.find(b"\n")) >= 0:
                line = bytes(buf[: i + 1])
                del buf[: i + 1]
                with self._cond:
                    self.received.append((now, line))
                    self._cond.notify_all()
                if self.handler is not None:
                    try:
                        self.handler(self, line)
                    except OSError:
                        pass


@pytest.fixture
def tcp_device() -> Iterator[Callable[..., TcpDevice]]:
    """Factory: ``tcp_device(handler)`` starts a fake device on loopback TCP; stopped after the test."""
    made: list[TcpDevice] = []

    def make(handler: Handler | None = None, firmware: str | None = None) -> TcpDevice:
        dev = TcpDevice(handler, firmware)
        made.append(dev)
        return dev

    yield make
    for dev in made:
        dev.stop()


@pytest.fixture
def pty_device() -> Iterator[Callable[..., PtyDevice]]:
    """Factory: ``pty_device(handler)`` starts a fake device; all are stopped after the test."""
    made: list[PtyDevice] = []

    def make(handler: Handler | None = None, firmware: str | None = None, link: str | None = None) -> PtyDevice:
        dev = PtyDevice(handler, firmware, link)
        made.append(dev)
        return dev

    yield make
    for dev in made:
        dev.stop()


@pytest.fixture(params=["fake", "firmware"])
def device_kind(request) -> str:
    """Run the test against the fake device of the test file and against the firmware (firmware/)."""
    return request.param
