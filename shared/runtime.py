"""The process runtime every service shares.

``Service(name, ConfigClass)`` parses the command line the launcher gives
(``--deploy FILE [--run-dir DIR]``), loads the service's section
``[services.<name>]`` and the shared ``[model.*]`` and ``[bus]`` sections,
sets up logging prefixed with the service name, turns SIGINT/SIGTERM into a
stop flag and dies with its launcher. The service's node runs on the bus with
:func:`shared.serving.serve`; ``run(main)`` maps a ConfigError to exit code 2
with a one-line message instead of a traceback (and a router that cannot be
reached, in client mode, to exit code 1 with one line).

A deploy file may start from another: ``base = "../sim.toml"`` (relative to the
file) takes every section of that file, and the file's own keys replace the
base's, table by table (deploy/multihost/sim.toml is deploy/sim.toml with a
secured ``[bus]``).
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import functools
import gc
import hashlib
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

from shared.arena import Arena
from shared.bus import Bus, BusConfig, BusUnreachable
from shared.config import Range, from_dict, read_toml
from shared.errors import ConfigError
from shared.maps import load_for
from shared.models import Models
from shared.scenario import Setting, load_setting

log = logging.getLogger(__name__)
C = TypeVar("C")


@dataclass(frozen=True)
class LaunchPolicy:
    """How the launcher runs a service (``[services.<name>.launch]``)."""
    enabled: bool = True
    restart: Literal["always", "on-failure", "never"] = "on-failure"
    max_restarts: int = 5
    restart_delay_s: float = 0.2    # a SIGKILLed service is back within ~1.5 s (tests/faults)
    module: str = ""                 # default: services.<name>
    when: Literal["always", "scenario", "no-scenario"] = "always"   # run only with / without a scenario
    stage: int = 1                   # start order: 0 recorder, 1 consumers, 2 producers; stop in reverse
    nice: Annotated[int, Range(ge=0, le=19)] = 0   # CPU priority (os.nice): raise it for work that may lag
                                     # (the recorder, the planner) so the pose path keeps its latency; from
                                     # START_S after the start (a restart is back at full speed); not on the
                                     # simulation clock, where each round waits for its slowest node
    opencv_threads: Annotated[int, Range(ge=0, le=64)] = 0   # OpenCV's threads in the process (cv2.setNumThreads;
                                     # 0: OpenCV's default, one per core). 1 for the image services on a shared
                                     # host: the pool's workers spin between calls and cost more than they save
    cpus: list[int] = field(default_factory=list)   # the host's CPUs it runs on, from START_S on as nice
                                     # (os.sched_setaffinity; negative counts from the last: -1 is the last
                                     # core; an index the host lacks is left out); empty: every CPU. Not on
                                     # the simulation clock either


@dataclass(frozen=True)
class RunConfig:
    """``[run]``: what the whole deployment shares."""
    duration_s: float = 0.0          # 0: until Ctrl-C
    seed: int = 1
    recordings_dir: str = "recordings"
    scenario: str = ""               # planner scenario file (the executor's mission)
    run_id: str = ""                 # filled in by the launcher
    run_dir: str = ""                # filled in by the launcher
    hub: str = ""                    # filled in by the launcher: discovery endpoint (none in client mode)
    # "wall": the host's clock; "sim": simulated time from the launcher, every process in lockstep (docs/clock.md)
    clock: Literal["wall", "sim"] = "wall"
    speed: Annotated[float, Range(ge=0)] = 0.0   # sim clock: at most this many simulated seconds a second; 0: max


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def read_deploy(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A deploy file's data with its ``base`` file (if any) underneath, recursively."""
    path = Path(path)
    data = read_toml(path)
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{path}: base must be the path of a deploy file, got {base!r}")
    base_path = path.parent / base
    if base_path.resolve() in _seen:
        raise ConfigError(f"{path}: base {base!r} includes itself")
    return _merged(read_deploy(base_path, (*_seen, path.resolve())), data)


@dataclass(frozen=True)
class Deployment:
    """A whole deploy file, with each service section left raw."""
    path: Path
    run: RunConfig
    bus: BusConfig
    model: Models
    services: dict[str, dict[str, Any]]
    world: dict[str, Any] = field(default_factory=dict)   # what the simulated world is (services/world/truth.py)

    @classmethod
    def load(cls, path: str | Path) -> Deployment:
        path = Path(path)
        data = read_deploy(path)
        unknown = sorted(set(data) - {"run", "bus", "model", "services", "world"})
        if unknown:
            raise ConfigError(f"{path}: unknown section [{unknown[0]}] (known: run, bus, model, services, world)")
        world = data.get("world", {})
        if not isinstance(world, dict):
            raise ConfigError(f"{path}: [world] must be a table")
        services = data.get("services", {})
        if not isinstance(services, dict) or not all(isinstance(v, dict) for v in services.values()):
            raise ConfigError(f"{path}: [services.<name>] must be tables")
        return cls(
            path=path,
            run=from_dict(RunConfig, data.get("run", {}), f"{path}: run"),
            bus=from_dict(BusConfig, data.get("bus", {}), f"{path}: bus"),
            model=from_dict(Models, data.get("model", {}), f"{path}: model"),
            services=services,
            world=world,
        )

    def launch_policy(self, name: str) -> LaunchPolicy:
        return from_dict(LaunchPolicy, self.services[name].get("launch", {}), f"{self.path}: services.{name}.launch")

    def service_config(self, name: str, cls: type[C]) -> C:
        section = {k: v for k, v in self.services.get(name, {}).items() if k != "launch"}
        return from_dict(cls, section, f"{self.path}: services.{name}")

    def seed_for(self, name: str) -> int:
        """A stable per-service seed derived from the run seed."""
        digest = hashlib.sha256(f"{self.run.seed}:{name}".encode()).digest()
        return int.from_bytes(digest[:4], "little")


LAUNCHER_PID_ENV = "TANDEM_LAUNCHER_PID"   # set by the launcher in each child's environment
PR_SET_PDEATHSIG = 1


def die_with_launcher() -> None:
    """A launched service ends with its launcher, however the launcher ends.

    The child asks the kernel for a SIGTERM when its parent dies
    (``prctl(PR_SET_PDEATHSIG)``, Linux), then checks that the parent is still the
    launcher (it may have died before the request). A service started by hand
    (no ``TANDEM_LAUNCHER_PID``) is left alone.
    """
    launcher = os.environ.get(LAUNCHER_PID_ENV, "")
    if not launcher.isdigit():
        return
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):       # not Linux: the launcher's own shutdown still stops us
        return
    if os.getppid() != int(launcher):
        os.kill(os.getpid(), signal.SIGTERM)


START_S = 3.0          # a niced service's first seconds at full priority: its imports, tables and first output


def lower_priority_later(nice: int, cpus: list[int] | None = None, after_s: float = START_S) -> threading.Thread:
    """Lower this process's CPU priority by ``nice`` and keep it to ``cpus`` (indices of the host's CPUs,
    negative from the last) once ``after_s`` has passed, in every thread it has then.

    A service that may lag in steady state (the recorder, the planner, the simulated camera and world) still
    starts at full priority on every CPU: a restarted one is back within the fault tests' 2 s on a loaded
    host, where a niced start (imports, the camera's lens tables, the first frame) waits behind every busier
    process. Linux keeps a priority and a CPU set per thread (``setpriority`` and ``sched_setaffinity`` on
    each of ``/proc/self/task``; threads started later inherit their creator's); elsewhere ``os.nice`` is
    the process's and the CPUs are not kept.
    """
    def lower() -> None:
        time.sleep(after_s)
        try:
            tids = [int(t) for t in os.listdir("/proc/self/task")]
        except OSError:
            os.nice(nice)
            return
        allowed = cpu_set(cpus or [])
        for tid in tids:
            try:
                if nice:
                    os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + nice))
                if allowed:
                    os.sched_setaffinity(tid, allowed)
            except OSError:            # a thread that ended meanwhile
                pass

    thread = threading.Thread(target=lower, name="lower-priority", daemon=True)
    thread.start()
    return thread


def process_cpu_s(pid: int) -> float:
    """The CPU seconds (user + system) process ``pid`` has spent so far, from ``/proc/<pid>/stat`` (Linux);
    OSError when there is no such process (or no ``/proc``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def cpu_set(indices: list[int]) -> set[int]:
    """The host CPUs of ``indices`` (of the CPUs this process may use, in order; negative from the last);
    an index beyond them is left out with a warning, and none left is every CPU (an empty set)."""
    have = sorted(os.sched_getaffinity(0))
    out = {have[i] for i in indices if -len(have) <= i < len(have)}
    if any(not -len(have) <= i < len(have) for i in indices):
        log.warning("cpus %s: this host has %d CPUs; kept %s", indices, len(have), sorted(out) or "all")
    return out


SWITCH_INTERVAL_S = 0.0005   # a thread waiting for the GIL gets it within this (Python's default: 5 ms)


def settle_for_latency() -> None:
    """Once a service's node is built, before it is bound: its start-up heap frozen, a short GIL switch interval.

    ``gc.freeze`` moves every object alive now (modules, tables, maps, the
    node) out of the collector's generations, so a full collection no longer
    walks them. A message handler that waits for the GIL (a callback thread of
    the bus while another thread handles a frame) gets it within
    ``SWITCH_INTERVAL_S`` instead of 5 ms.
    """
    gc.collect()
    gc.freeze()
    sys.setswitchinterval(SWITCH_INTERVAL_S)


STOP_GRACE_S = 8.0     # a stop that takes longer (a Zenoh session's close hanging on a dead hub) ends the process


def _exit_if_still_running(name: str) -> None:
    """Started at the stop signal: the process is gone in ``STOP_GRACE_S`` even if its shutdown hangs.

    The node's own stop (the recorder closing its files) comes first in the shutdown and takes well under a
    second; what is left to hang is the bus (a Zenoh session's close can time out when its peers
    are gone, and a process with an open session never exits by itself)."""
    time.sleep(STOP_GRACE_S)
    logging.getLogger("tandem").error("%s: still stopping %g s after the signal: exiting", name, STOP_GRACE_S)
    logging.shutdown()
    os._exit(1)


def setup_logging(name: str, level: int = logging.INFO) -> None:
    logging.basicConfig(level=level, stream=sys.stderr, force=True,
                        format=f"%(asctime)s.%(msecs)03d {name} %(levelname)s %(message)s", datefmt="%H:%M:%S")


class Service:
    """One service process: its deploy file, config section, models, scenario, bus and stop flag."""

    def __init__(self, name: str, config_cls: type[C] | None = None, argv: list[str] | None = None):
        parser = argparse.ArgumentParser(prog=f"services.{name}")
        parser.add_argument("--deploy", default="deploy/sim.toml", help="deploy file (TOML)")
        parser.add_argument("--log-level", default="INFO")
        args = parser.parse_args(argv)
        setup_logging(name, getattr(logging, args.log_level.upper(), logging.INFO))
        self._setup(name, Deployment.load(args.deploy), config_cls)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        die_with_launcher()
        policy = self.deployment.launch_policy(name) if name in self.deployment.services else LaunchPolicy()
        if (policy.nice > 0 or policy.cpus) and self.deployment.run.clock != "sim":   # in lockstep every node
            lower_priority_later(policy.nice, policy.cpus)     # holds the clock: no work may lag, it only waits
        if policy.opencv_threads > 0:      # only a service that asks loads OpenCV here (others may not use it)
            import cv2

            cv2.setNumThreads(policy.opencv_threads)

    @classmethod
    def inprocess(cls, name: str, deployment: Deployment, config_cls: type[C] | None = None) -> Service:
        """The same service's settings without a process (no arguments, signals or logging setup)."""
        svc = cls.__new__(cls)
        svc._setup(name, deployment, config_cls)
        return svc

    def _setup(self, name: str, deployment: Deployment, config_cls: type[C] | None) -> None:
        self.name = name
        self.deployment = deployment
        self.config = deployment.service_config(name, config_cls) if config_cls else None
        self.models = deployment.model
        self.seed = deployment.seed_for(name)
        self.run_dir = Path(deployment.run.run_dir) if deployment.run.run_dir else None
        self.stop = threading.Event()

    def _on_signal(self, signum: int, _frame: Any) -> None:
        log.info("received %s, stopping", signal.Signals(signum).name)
        if not self.stop.is_set():
            threading.Thread(target=_exit_if_still_running, args=(self.name,), daemon=True).start()
        self.stop.set()

    @functools.cached_property
    def scenario(self) -> Setting | None:
        """The run's scenario file (``[run] scenario``), read and checked, or None."""
        path = self.deployment.run.scenario
        return load_setting(path) if path else None

    def scenario_path(self, own: str = "") -> str:
        """The service's own ``scenario`` key, else the run's; a ConfigError when there is none."""
        path = own or self.deployment.run.scenario
        if not path:
            raise ConfigError(f"{self.deployment.path}: services.{self.name}.scenario: no scenario "
                              f"(set it, or [run] scenario, or launch with --scenario)")
        return path

    def arena(self, map_file: str = "") -> Arena:
        """Where the robots are: the scenario's map, else ``map_file``, else the floor grid's area."""
        if self.scenario is not None:
            return self.scenario.world.arena()
        return load_for(map_file, self.models)

    def bus(self) -> Bus:
        bus_cfg = self.deployment.bus
        hub = self.deployment.run.hub
        if hub and hub not in bus_cfg.connect:
            bus_cfg = dataclasses.replace(bus_cfg, connect=[*bus_cfg.connect, hub])
        return Bus(bus_cfg, self.name, alive_at_open=False)      # the runner announces it, once bound


def run(main: Callable[[], None]) -> None:
    """Run a service's main; config errors exit 2 with one clear line."""
    try:
        main()
    except ConfigError as exc:
        logging.getLogger("tandem").error("config error: %s", exc)
        sys.exit(2)
    except BusUnreachable as exc:
        logging.getLogger("tandem").error("%s", exc)
        sys.exit(1)
    except KeyboardInterrupt:
        pass
    sys.exit(0)
