"""The launcher: one deploy file in, every service as its own OS process.

``tandem launch deploy/sim.toml`` resolves the deploy file (run id, run
folder, discovery hub endpoint, duration, scenario), writes it to
``recordings/<run-id>/config.toml``, starts ``python -m services.<name>
--deploy <that file>`` for every enabled service, prefixes their output with
``[name]``, restarts a service that exits according to its
``[services.<name>.launch]`` policy. Services start by ``stage`` (the recorder
first, then the consumers, then the drivers and the simulator), each stage
alive before the next starts, so that every message a producer sends is
received by its consumers and recorded; and on Ctrl-C, SIGTERM or the end of
``--duration`` (or, in a scenario run, when the executor reports the mission
done or failed) stops the producers first and the recorder last, kills what
does not stop within the grace period, and exits 0 (stages stop in reverse). A scenario run prints a
progress line every few seconds. Children get
``PR_SET_PDEATHSIG`` so even a SIGKILLed launcher leaves no orphan.

The launcher holds one Zenoh peer session listening on a loopback port: the
services connect to it to discover each other (gossip) and then talk peer to
peer; the launcher's session also watches their liveliness tokens. In client
mode (``[bus] mode = "client"``, a router in ``connect``; docs/deploy.md) there
is no hub: the launcher is one more client of the router, with its own
identity (``launcher``) when the deployment is secured, and checks before
anything starts that every identity it runs has its credentials. Its own
status (each service's process id, state, restarts and, for a driver, its
backend) goes out every second on ``service/launcher/status`` and answers a
query there (``tandem list``).

Live swap (``tandem swap``, :mod:`tandem.swap`): the launcher serves
``service/launcher/swap``. A request names a driver (camera, wheels, ir), a
backend and settings; the new section is checked against the driver's config
class first (a refusal names the key, and nothing is stopped), then the run
folder gets the deploy file the new process runs (``config.<service>-<n>.toml``
for the run's n-th swap: the services' deploy file with that section
changed), the old process is stopped (as at shutdown: SIGINT, the grace
period, SIGKILL), the new one started and waited for as at launch (its
liveliness token). If it exits or is not alive in time, the old one is
started again on its own deploy file (rolled back) and the reply is an error
saying why. The rest of the deployment runs on throughout; each step is
published on ``service/launcher/event`` (swapping, swapped, rolled back),
which the recorder records. One swap at a time, in one thread.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import json
import logging
import os
import queue
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from shared import codec
from shared.bus import Bus
from shared.config import dump_toml
from shared.errors import ConfigError, DecodeError, TandemError
from shared.lockstep import SIM_T0_NS
from shared.messages import SWAPPABLE, LauncherEvent, SwapRequest
from shared.runtime import LAUNCHER_PID_ENV, Deployment, LaunchPolicy, process_cpu_s, read_deploy
from shared.sim_clock import Coordinator
from shared.topics import DRIVER_SWAP, LAUNCHER_EVENT
from tandem.swap import check_swap, swapped_section

log = logging.getLogger("launcher")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def require_free_port(port: int) -> None:
    """A ConfigError in one line when the loopback ``port`` is taken (a hub cannot listen there)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)    # as a listener does: TIME_WAIT is no obstacle
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            raise ConfigError(f"port {port} is taken (another deployment? `tandem list --port {port}` shows it); "
                              f"pass --port P to use another") from None


def new_run_id() -> str:
    return time.strftime("%Y%m%d-%H%M%S") + "-" + secrets.token_hex(2)


def config_of(dep: Deployment, name: str, policy: LaunchPolicy) -> object:
    """A service's section, checked against its package's config class."""
    module = policy.module or f"services.{name}"
    try:
        config_module = importlib.import_module(f"{module}.config")
    except ModuleNotFoundError:
        raise ConfigError(f"{dep.path}: services.{name}: no service package {module!r}") from None
    return dep.service_config(name, config_module.CONFIG)


def validate_services(dep: Deployment) -> dict[str, LaunchPolicy]:
    """Check every service section against its config class; return launch policies."""
    policies = {}
    for name in dep.services:
        policy = dep.launch_policy(name)
        config_of(dep, name, policy)
        policies[name] = policy
    if dep.world or simulated(dep):
        # what the simulated world is: checked here so that a bad key stops the launch
        importlib.import_module("services.world.truth").load_truth(dep.world, dep.path)
    return policies


def check_scenario(path: str) -> None:
    """A ConfigError in one line for a scenario that cannot be run: a missing or wrong file, a map that does
    not load, a start where a robot would stand in an obstacle, across the border or on the other robot.
    (A start that breaks only the visibility constraints is the executor's to recover from.)"""
    from services.planner.check import configuration_problems
    from services.planner.scenario import load_scenario

    sc = load_scenario(path)
    solid = [v for v in configuration_problems(sc.world, sc.params, sc.humanoid_start, sc.karel_start)
             if v.kind in ("border", "obstacle", "overlap")]
    if solid:
        raise ConfigError(f"{path}: the start cannot be: {'; '.join(solid)}")


def simulated(dep: Deployment) -> bool:
    """Does the deployment run the simulator or a simulated driver?"""
    return "world" in dep.services or any(s.get("backend") == "sim" for s in dep.services.values())


SWAP_START_S = 20.0     # a swap's new process is alive within this (its token, as at launch), or rolled back


class SwapFailed(TandemError):
    """A swap whose new process did not start (the old one runs again), or that the stop cut short."""


@dataclass
class Child:
    name: str
    policy: LaunchPolicy
    argv: list[str]
    proc: subprocess.Popen | None = None
    restarts: int = 0
    exits: list[int] = field(default_factory=list)
    gave_up: bool = False
    config_error: str = ""             # the one-line error of a child that exited with code 2
    backend: str = ""                  # a driver's backend ("" for the other services)
    swaps: int = 0                     # times the service was swapped to another backend
    swapping: bool = False             # a swap is replacing this process: not supervised meanwhile
    _pumping: threading.Thread | None = None

    def successor(self, argv: list[str], backend: str) -> Child:
        """The same service in a new process (a swap's new backend, or its roll-back): its history goes on."""
        return Child(self.name, self.policy, argv, restarts=self.restarts, exits=self.exits, backend=backend,
                     swaps=self.swaps)

    @property
    def pid(self) -> int:
        return self.proc.pid if self.proc is not None else 0

    def start(self, out_lock: threading.Lock) -> None:
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     env={**os.environ, LAUNCHER_PID_ENV: str(os.getpid()),
                                          "PYTHONHASHSEED": "0"})   # a set of names iterates alike every run
        self._pumping = threading.Thread(target=self._pump, args=(self.proc, out_lock), daemon=True)
        self._pumping.start()

    def _pump(self, proc: subprocess.Popen, out_lock: threading.Lock) -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            line = raw.decode(errors="replace")
            if "config error: " in line:
                self.config_error = line.split("config error: ", 1)[1].strip()
            with out_lock:                 # the logs on stderr: stdout has the progress lines and the report
                sys.stderr.write(f"[{self.name}] {line}")
                sys.stderr.flush()

    def drained(self, timeout_s: float) -> None:
        """Wait until an exited child's last lines are printed (and ``config_error`` read)."""
        if self._pumping is not None:
            self._pumping.join(timeout_s)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig: int) -> None:
        if self.alive():
            assert self.proc is not None
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass


class Launcher:
    def __init__(self, deploy: str | Path, duration_s: float | None = None, scenario: str | None = None,
                 run_id: str | None = None, port: int | None = None, grace_s: float = 5.0,
                 progress_s: float = 5.0, profile: str | None = None, quiet: bool = False,
                 clock: str | None = None, speed: float | None = None):
        """``quiet``: the services log warnings and errors only, and no progress line is printed. ``clock``,
        ``speed``: replace ``[run] clock`` and ``[run] speed`` (a speed means the simulation clock)."""
        self.source = Path(deploy)
        self.profile = profile
        self.dep = Deployment.load(self.source)
        if profile is not None:
            self.dep = dataclasses.replace(self.dep, world={**self.dep.world, "profile": profile})
        if speed is not None and clock is None:
            clock = "sim"
        if clock is not None and clock not in ("wall", "sim"):
            raise ConfigError(f"--clock {clock!r}: wall or sim")
        if speed is not None and not speed >= 0:
            raise ConfigError(f"--speed {speed:g}: a factor over real time (> 0), or max")
        if clock == "wall" and speed is not None:
            raise ConfigError("--speed needs the simulation clock (--clock sim)")
        self.run_overrides = {k: v for k, v in (("clock", clock), ("speed", speed)) if v is not None}
        self.dep = dataclasses.replace(self.dep, run=dataclasses.replace(self.dep.run, **self.run_overrides))
        self.sim_clock = self.dep.run.clock == "sim"
        if self.sim_clock and not simulated(self.dep):
            raise ConfigError(f"{self.source}: [run] clock = \"sim\" needs a simulated world (services.world): "
                              f"real devices keep the wall clock")
        self.policies = validate_services(self.dep)
        run = self.dep.run
        self.duration_s = run.duration_s if duration_s is None else duration_s
        self.run_id = run_id or new_run_id()
        self.run_dir = Path(run.recordings_dir) / self.run_id
        self.client_mode = self.dep.bus.mode == "client"
        if self.client_mode and port:
            raise ConfigError(f"{self.source}: --port {port}: there is no hub in client mode (the services "
                              f"connect to {', '.join(self.dep.bus.connect)})")
        self.port = 0 if self.client_mode else port or self.dep.bus.hub_port or free_port()
        self.scenario = scenario if scenario is not None else run.scenario
        if self.scenario:
            check_scenario(self.scenario)         # a missing, wrong or impossible scenario stops the launch here
        self.grace_s, self.progress_s, self.quiet = grace_s, progress_s, quiet
        if self.dep.bus.secured:                  # a missing certificate stops the launch here, in one line
            for name in ["launcher", *(n for n, p in self.policies.items() if p.enabled and self._wanted(p))]:
                try:
                    self.dep.bus.credentials(name)
                except ConfigError as exc:
                    raise ConfigError(f"{self.source}: {exc}") from None
        self._stop = threading.Event()
        self._out_lock = threading.Lock()
        self.children: dict[str, Child] = {}
        self._lock = threading.Lock()      # the children's table: the supervision against the swapper's thread
        # the swaps run one at a time in one thread that lives as long as the run: a child's PR_SET_PDEATHSIG
        # fires when the *thread* that started it ends, so a thread per swap would take its new process along
        self._swaps: queue.Queue = queue.Queue()
        self._swapper = threading.Thread(target=self._swap_worker, name="swapper", daemon=True)
        self._swapped = 0                  # swaps asked so far (each gets its own deploy file)
        self._data: dict = {}              # the deploy file the services run now (a swap changes a section)
        self._hub: Bus | None = None
        self._stopping = False
        self.failed = ""                  # why the run stopped early: a service that kept failing
        self.clock: Coordinator | None = None      # the simulation clock's coordinator (shared.lockstep)

    def resolved(self) -> dict:
        data = read_deploy(self.source)
        if self.profile is not None:
            data.setdefault("world", {})["profile"] = self.profile
        if "world" in data or simulated(self.dep):
            # what the simulated world is, with its profile inlined (the run folder needs no profile file)
            truth = importlib.import_module("services.world.truth")
            data["world"] = truth.resolved_section(data.get("world", {}), self.source)
        run = data.setdefault("run", {})
        # the scenario by its absolute path: the run folder's tools (summary, replay) run from anywhere
        run.update(self.run_overrides)
        run.update(run_id=self.run_id, run_dir=str(self.run_dir), hub="" if self.client_mode else self.endpoint,
                   duration_s=float(self.duration_s),
                   scenario=str(Path(self.scenario).resolve()) if self.scenario else "")
        return data

    @property
    def endpoint(self) -> str:
        """Where the deployment's bus is reached: the hub, or the router(s) in client mode."""
        return ", ".join(self.dep.bus.connect) if self.client_mode else f"tcp/127.0.0.1:{self.port}"

    def _on_signal(self, signum: int, _frame: object) -> None:
        log.info("%s: stopping all services", signal.Signals(signum).name)
        self._stop.set()

    def run(self) -> int:
        """Run the deployment to its end: 0, or 1 when a service kept failing (``failed`` says which; the
        others are stopped then). A start that fails leaves no run folder behind."""
        if not self.client_mode:
            require_free_port(self.port)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        try:
            return self._run()
        except BaseException:
            if not self.children:
                shutil.rmtree(self.run_dir, ignore_errors=True)
            raise

    def _run(self) -> int:
        resolved_path = self.run_dir / "config.toml"
        self._data = self.resolved()
        resolved_path.write_text(f"# resolved deploy file of run {self.run_id} (from {self.source})\n"
                                 + dump_toml(self._data))
        dep = Deployment.load(resolved_path)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        if self.client_mode:                      # one more client of the router
            hub_cfg = dep.bus
            log.info("run %s -> %s (client of %s%s)", self.run_id, self.run_dir, self.endpoint,
                     ", secured" if dep.bus.secured else "")
        else:
            hub_cfg = dataclasses.replace(dep.bus, listen=[dep.run.hub], connect=[])
            log.info("run %s -> %s (hub %s)", self.run_id, self.run_dir, dep.run.hub)
        with Bus(hub_cfg, "launcher") as hub:
            assert hub.session is not None
            self._hub = hub
            status_key = hub.keys.status_of("launcher")
            status_pub = hub.publisher(status_key, "status")
            self._events = hub.publisher(hub.keys.of(LAUNCHER_EVENT), LauncherEvent.SCHEMA)
            self._swapper.start()
            answering = [hub.session.declare_queryable(status_key, lambda q: self._on_status_query(q, status_key)),
                         hub.session.declare_queryable(hub.keys.of(DRIVER_SWAP), self._on_swap_query)]
            enabled = [n for n, p in self.policies.items() if p.enabled and self._wanted(p)]
            for group in self._stages(enabled):       # each stage is alive before the next starts
                started = []
                for name in group:
                    policy = self.policies[name]
                    backend = str(getattr(config_of(dep, name, policy), "backend", ""))
                    child = Child(name, policy, self._argv(name, resolved_path), backend=backend)
                    self.children[name] = child
                    child.start(self._out_lock)
                    started.append(child)
                self._wait_alive(hub, started, timeout_s=20.0)
            t_end = time.monotonic() + self.duration_s if self.duration_s > 0 else None
            if self.sim_clock:                        # simulated time starts once everyone is in
                self.clock = Coordinator(hub, enabled, alive=lambda n: self.children[n].alive(),
                                         speed=dep.run.speed, until_ns=None if self.duration_s <= 0 else
                                         SIM_T0_NS + int(self.duration_s * 1e9), cpu=self._cpu_now)
                self.clock.start()
                t_end = None
            mission = hub.subscribe(hub.keys.executor_status, "status", latest=True) if self.scenario else None
            progress_due, finished_at, status_due = time.monotonic(), None, time.monotonic()
            while not self._stop.is_set():
                if t_end is not None and time.monotonic() >= t_end:
                    log.info("duration of %.1f s reached", self.duration_s)
                    break
                if self.clock is not None and self.clock.finished.is_set():
                    log.info("simulated time ended at %.1f s (%s)", self.clock.sim_s,
                             "the mission ended" if finished_at is not None else "the duration")
                    break
                self._supervise()
                if self.failed:                       # a service that cannot run: the run cannot either
                    log.error("%s", self.failed)
                    break
                if time.monotonic() >= status_due:
                    status_pub.put(*self.status())
                    status_due = time.monotonic() + 1.0
                status = mission.latest() if mission is not None else None
                if status is not None and finished_at is None:
                    ended = status["state"] in ("done", "failed")
                    if not self.quiet and (ended or time.monotonic() >= progress_due):
                        self._progress(status)
                        progress_due = time.monotonic() + self.progress_s
                    if ended:
                        finished_at = time.monotonic()
                        if self.clock is not None:    # 2 s more of simulated time, then it stops: every run alike
                            self.clock.stop_at(status.stamp_ns + 2_000_000_000)
                if finished_at is not None and self.clock is None and time.monotonic() - finished_at > 2.0:
                    log.info("the mission ended: stopping")
                    break
                self._stop.wait(0.1)
            with self._lock:                          # no swap starts a process from now on
                self._stopping = True
            if self.clock is not None:                # time stops first: the services' stops run at its end
                self.clock.stop()
            self._shutdown()
            for queryable in answering:
                queryable.undeclare()
        self._write_summary()
        return 1 if self.failed else 0

    def status(self) -> tuple[dict, int]:
        """The launcher's status body and stamp: each service's process id, state and restarts."""
        services = {}
        for name, c in list(self.children.items()):
            state = "swapping" if c.swapping else "running" if c.alive() else "gave up" if c.gave_up else "exited"
            services[name] = {"pid": c.pid, "state": state, "restarts": c.restarts, "exit_codes": list(c.exits)}
            if c.backend:
                services[name].update(backend=c.backend, swaps=c.swaps)
        return ({"state": "stopping" if self._stopping else "running",
                 "fields": {"pid": os.getpid(), "run_id": self.run_id, "hub": self.endpoint, "services": services}},
                self.clock.t_ns if self.clock is not None else time.time_ns())   # on the run's clock

    def _on_status_query(self, query: zenoh.Query, key: str) -> None:
        body, stamp_ns = self.status()
        with query:
            query.reply(key, codec.encode("status", body, stamp_ns))

    # -- live swap (tandem swap) -------------------------------------------------------------------------------

    def _on_swap_query(self, query: zenoh.Query) -> None:
        """Zenoh's thread: a refusal is answered at once; an accepted swap goes to the swapper's thread, which
        answers when the new process is alive or the old one is back."""
        try:
            req = codec.decode_as(query.payload.to_bytes() if query.payload else b"", SwapRequest)
            section, previous = self._accept_swap(req)
        except (DecodeError, ConfigError) as exc:
            with query:
                query.reply_err(f"bad driver swap: {exc}" if isinstance(exc, DecodeError) else str(exc))
            return
        self._swaps.put((req, section, previous, query))

    def _swap_worker(self) -> None:
        while (job := self._swaps.get()) is not None:
            self._swap_and_reply(*job)

    def _accept_swap(self, req: SwapRequest) -> tuple[dict, Child]:
        """The service's new section, checked, and the child it replaces (marked as swapping); ConfigError,
        naming the key, for a swap that cannot be: nothing is stopped then."""
        name = req.service
        if name not in SWAPPABLE:
            raise ConfigError(f"{name}: only a driver can be swapped ({', '.join(SWAPPABLE)})")
        with self._lock:
            if self._stopping:
                raise ConfigError(f"{name}: the deployment is stopping")
            busy = [c.name for c in self.children.values() if c.swapping]
            if busy:
                raise ConfigError(f"{name}: a swap of {busy[0]} is under way; ask again when it is done")
            child = self.children.get(name)
            if child is None:
                raise ConfigError(f"{name}: not running in this deployment (run {self.run_id})")
            if self.sim_clock and req.backend == "hardware":
                raise ConfigError(f"{name}: the hardware backend needs the wall clock (this run is on the "
                                  f"simulation clock: real devices keep the wall clock)")
            section = swapped_section(self._data["services"][name], req.backend, req.settings)
            check_swap(name, child.policy.module or f"services.{name}", section)
            child.swapping = True
        return section, child

    def _swap_and_reply(self, req: SwapRequest, section: dict, old: Child, query: zenoh.Query) -> None:
        with query:
            try:
                event = self.swap(req, section, old)
            except SwapFailed as exc:
                query.reply_err(str(exc))
            except Exception as exc:       # a bug: the asker hears of it, the deployment goes on
                log.exception("swapping %s failed", req.service)
                query.reply_err(f"launcher failed: {exc}")
            else:
                query.reply(query.key_expr, codec.encode_msg(event))

    def swap(self, req: SwapRequest, section: dict, old: Child) -> LauncherEvent:
        """Stop ``old``, start the service on its new ``section``, wait for it as at launch; roll back to
        ``old``'s deploy file when it does not come up (:class:`SwapFailed`, saying why)."""
        name, hub = req.service, self._hub
        assert hub is not None
        data = copy.deepcopy(self._data)
        data["services"][name] = section
        self._swapped += 1
        path = self.run_dir / f"config.{name}-{self._swapped}.toml"
        path.write_text(f"# run {self.run_id}: the deploy file of swap {self._swapped}, {name} "
                        f"{old.backend} -> {req.backend}\n" + dump_toml(data))
        self._event("swapping", req, old.backend, 0, f"stopping pid {old.pid}")
        log.info("swap: %s %s -> %s (%s)", name, old.backend, req.backend, path)
        try:
            self._stop_group([old])
            deadline = time.monotonic() + 3.0          # the old token gone, so the new one is the new process's
            while name in self._alive_names(hub) and time.monotonic() < deadline:
                time.sleep(0.05)
            new = old.successor(self._argv(name, path), req.backend)
            new.swaps += 1
            if self._start(hub, new):
                with self._lock:
                    self._data = data
                return self._event("swapped", req, old.backend, new.pid, f"runs {path}")
            exited = new.proc is not None and new.proc.poll() is not None
            if new.alive():
                self._stop_group([new])
            if self._stopping:
                raise SwapFailed(f"{name}: the deployment is stopping")
            new.drained(timeout_s=1.0)
            why = new.config_error or (f"exit code {new.proc.returncode}" if exited and new.proc is not None else
                                       f"not alive within {SWAP_START_S:g} s")
            back = old.successor(old.argv, old.backend)
            came_back = self._start(hub, back)
            self._event("rolled back", req, old.backend, back.pid, why)
            raise SwapFailed(f"{name}: the {req.backend} backend did not start ({why}): rolled back to "
                             f"{old.backend} (pid {back.pid}" + ("" if came_back else ", not alive yet either: "
                                                                 "restarted by its launch policy") + ")")
        finally:
            with self._lock:                          # whichever process it is now: supervised again
                self.children[name].swapping = False

    def _start(self, hub: Bus, child: Child, timeout_s: float = SWAP_START_S) -> bool:
        """Start a swap's ``child`` in the children's table (not supervised until the swap ends) and wait for it
        as at launch; False if it did not come up (or the deployment is stopping: nothing starts then)."""
        with self._lock:
            if self._stopping:
                return False
            child.swapping = True
            self.children[child.name] = child
            child.start(self._out_lock)
        return self._wait_alive(hub, [child], timeout_s)

    def _event(self, event: str, req: SwapRequest, previous: str, pid: int, detail: str) -> LauncherEvent:
        """Publish what the launcher did (the recorder records it) and return it."""
        msg = LauncherEvent(stamp_ns=time.time_ns(), event=event, service=req.service, backend=req.backend,
                            previous=previous, settings=dict(req.settings), pid=pid, detail=detail)
        self._events.put(msg.body(), msg.stamp_ns)
        return msg

    def _progress(self, status) -> None:
        """The whole mission's progress: the humanoid's walk and the nominal time left to the goal, the ETA."""
        f = status["fields"] if isinstance(status["fields"], dict) else {}
        line = f"[progress] {status['state']}: t = {float(f.get('time_s') or 0.0):.0f} s"
        if f.get("walk_left_m") is not None:
            line += (f", {float(f['walk_left_m']):.2f} m of walking and ~{float(f['time_left_s']):.0f} s of moves "
                     f"left (ETA t = {float(f['eta_s']):.0f} s)")
        line += f", {f.get('replans', 0)} re-plans"
        if f.get("reason"):
            line += f" ({f['reason']})"
        with self._out_lock:
            sys.stdout.write(line + "\n")
            sys.stdout.flush()

    def _wanted(self, policy: LaunchPolicy) -> bool:
        return policy.when == "always" or (policy.when == "scenario") == bool(self.scenario)

    def _argv(self, name: str, deploy: Path) -> list[str]:
        module = self.policies[name].module or f"services.{name}"
        return [sys.executable, "-m", module, "--deploy", str(deploy),
                *(["--log-level", "WARNING"] if self.quiet else [])]

    @staticmethod
    def _alive_names(hub: Bus) -> set[str]:
        assert hub.session is not None
        replies = hub.session.liveliness().get(hub.keys.alive_all, timeout=0.5)
        return {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None}

    def _wait_alive(self, hub: Bus, children: list[Child], timeout_s: float) -> bool:
        """Wait until every child's liveliness token is there; False when one exited or the time ran out."""
        names = {c.name for c in children}
        deadline = time.monotonic() + timeout_s
        while names and time.monotonic() < deadline and not (self._stop.is_set() or self._stopping):
            if names <= self._alive_names(hub):       # a service's token follows its subscriptions
                time.sleep(0.05)
                return all(c.alive() for c in children)
            if any(not c.alive() for c in children):
                return False
            time.sleep(0.05)
        if names and time.monotonic() >= deadline:
            log.warning("%s not alive after %.0f s; going on", ", ".join(sorted(names)), timeout_s)
        return not names

    def _supervise(self) -> None:
        with self._lock:
            for child in self.children.values():
                self._supervise_one(child)

    def _supervise_one(self, child: Child) -> None:
        if child.alive() or child.gave_up or child.proc is None or child.swapping:
            return
        rc = child.proc.returncode
        child.exits.append(rc)
        p = child.policy
        wanted = p.restart == "always" or (p.restart == "on-failure" and rc != 0)
        if rc == 2:                           # a config error: a restart would only fail the same way
            child.gave_up = True
            child.drained(timeout_s=1.0)
            self.failed = self.failed or (f"{child.name}: {child.config_error or 'config error (exit code 2)'}"
                                          f" (not restarted: the deployment stopped)")
        elif not wanted:
            log.info("%s exited with %s; policy %s: not restarting", child.name, rc, p.restart)
            child.gave_up = True
        elif child.restarts >= p.max_restarts:
            log.error("%s exited with %s; gave up after %d restarts", child.name, rc, child.restarts)
            child.gave_up = True
            self.failed = self.failed or (f"{child.name} failed {child.restarts + 1} times (last exit code {rc}; "
                                          f"its log is above): the deployment stopped")
        else:
            child.restarts += 1
            log.warning("%s exited with %s; restart %d/%d", child.name, rc, child.restarts, p.max_restarts)
            time.sleep(p.restart_delay_s)
            child.start(self._out_lock)

    def _stop_group(self, children: list[Child]) -> None:
        for c in children:
            c.signal(signal.SIGINT)
        deadline = time.monotonic() + self.grace_s
        while any(c.alive() for c in children) and time.monotonic() < deadline:
            time.sleep(0.05)
        for c in children:
            if c.alive():
                log.warning("%s did not stop within %.1f s: killing it", c.name, self.grace_s)
                c.signal(signal.SIGKILL)
                assert c.proc is not None
                c.proc.wait()

    def _stages(self, names: list[str]) -> list[list[str]]:
        stages = sorted({self.policies[n].stage for n in names})
        return [[n for n in names if self.policies[n].stage == st] for st in stages]

    def _shutdown(self) -> None:
        for group in reversed(self._stages(list(self.children))):   # producers first, the recorder last
            self._stop_group([self.children[n] for n in group])
        if self._swapper.is_alive():             # a swap under way ends (it starts nothing now), then the thread:
            self._swaps.put(None)                # the processes it started were stopped with the rest just now
            self._swapper.join(timeout=2 * self.grace_s + 5.0)
        for c in self.children.values():
            if c.proc is not None and not c.gave_up:
                c.exits.append(c.proc.returncode)

    def _cpu_now(self) -> dict[str, tuple[int, float]]:
        """Each running service's (pid, CPU seconds so far), and the launcher's own (its coordinator's
        thread among them); on Linux (``/proc``), else the launcher's alone."""
        t = os.times()
        out = {"launcher": (os.getpid(), t.user + t.system)}
        with self._lock:
            procs = [(n, c.pid) for n, c in self.children.items() if c.alive()]
        for name, pid in procs:
            try:
                out[name] = (pid, process_cpu_s(pid))
            except (OSError, IndexError, ValueError):
                continue
        return out

    def _write_summary(self) -> None:
        summary: dict = {"run_id": self.run_id, "clock": "sim" if self.sim_clock else "wall"}
        if self.clock is not None:
            summary.update(sim_s=round(self.clock.sim_s, 3), sim_wall_s=round(self.clock.wall_s, 3),
                           speed_factor=round(self.clock.speed_factor, 3), sim_rounds=self.clock.round,
                           sim_pacing_s={n: round(v, 2) for n, v in self.clock.pacing.most_common()},
                           sim_rounds_of={n: k for n, k in self.clock.memberships.most_common()},
                           sim_cpu_s_of=dict(sorted(self.clock.cpu_s_of.items(), key=lambda kv: -kv[1])))
        summary["services"] = {
            n: {"restarts": c.restarts, "exit_codes": c.exits, "gave_up": c.gave_up,
                **({"backend": c.backend, "swaps": c.swaps} if c.backend else {})} for n, c in self.children.items()}
        (self.run_dir / "launcher.json").write_text(json.dumps(summary, indent=2))
