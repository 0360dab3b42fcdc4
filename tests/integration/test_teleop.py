"""``tandem teleop`` as a real process on a pseudo-terminal, against a real bus: this test's session is the hub it
connects to, records what it publishes on the teleop command keys, and plays the wheels driver's status."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import signal
import struct
import subprocess
import sys
import termios
import threading
import time

import zenoh

from shared import codec
from shared.keys import Keys
from shared.topics import IR_CMD_TELEOP, WHEEL_CMD_TELEOP
from tests.integration.harness import ROOT, free_port, wait_for

K = Keys()


class Terminal:
    """The pty's master side: what the process printed, and keys typed into it."""

    def __init__(self, fd: int):
        self.fd, self.out = fd, bytearray()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self.fd, 4096)
            except OSError:             # the process closed its end
                return
            if not data:
                return
            self.out += data

    def text(self) -> str:
        return self.out.decode(errors="replace")

    def type(self, keys: bytes) -> None:
        os.write(self.fd, keys)


def hub(port: int) -> zenoh.Session:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    return zenoh.open(cfg)


def test_teleop_drives_both_robots_at_its_rate_shows_the_mux_and_stops_them_on_quit():
    port = free_port()
    got: dict[str, list[dict]] = {"wheels": [], "ir": []}
    with hub(port) as session:
        subs = [session.declare_subscriber(K.of(topic), lambda s, n=name: got[n].append(codec.decode(
                    s.payload.to_bytes()).body)) for name, topic in (("wheels", WHEEL_CMD_TELEOP), ("ir", IR_CMD_TELEOP))]
        status = session.declare_publisher(K.status_of("wheels"))
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 160, 0, 0))    # 160 columns
        proc = subprocess.Popen([sys.executable, "-m", "tandem", "teleop", "deploy/sim.toml", "--port", str(port)],
                                cwd=ROOT, stdin=slave, stdout=slave, stderr=slave, start_new_session=True)
        os.close(slave)
        term = Terminal(master)
        try:
            assert wait_for(lambda: "q quit" in term.text(), 30), term.text()        # connected, keys read
            assert got == {"wheels": [], "ir": []}                                    # nothing engaged yet
            term.type(b"ww\x1b[D")         # Karel: 0.1 m/s, then 0.25 rad/s to the left (arrow)
            term.type(b"i")                # the humanoid walks

            def driving() -> bool:         # the wheels driver's health says teleop drives
                status.put(codec.encode("status", {"state": "running", "fields": {"active_source": "teleop"}},
                                        time.time_ns()))
                turning = [c for c in got["wheels"] if c["right_radps"] == 2.75 and c["left_radps"] == 1.25]
                walking = [c for c in got["ir"] if c["command"] == "forward"]
                return len(turning) >= 3 and len(walking) >= 3 and "wheels obeys teleop" in term.text()
            assert wait_for(driving, 15, step=0.2), (got, term.text()[-500:])
            assert "Karel +0.10 m/s +0.25 rad/s, humanoid forward" in term.text()
            term.type(b"z")
            assert wait_for(lambda: "unknown key 'z'" in term.text(), 5), term.text()[-500:]
            term.type(b"q")
            assert proc.wait(15) == 0, term.text()
        finally:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(10)
            for sub in subs:
                sub.undeclare()
    assert got["wheels"][-1] == {"right_radps": 0.0, "left_radps": 0.0}, got["wheels"][-3:]
    assert got["ir"][-1] == {"command": "stop"}, got["ir"][-3:]
    assert "stops sent" in term.text()
