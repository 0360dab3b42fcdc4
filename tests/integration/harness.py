"""Run a real deployment for a test: the launcher and its services as OS processes.

Everything is on loopback: the launcher's hub on a free port, every service
listening on 127.0.0.1:0; or the secured deployment (``secured_run``): a
``tandem router`` on a free port and every service its client over TLS.
Processes are stopped by process id.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import zenoh

from shared.bus import BusConfig
from shared.config import dump_toml, read_toml
from shared.runtime import read_deploy

ROOT = Path(__file__).resolve().parents[2]
ROUTER_CONFIG = ROOT / "deploy" / "multihost" / "router.json5"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def deep_update(base: dict, over: dict) -> dict:
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            deep_update(base[k], v)
        else:
            base[k] = v
    return base


def write_deploy(tmp: Path, overrides: dict | None = None, source: str = "deploy/sim.toml") -> tuple[Path, int]:
    data = read_deploy(ROOT / source)          # a file's base included: the copy stands alone
    port = free_port()
    deep_update(data, {"run": {"recordings_dir": str(tmp / "recordings")}, "bus": {"hub_port": port}})
    deep_update(data, overrides or {})
    path = tmp / "deploy.toml"
    path.write_text(dump_toml(data))
    return path, port


def children_of(pid: int) -> dict[int, str]:
    """Direct children of ``pid``: {child pid: command line}."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == pid:
                out[int(entry.name)] = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError, IndexError):
            continue
    return out


def pid_of(launcher_pid: int, service: str) -> int | None:
    for pid, cmd in children_of(launcher_pid).items():
        if f"-m services.{service} " in cmd:
            return pid
    return None


def pid_alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def client_session(port: int) -> zenoh.Session:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    return zenoh.open(cfg)


def secured_session(endpoint: str, credentials_dir: str | Path, identity: str) -> zenoh.Session:
    """A client of a secured deployment's router, as ``identity`` (its certificate and password)."""
    cfg = BusConfig(mode="client", listen=[], connect=[endpoint], credentials_dir=str(credentials_dir),
                    connect_timeout_ms=5000)
    return zenoh.open(cfg.zenoh_config(identity))


def listening_ports(pid: int) -> list[int]:
    """The TCP ports process ``pid`` listens on (its sockets' inodes looked up in /proc/net/tcp, tcp6)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = []
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:          # state LISTEN, this process's socket
                ports.append(int(cols[1].rsplit(":", 1)[1], 16))
    return ports


class Router:
    """``tandem router`` as a process on a loopback port, with the test's credentials."""

    def __init__(self, tmp: Path, credentials: Path, port: int):
        self.tmp, self.credentials, self.port, self.starts, self.started = tmp, credentials, port, 0, 0.0
        self.proc: subprocess.Popen | None = None

    def start(self) -> float:
        """Start it; the monotonic time its ready line came (``started``: when its process started)."""
        self.starts += 1
        self.started = time.monotonic()
        log = self.tmp / f"router-{self.starts}.log"
        with open(log, "wb") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "tandem", "router", str(ROUTER_CONFIG), "--credentials",
                 str(self.credentials), "--listen", f"tls/127.0.0.1:{self.port}"],
                cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        assert wait_for(lambda: "router ready" in log.read_text(), 20, step=0.01), log.read_text()
        return time.monotonic()

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)


class Run:
    def __init__(self, proc: subprocess.Popen, deploy: Path, port: int, log_path: Path):
        self.proc, self.deploy, self.port, self.log_path = proc, deploy, port, log_path

    @property
    def recordings(self) -> Path:
        return Path(read_toml(self.deploy)["run"]["recordings_dir"])

    def run_dir(self) -> Path:
        dirs = [d for d in self.recordings.iterdir() if d.is_dir()]
        assert len(dirs) == 1, dirs
        return dirs[0]

    def output(self) -> str:
        """Everything the launcher printed: its stdout (progress lines, the report), then its logs."""
        return self.stdout() + self.log_path.read_text(errors="replace")

    def stdout(self) -> str:
        return self.log_path.with_suffix(".out").read_text(errors="replace")

    def stop(self, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        return self.proc.wait(timeout)


@contextmanager
def launched(tmp: Path, overrides: dict | None = None, extra_args: list[str] | None = None,
             source: str = "deploy/sim.toml"):
    deploy, port = write_deploy(tmp, overrides, source)
    log_path = tmp / "launcher.log"
    with open(log_path, "wb") as log, open(log_path.with_suffix(".out"), "wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "tandem", "launch", str(deploy), *(extra_args or [])],
                                cwd=ROOT, stdout=out, stderr=log, start_new_session=True)
    run = Run(proc, deploy, port, log_path)
    try:
        yield run
    finally:
        if proc.poll() is None:
            for pid in children_of(proc.pid):
                os.kill(pid, signal.SIGKILL)
            proc.kill()
            proc.wait(10)


def wait_for(cond, timeout: float, step: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step)
    return bool(cond())


@contextmanager
def secured_run(tmp_path: Path, overrides: dict | None = None):
    """The secured deployment (deploy/multihost/sim.toml, ``overrides`` on top) with its router on a free
    port and fresh credentials: (run, router, the router's endpoint, the credentials folder)."""
    from tandem.certs import make_certs

    credentials = tmp_path / "credentials"
    make_certs(credentials)
    port = free_port()
    router = Router(tmp_path, credentials, port)
    router.start()
    endpoint = f"tls/localhost:{port}"
    bus = {"bus": {"connect": [endpoint], "credentials_dir": str(credentials)}}
    try:
        with launched(tmp_path, deep_update(bus, overrides or {}), source="deploy/multihost/sim.toml") as run:
            yield run, router, endpoint, credentials
    finally:
        router.kill()
