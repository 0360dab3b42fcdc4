"""``tandem replay RUN_DIR``: a recorded run's driver streams, re-published in place of the drivers.

The replay runs the recorded deployment (``RUN_DIR/config.toml``) with its
drivers, the simulator and the mission sources switched off, so the
estimators, vision and recorder run exactly as configured live; then it
re-publishes the driver streams from ``RUN_DIR/bus.mcap`` (encoder ticks,
camera frames, IR codes sent, and the simulator's truth for scoring) with
their original payloads, stamps included, at their original pace (or
``--speed``). The replay's own run folder gets its recording and bus log.
(One driver's stream into a live deployment is that driver's ``replay``
backend instead, re-stamped onto the live clock: :mod:`shared.playback`.)

The replay's hub listens on the recorded deployment's ``[bus] hub_port`` (or
``--port``), so ``tandem echo``, ``list`` and the other live tools see it as
they see a live run; a taken port stops it at once, in one line.
"""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from shared.bus import Bus, BusConfig
from shared.buslog import check_run_log, read_run_log
from shared.config import dump_toml, read_toml
from shared.errors import ConfigError
from shared.keys import Keys
from shared.playback import Pace
from tandem.launcher import free_port, new_run_id, require_free_port

log = logging.getLogger("replay")
DRIVER_STREAMS = ("ticks", "image", "ir_sent", "truth_karel", "truth_humanoid")
REPLACED = ("world", "camera", "wheels", "ir", "mission", "executor", "planner")


def replay_deploy(run_dir: Path, recordings: str) -> dict:
    """The recorded deploy file with the replaced services off."""
    path = run_dir / "config.toml"
    if not path.exists():
        raise ConfigError(f"{run_dir}: not a run folder (no config.toml)")
    data = read_toml(path)
    for name in REPLACED:
        if name in data.get("services", {}):
            data["services"][name].setdefault("launch", {})["enabled"] = False
    bus = data.setdefault("bus", {})
    for k in ("mode", "listen", "connect", "credentials_dir", "connect_timeout_ms"):
        bus.pop(k, None)                 # a client-mode (secured) run replays on its own loopback hub too
    run = data.setdefault("run", {})
    for k in ("run_id", "run_dir", "hub"):
        run.pop(k, None)
    run["recordings_dir"] = recordings
    run["duration_s"] = 0.0
    return data


def hub_port(data: dict, port: int | None = None) -> int:
    """The replay's hub port: ``port`` if given (0: any free one), else the deployment's ``[bus] hub_port``."""
    chosen = data.get("bus", {}).get("hub_port", BusConfig.hub_port) if port is None else port
    return chosen or free_port()


def replay(run_dir: str | Path, speed: float = 1.0, recordings: str | None = None, settle_s: float = 2.0,
           port: int | None = None) -> Path:
    run_dir = Path(run_dir)
    check_run_log(run_dir)                   # every segment there and finished, before anything starts
    data = replay_deploy(run_dir, recordings or str(run_dir.parent))
    keys = Keys(data.get("bus", {}).get("namespace", "tandem"))
    wanted = {getattr(keys, name) for name in DRIVER_STREAMS}
    live = [n for n, s in data["services"].items() if s.get("launch", {}).get("enabled", True)]
    port = hub_port(data, port)
    require_free_port(port)
    log.info("replay hub on tcp/127.0.0.1:%d", port)
    run_id = f"{run_dir.name}-replay-{new_run_id()[-4:]}"
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(dump_toml(data))
    proc = subprocess.Popen([sys.executable, "-m", "tandem", "launch", fh.name, "--port", str(port),
                             "--run-id", run_id])
    try:
        with Bus(BusConfig(namespace=keys.namespace, connect=[f"tcp/127.0.0.1:{port}"]), "replay") as bus:
            _wait_for_services(bus, keys, live, timeout_s=30.0)
            pubs = {key: bus.publisher(key, keys.schema_of(key) or "status") for key in wanted}
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and not any(p.matched for p in pubs.values()):
                time.sleep(0.05)
            time.sleep(0.5)
            pace: Pace | None = None
            sent = 0
            for key, payload, log_time, _stamp in read_run_log(run_dir):
                if key not in wanted:
                    continue
                pace = pace or Pace(log_time, time.monotonic_ns(), speed)
                delay = (pace.at(log_time) - time.monotonic_ns()) * 1e-9
                if delay > 0:
                    time.sleep(delay)
                pubs[key].put_raw(payload)
                sent += 1
            log.info("re-published %d messages; letting the estimators settle", sent)
            time.sleep(settle_s)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.wait(30)
    return Path(data["run"]["recordings_dir"]) / run_id


def _wait_for_services(bus: Bus, keys: Keys, services: list[str], timeout_s: float) -> None:
    assert bus.session is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        replies = bus.session.liveliness().get(keys.alive_all, timeout=1.0)
        alive = {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None}
        if set(services) <= alive:
            time.sleep(1.0)           # subscribers declared: give the routes a moment (PLATFORM-NOTES)
            return
        time.sleep(0.2)
    raise ConfigError(f"replay: services {sorted(set(services))} did not come up within {timeout_s:g} s")
